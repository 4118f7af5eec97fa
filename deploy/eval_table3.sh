#!/usr/bin/env bash
# The paper's Table III for one policy file on the whole test split, beside
# NoTL, TL and full-throttle, through the real service (mtc-server with local
# workers, the mtc client). Regenerates docs/results/table3-<name>.md.
#
#   bash deploy/eval_table3.sh POLICY.pb [NAME]
#
# Two evaluation jobs on every test scenario (72 with the paper's maps), 3000
# steps: (A) 100 % RV, 3 seeds: the policy, notl, tl, full-throttle; (B) 40,
# 50, 60, 70, 80, 90 % RV, 1 seed: the policy and full-throttle. Every cell
# carries collisions per 1000 vehicles; job A also by demand level
# (table3-<name>-100-by-demand.md). The rules and observation are the
# ones the policy file records (the baselines follow its rule set).
#
# Knobs: MTC_HOME (default ./mtc-data/table3), MTC_BENCHMARK_DIR (default
# ../shared/benchmark), MTC_EVAL_WORKERS (2), MTC_EVAL_REPEATS (3),
# MTC_EVAL_HORIZON (3000), MTC_EVAL_LOW_PENS (0.4,0.5,0.6,0.7,0.8,0.9; empty:
# skip job B), MTC_EVAL_SPLIT (test), MTC_CATALOG (an existing catalog dir),
# MTC_EVAL_BASELINES (notl,tl,full-throttle; empty: the policy alone, e.g.
# beside the baseline rows of an earlier table on the same seeds).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="${MTC_BUILD_DIR:-$here/build}/bin"
policy="$(realpath "${1:?usage: eval_table3.sh POLICY.pb [NAME]}")"
name="${2:-$(basename "$policy" .pb)}"
export MTC_HOME="${MTC_HOME:-$here/mtc-data/table3}"
bench="${MTC_BENCHMARK_DIR:-$here/../shared/benchmark}"
workers="${MTC_EVAL_WORKERS:-2}"
repeats="${MTC_EVAL_REPEATS:-3}"
horizon="${MTC_EVAL_HORIZON:-3000}"
low="${MTC_EVAL_LOW_PENS-0.4,0.5,0.6,0.7,0.8,0.9}"
split="${MTC_EVAL_SPLIT:-test}"
baselines="${MTC_EVAL_BASELINES-notl,tl,full-throttle}"
out="$here/docs/results/table3-$name.md"
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
log() { printf '\033[1m[table3 %s]\033[0m %s\n' "$(date +%H:%M:%S)" "$*" >&2; }

[ -f "$policy" ] || { echo "eval_table3: no policy file $policy" >&2; exit 2; }
mkdir -p "$MTC_HOME"
catalog="${MTC_CATALOG:-$MTC_HOME/catalog}"
if [ ! -f "$catalog/catalog.json" ]; then
  log "building the benchmark catalog from $bench into $catalog"
  "$bin/mtc-scenarios" build --manifest "$bench/MANIFEST.csv" --osm-dir "$bench/osm" \
    --out "$catalog"
fi
# A policy file is read from its own directory only (mtc-server --policy-dir).
. "$here/deploy/lib.sh"
start_local_server eval_table3 "$bin" "$MTC_HOME" "$catalog" "$workers" "$(dirname "$policy")"

t0=$(date +%s)
log "job A: $name${baselines:+, $baselines} at 100 % RV, $repeats seeds, $horizon steps ($split split)"
a=$("$bin/mtc" submit eval --name "table3-$name-100" --split "$split" \
  --methods "$policy${baselines:+,$baselines}" --penetrations 1.0 --repeats "$repeats" \
  --horizon "$horizon" --workers "$workers")
b=""
if [ -n "$low" ]; then
  log "job B: $name and full-throttle at $low RV, 1 seed"
  b=$("$bin/mtc" submit eval --name "table3-$name-low" --split "$split" \
    --methods "$policy${baselines:+,full-throttle}" --penetrations "$low" --repeats 1 \
    --horizon "$horizon" --workers "$workers")
fi
"$bin/mtc" watch "$a" | grep -v 'episodes:' || true
[ -z "$b" ] || "$bin/mtc" watch "$b" | grep -v 'episodes:' || true
t1=$(date +%s)

{
  echo "# Table III: \`$name\` on the $split split"
  echo
  echo "Policy file \`$(basename "$policy")\` (sha256 \`$(sha256sum "$policy" | cut -c1-16)\`)," \
       "$horizon steps per episode; regenerate with \`bash deploy/eval_table3.sh $1 $name\`."
  echo "Throughput rate (10⁻³, higher is better), average wait (s, lower is better) and"
  echo "collisions per 1000 vehicles (lower is better) per cell; \`policy\` is the file above."
  echo "Wall time $((t1 - t0)) s with $workers local workers; load average at the end:" \
       "$(cut -d' ' -f1-3 /proc/loadavg)."
  echo
  echo "## 100 % RV ($repeats seeds; NoTL and TL have no RVs)"
  echo
  "$bin/mtc" results "$a" --format md
  if [ -n "$b" ]; then
    echo
    echo "## 40-90 % RV (1 seed)"
    echo
    "$bin/mtc" results "$b" --format md
  fi
} > "$out"
"$bin/mtc" results "$a" --format json --per-scenario | /usr/bin/python3 "$here/deploy/tools/by_demand.py" \
  > "${out%.md}-100-by-demand.md"
"$bin/mtc" results "$a" --format csv > "${out%.md}-100.csv"
[ -z "$b" ] || "$bin/mtc" results "$b" --format csv > "${out%.md}-low.csv"
log "wrote $out"
