#!/usr/bin/env bash
# NoTL vs TL on one benchmark scenario: `mtc-worker rollout` for each method
# over several seeds; prints one row per method (means over seeds) in the
# paper's units (throughput rate x 1e3, average wait s) plus collisions.
#
#   notl_vs_tl.sh MTC_WORKER SCENARIO_DIR [STEPS=3000] [SEEDS=5]
set -euo pipefail
worker=${1:?mtc-worker binary}; dir=${2:?scenario dir}; steps=${3:-3000}; seeds=${4:-5}
py=/usr/bin/python3; [ -x "$py" ] || py=python3
out=$(mktemp)
trap 'rm -f "$out"' EXIT
for method in notl tl; do
  for seed in $(seq 1 "$seeds"); do
    "$worker" rollout --scenario "$dir" --policy "$method" --steps "$steps" --seed "$seed" >> "$out"
  done
done
"$py" - "$out" <<'PY'
import json, sys
rows = {}
for line in open(sys.argv[1]):
    line = line.strip()
    if not line.startswith("{"):
        continue
    m = json.loads(line)
    rows.setdefault(m["method"], []).append(m)
keys = [("throughput_rate", 1e3), ("avg_wait_s", 1), ("collisions", 1), ("collisions_per_1000", 1),
        ("arrivals_per_hour", 1), ("mean_trip_wait_s", 1), ("teleports", 1), ("not_inserted", 1)]
print("%-6s %5s %12s %10s %6s %8s %8s %10s %6s %8s" % ("method", "eps", "thr(1e-3)", "wait(s)",
      "coll", "coll/1k", "arr/h", "tripwait", "tele", "notins"))
for method in ("notl", "tl"):
    ms = rows.get(method, [])
    if not ms:
        continue
    mean = lambda k, s: sum(float(m.get(k, 0)) for m in ms) / len(ms) * s
    vals = [mean(k, s) for k, s in keys]
    print("%-6s %5d %12.2f %10.1f %6.1f %8.1f %8.0f %10.1f %6.1f %8.1f" % (method, len(ms), *vals))
PY
