#!/usr/bin/env bash
# Model selection without the test split: evaluates candidate policy files
# (snapshots of one training run) beside TL on held-out *train-split*
# topologies — the 8 of the shipped spec's periodic evaluation, at all four
# demands — through the real service (mtc-server with local workers).
#
#   bash deploy/validate_snapshots.sh SNAPSHOT.pb [SNAPSHOT.pb ...]
#
# All snapshots must lie in one directory (it becomes the server's
# --policy-dir). Prints the Markdown table and writes $MTC_HOME/select.csv.
# Environment: MTC_HOME (default ./mtc-data/select), MTC_CATALOG (default
# $MTC_HOME/catalog, built from ../shared/benchmark when missing),
# MTC_EVAL_WORKERS (2), MTC_EVAL_HORIZON (1000), MTC_EVAL_SEED (21),
# MTC_VALIDATION_TOPOLOGIES (space-separated topology ids), MTC_ALLOW_PARTIAL
# (0: stop, writing no select.csv, when the job failed or any episode failed;
# 1: write it anyway; deploy/select_snapshot.py refuses its partial rows).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="${MTC_BUILD_DIR:-$here/build}/bin"
[ $# -ge 1 ] || { echo "usage: validate_snapshots.sh SNAPSHOT.pb [SNAPSHOT.pb ...]" >&2; exit 2; }
export MTC_HOME="${MTC_HOME:-$here/mtc-data/select}"
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
bench="${MTC_BENCHMARK_DIR:-$here/../shared/benchmark}"
workers="${MTC_EVAL_WORKERS:-2}"
horizon="${MTC_EVAL_HORIZON:-1000}"
seed="${MTC_EVAL_SEED:-21}"
repeats="${MTC_EVAL_REPEATS:-1}"
topologies="${MTC_VALIDATION_TOPOLOGIES:-train-intersection-map_44 train-intersection-map_46 \
train-intersection-map_87 train-roundabout-map_25 train-roundabout-map_3 train-roundabout-map_34 \
train-roundabout-map_35 train-roundabout-map_98}"
snapshots=()
dir=""
for s in "$@"; do
  p="$(realpath "$s")"
  [ -f "$p" ] || { echo "validate_snapshots: no file $s" >&2; exit 2; }
  d="$(dirname "$p")"
  [ -z "$dir" ] || [ "$dir" = "$d" ] || { echo "validate_snapshots: snapshots must share one directory" >&2; exit 2; }
  dir="$d"
  snapshots+=("$p")
done
mkdir -p "$MTC_HOME"
catalog="${MTC_CATALOG:-$MTC_HOME/catalog}"
if [ ! -f "$catalog/catalog.json" ]; then
  "$bin/mtc-scenarios" build --manifest "$bench/MANIFEST.csv" --osm-dir "$bench/osm" --out "$catalog"
fi
ids=""
for t in $topologies; do
  for d in 400 1000 3000 5000; do ids="$ids,$t-$d"; done
done
ids="${ids#,}"
methods="$(IFS=,; echo "${snapshots[*]}"),tl"
. "$here/deploy/lib.sh"
start_local_server validate_snapshots "$bin" "$MTC_HOME" "$catalog" "$workers" "$dir"
job=$("$bin/mtc" submit eval --name select --ids "$ids" --methods "$methods" --penetrations 1.0 \
  --repeats "$repeats" --horizon "$horizon" --seed "$seed" --workers "$workers")
"$bin/mtc" watch "$job" > /dev/null 2>&1 || true
"$bin/mtc" status "$job"
require_complete "$bin" "$job"
"$bin/mtc" results "$job" --format md
"$bin/mtc" results "$job" --format csv > "$MTC_HOME/select.csv"
