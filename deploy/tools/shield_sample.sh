#!/usr/bin/env bash
# A train-split sample for developing the safety layer (worker/README.md,
# "The safety layer"): every 5th of the sorted train scenarios at 3000 and
# 5000 veh/h, through `mtc-worker rollout`, summed into one line.
#
#   MTC_CATALOG=DIR bash deploy/tools/shield_sample.sh POLICY [PENETRATION] [SEED] [OFFSET]
#
# POLICY: a policy file or a method (shielded-full-throttle, ...); PENETRATION
# 1 by default, SEED 1, OFFSET 0 (`awk 'NR%5==OFFSET'`: 0 gives 38 scenarios
# of the paper's maps, 1 gives 39). 1000 steps (MTC_SAMPLE_STEPS), 2 parallel
# rollouts (MTC_SAMPLE_JOBS). Episodes go to MTC_SAMPLE_OUT (default: a
# temporary file, removed) as JSON lines {"s": scenario, "m": metrics}.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
bin="${MTC_BUILD_DIR:-$here/build}/bin"
catalog="${MTC_CATALOG:?MTC_CATALOG: a catalog directory (mtc-scenarios build)}"
policy="${1:?usage: shield_sample.sh POLICY [PENETRATION] [SEED] [OFFSET]}"
pen="${2:-1}" seed="${3:-1}" offset="${4:-0}"
steps="${MTC_SAMPLE_STEPS:-1000}" jobs="${MTC_SAMPLE_JOBS:-2}"
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
out="${MTC_SAMPLE_OUT:-}"
if [ -z "$out" ]; then out="$(mktemp)"; trap 'rm -f "$out"' EXIT; fi
(cd "$catalog/scenarios" && ls -d train-*-3000 train-*-5000 | awk "NR%5==$offset") |
  xargs -P "$jobs" -I{} sh -c '
    json=$("'"$bin"'/mtc-worker" rollout --scenario "'"$catalog"'/scenarios/$0" --policy "'"$policy"'" \
      --penetration '"$pen"' --steps '"$steps"' --seed '"$seed"' --log error) || exit 255
    printf "{\"s\": \"%s\", \"m\": %s}\n" "$0" "$json"' {} > "$out"
/usr/bin/python3 - "$out" <<'PY'
import json, sys
rows = [json.loads(l)["m"] for l in open(sys.argv[1])]
n = len(rows)
tot = lambda k: sum(r[k] for r in rows)
print(f"scenarios {n}: thr {tot('throughput_rate') / n * 1e3:.2f} wait {tot('avg_wait_s') / n:.2f} s "
      f"arrived {int(tot('arrived'))} collisions {int(tot('collisions'))} "
      f"(junction foe {int(tot('collisions_junction_foe'))}, same lane {int(tot('collisions_same_lane'))}; "
      f"RV-involved {int(tot('collisions_rv_rv') + tot('collisions_rv_hv'))}, "
      f"{tot('rv_collisions_per_1000') / n:.2f} per 1000) failed {sum(1 for r in rows if r.get('failed'))}")
PY
