#!/usr/bin/env bash
# Issue 25's ablation: the safety layer off and on, for full-throttle and for
# policy files, on one fixed set of scenarios and seeds, through
# `mtc-worker rollout` (a policy trained without the shield runs with it, and
# one trained with it runs without, by --force-safety: an ablation only).
#
#   bash deploy/ablation_shield.sh OUT.md POLICY.pb [POLICY.pb ...]
#
# Scenarios: MTC_ABLATION_SCENARIOS (default: every test-split scenario at
# 1000 and 3000 veh/h of MTC_CATALOG), seeds MTC_ABLATION_SEEDS (1), 100 % RV,
# MTC_ABLATION_STEPS (1000) steps, MTC_ABLATION_JOBS (2) parallel rollouts.
# Writes OUT.md (throughput, wait, collisions, RV-involved collisions and the
# collisions by kind per method and subset) and OUT.md's episodes as
# OUT-episodes.jsonl (policy paths as given: pass them relative to the checkout).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="${MTC_BUILD_DIR:-$here/build}/bin"
out="${1:?usage: ablation_shield.sh OUT.md POLICY.pb [POLICY.pb ...]}"
shift
catalog="${MTC_CATALOG:?MTC_CATALOG: a catalog directory (mtc-scenarios build)}"
steps="${MTC_ABLATION_STEPS:-1000}"
seeds="${MTC_ABLATION_SEEDS:-1}"
jobs="${MTC_ABLATION_JOBS:-2}"
scenarios="${MTC_ABLATION_SCENARIOS:-$(cd "$catalog/scenarios" && ls -d test-*-1000 test-*-3000 | tr '\n' ' ')}"
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
jsonl="${out%.md}-episodes.jsonl"
tasks="$(mktemp)"
trap 'rm -f "$tasks"' EXIT
for seed in $seeds; do
  for s in $scenarios; do
    echo "full-throttle off $s $seed"
    echo "shielded-full-throttle shield $s $seed"
    for p in "$@"; do
      echo "$p off $s $seed"
      echo "$p shield $s $seed"
    done
  done
done > "$tasks"
echo "ablation: $(wc -l < "$tasks") episodes, $steps steps, load $(cut -d' ' -f1-3 /proc/loadavg)" >&2
# Each line of the JSONL: the method label and the episode's metrics.
xargs -P "$jobs" -L 1 sh -c '
  m=$0; safety=$1; s=$2; seed=$3
  force=""; case "$m" in *.pb) force="--force-safety $safety";; esac
  label="$(basename "$m" .pb) shield=$safety"
  json=$("'"$bin"'/mtc-worker" rollout --scenario "'"$catalog"'/scenarios/$s" --policy "$m" \
    --penetration 1 --steps '"$steps"' --seed "$seed" $force --log error) || exit 255
  printf "{\"label\": \"%s\", \"metrics\": %s}\n" "$label" "$json"
' < "$tasks" > "$jsonl"
/usr/bin/python3 - "$jsonl" "$steps" "$seeds" > "$out" <<'PY'
import collections, json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
acc = collections.defaultdict(lambda: collections.defaultdict(float))
kinds = ["collisions_same_lane", "collisions_junction_foe", "collisions_junction_same_movement",
         "collisions_junction_non_foe", "collisions_unplaced"]
for r in rows:
    m = r["metrics"]
    cat = "intersection" if "INTERSECTION" in m["category"] else "roundabout"
    for sub in ("all", cat):
        a = acc[(r["label"], sub)]
        a["n"] += 1
        a["thr"] += m["throughput_rate"] * 1e3
        a["wait"] += m["avg_wait_s"]
        a["c1000"] += m["collisions_per_1000"]
        a["rv1000"] += m["rv_collisions_per_1000"]
        a["coll"] += m["collisions"]
        a["failed"] += 1 if m.get("failed") else 0
        for k in kinds:
            a[k] += m[k]
print(f"# Ablation: the safety layer off / on ({len(rows)} episodes, {sys.argv[2]} steps, "
      f"seeds {sys.argv[3]}, 100 % RV)\n")
print("| method | safety | subset | episodes | thr (1e-3) | wait (s) | coll/1000 | RV coll/1000 "
      "| collisions | same lane | junction foe | same movement | non-foe | unplaced |")
print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
order = {"all": 0, "intersection": 1, "roundabout": 2}
for (label, sub), a in sorted(acc.items(), key=lambda kv: (kv[0][0], order[kv[0][1]])):
    n = a["n"]
    name, safety = label.rsplit(" shield=", 1)
    print(f"| {name} | {safety} | {sub} | {int(n)}{' (' + str(int(a['failed'])) + ' failed)' if a['failed'] else ''} "
          f"| {a['thr']/n:.2f} | {a['wait']/n:.2f} | {a['c1000']/n:.2f} | {a['rv1000']/n:.2f} "
          f"| {int(a['coll'])} | " + " | ".join(str(int(a[k])) for k in kinds) + " |")
print("\nMeans over episodes (thr, wait, coll/1000, RV coll/1000); collision counts summed. "
      "`shield` for a policy trained without it (or `off` for one trained with it) is "
      "mtc-worker rollout --force-safety: an ablation, never what the service runs.")
PY
echo "wrote $out" >&2
