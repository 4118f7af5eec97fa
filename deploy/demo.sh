#!/usr/bin/env bash
# The main job: a short train-and-evaluate run on this machine, through the
# real service (mtc-server with local learner + workers, the mtc client).
#
#   1. scenarios: a few real benchmark maps from ../shared/benchmark when
#      present (else synthetic 4-leg intersection + roundabout), at 1000 and
#      3000 veh/h, built into $MTC_HOME/catalog
#   2. mtc-server --local-workers 2 (plus one local learner)
#   3. mtc submit train  (SAC, 100 % RV, the safety layer on, wall-clock budget)
#   4. mtc submit eval   (the trained policy and the shipped one in models/ at
#      40/70/100 % RV vs NoTL, TL, full-throttle and shielded-full-throttle)
#   5. the comparison table (the paper's Table III layout)
#
# Knobs (environment): MTC_HOME (default ./mtc-data/demo), MTC_DEMO_TRAIN_S
# (training seconds, default 180), MTC_DEMO_HORIZON (eval steps, default 600),
# MTC_DEMO_REPEATS (default 2), MTC_DEMO_WORKERS (default 2),
# MTC_BENCHMARK_DIR (default ../shared/benchmark), MTC_DEMO_MAPS (regular
# expression of the topology ids to build), MTC_DEMO_SHIPPED (the pretrained
# policy evaluated beside the fresh one; default models/mtc-shield-v5.pb).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="${MTC_BUILD_DIR:-$here/build}/bin"
export MTC_HOME="${MTC_HOME:-$here/mtc-data/demo}"
train_s="${MTC_DEMO_TRAIN_S:-180}"
horizon="${MTC_DEMO_HORIZON:-600}"
repeats="${MTC_DEMO_REPEATS:-2}"
workers="${MTC_DEMO_WORKERS:-2}"
# Two small train maps and two small test maps (one intersection, one roundabout each).
maps="${MTC_DEMO_MAPS:-^(train-intersection-map_47|train-roundabout-map_1|test-intersection-map-18-new|test-roundabout-map-19-new)\$}"
bench="${MTC_BENCHMARK_DIR:-$here/../shared/benchmark}"
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"

log() { printf '\033[1m[demo %s]\033[0m %s\n' "$(date +%H:%M:%S)" "$*" >&2; }
for b in mtc mtc-server mtc-worker mtc-learner mtc-scenarios; do
  [ -x "$bin/$b" ] || { echo "demo: $bin/$b is missing: run 'bash deploy/setup.sh' first" >&2; exit 1; }
done
mkdir -p "$MTC_HOME"
catalog="$MTC_HOME/catalog"

# 1. scenarios
if [ -f "$bench/MANIFEST.csv" ] && [ -d "$bench/osm" ]; then
  log "building real maps from $bench matching '$maps' (1000 and 3000 veh/h)"
  "$bin/mtc-scenarios" build --manifest "$bench/MANIFEST.csv" --osm-dir "$bench/osm" \
    --out "$catalog" --only "$maps" --demands 1000,3000
else
  log "no benchmark maps at $bench: building synthetic topologies"
  "$bin/mtc-scenarios" synth --out "$catalog" --demands 1000,3000
fi

# 2. server with local learner and workers; evaluations may name policy
# files of the shipped policy's directory (--policy-dir), nothing else.
shipped="${MTC_DEMO_SHIPPED:-$here/models/mtc-shield-v5.pb}"
. "$here/deploy/lib.sh"
start_local_server demo "$bin" "$MTC_HOME" "$catalog" "$workers" "$(dirname "$shipped")"
log "server up: $(cat "$MTC_HOME/server.json")"

# 3. train
log "training for ${train_s}s on the train split ($workers workers)"
train_id=$("$bin/mtc" submit train --name demo-train --split train --penetration 1.0 \
  --safety shield --max-wall-s "$train_s" --episode-steps 500 --workers "$workers")
"$bin/mtc" watch "$train_id"

# 4. evaluate against the baselines, beside the shipped pretrained policy
methods="job:$train_id,notl,tl,full-throttle,shielded-full-throttle"
if [ -f "$shipped" ]; then
  methods="job:$train_id,$shipped,notl,tl,full-throttle,shielded-full-throttle"
else
  log "no shipped policy at $shipped: evaluating the fresh one alone"
fi
log "evaluating $methods on the test split"
eval_id=$("$bin/mtc" submit eval --name demo-eval --split test \
  --methods "$methods" --penetrations 0.4,0.7,1.0 \
  --repeats "$repeats" --horizon "$horizon" --workers "$workers")
"$bin/mtc" watch "$eval_id" | grep -v 'episodes:' || true
"$bin/mtc" status "$eval_id"

# 5. the table
echo
echo "## Evaluation ($eval_id): throughput rate (1e-3), average wait (s), collisions per 1000 vehicles"
echo
"$bin/mtc" results "$eval_id" --format md
"$bin/mtc" download "$eval_id" report --out "$MTC_HOME/report.md" >/dev/null
log "per-scenario report: $MTC_HOME/report.md; policy: $("$bin/mtc" download "$train_id" policy --out "$MTC_HOME/policy.pb")"
