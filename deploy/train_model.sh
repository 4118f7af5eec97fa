#!/usr/bin/env bash
# Trains a model's recipe through the real service (mtc-server with a local
# learner and workers, the mtc client), stage by stage: the first spec from
# scratch, each later one fine-tuning the previous stage's job
# (`mtc submit train --init-from job:<previous>`).
#
#   bash deploy/train_model.sh SPEC.json [FINETUNE.json ...]
#   e.g. bash deploy/train_model.sh models/mtc-conflict-v2.train.json models/mtc-conflict-v3.train.json
#
# Knobs: MTC_HOME (default ./mtc-data/train-<first spec's name>), MTC_CATALOG
# (default $MTC_HOME/catalog, built from MTC_BENCHMARK_DIR =
# ../shared/benchmark when missing), MTC_TRAIN_WORKERS (1: one worker beside
# the learner on a 2-core machine), MTC_TRAIN_MAX_WALL_S (overrides each
# stage's maxWallS). Writes $MTC_HOME/stages.tsv (stage, spec, job, start,
# end, state); each job's snapshots, checkpoints and final policy are in
# $MTC_HOME/artifacts/<job>/, its events in `mtc events <job>`.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="${MTC_BUILD_DIR:-$here/build}/bin"
[ $# -ge 1 ] || { echo "usage: train_model.sh SPEC.json [FINETUNE.json ...]" >&2; exit 2; }
for s in "$@"; do [ -f "$s" ] || { echo "train_model: no spec file $s" >&2; exit 2; }; done
name="$(basename "$1" .train.json)"
export MTC_HOME="${MTC_HOME:-$here/mtc-data/train-$name}"
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
bench="${MTC_BENCHMARK_DIR:-$here/../shared/benchmark}"
workers="${MTC_TRAIN_WORKERS:-1}"
log() { printf '\033[1m[train %s]\033[0m %s\n' "$(date +%H:%M:%S)" "$*" >&2; }

mkdir -p "$MTC_HOME"
catalog="${MTC_CATALOG:-$MTC_HOME/catalog}"
if [ ! -f "$catalog/catalog.json" ]; then
  log "building the benchmark catalog from $bench into $catalog"
  "$bin/mtc-scenarios" build --manifest "$bench/MANIFEST.csv" --osm-dir "$bench/osm" --out "$catalog"
fi
. "$here/deploy/lib.sh"
start_local_server train_model "$bin" "$MTC_HOME" "$catalog" "$workers" "$MTC_HOME"
log "server up (home $MTC_HOME, load $(cut -d' ' -f1-3 /proc/loadavg))"

prev=""
stage=0
for spec in "$@"; do
  stage=$((stage + 1))
  args=(submit train --spec "$spec")
  [ -z "$prev" ] || args+=(--init-from "job:$prev")
  [ -z "${MTC_TRAIN_MAX_WALL_S:-}" ] || args+=(--max-wall-s "$MTC_TRAIN_MAX_WALL_S")
  job=$("$bin/mtc" "${args[@]}")
  start=$(date -u +%FT%TZ)
  log "stage $stage: $spec as $job${prev:+ (from job:$prev)}"
  state=succeeded
  "$bin/mtc" watch "$job" > "$MTC_HOME/watch-$job.log" 2>&1 || state=failed
  printf '%s\t%s\t%s\t%s\t%s\t%s\n' "$stage" "$spec" "$job" "$start" "$(date -u +%FT%TZ)" "$state" \
    >> "$MTC_HOME/stages.tsv"
  "$bin/mtc" status "$job" | tail -5 >&2
  [ "$state" = succeeded ] || { log "stage $stage ($job) did not succeed; stopping"; exit 1; }
  prev="$job"
done
log "done: $(cut -f3 "$MTC_HOME/stages.tsv" | tr '\n' ' ')(load $(cut -d' ' -f1-3 /proc/loadavg))"
