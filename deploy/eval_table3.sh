#!/usr/bin/env bash
# The paper's Table III for one policy file on the whole test split, beside
# NoTL, TL, full-throttle and shielded-full-throttle, through the real service (mtc-server with local
# workers, the mtc client). Regenerates docs/results/table3-<name>.md.
#
#   bash deploy/eval_table3.sh POLICY.pb [NAME]
#   bash deploy/eval_table3.sh none NAME      # the baselines alone (their
#       jobs can then join a policy's tables: MTC_EVAL_WITH_A/B below)
#
# Two evaluation jobs on every test scenario (72 with the paper's maps), 3000
# steps: (A) 100 % RV, 3 seeds: the policy and the baselines; (B) 40, 50, 60,
# 70, 80, 90 % RV, 1 seed: the policy, full-throttle and
# shielded-full-throttle. Every cell carries collisions and RV-involved
# collisions per 1000 vehicles; then each method's difference from TL over
# the same scenario x seed episodes with its paired 95 % interval (mtc results
# --vs tl), the collisions by kind and by who (deploy/tools/collision_kinds.py),
# and job A by demand level (table3-<name>-100-by-demand.md). The rules and observation are the
# ones the policy file records (the baselines follow its rule set).
#
# Knobs: MTC_HOME (default ./mtc-data/table3), MTC_BENCHMARK_DIR (default
# ../shared/benchmark), MTC_EVAL_WORKERS (2), MTC_EVAL_REPEATS (3),
# MTC_EVAL_HORIZON (3000), MTC_EVAL_LOW_PENS (0.4,0.5,0.6,0.7,0.8,0.9; empty:
# skip job B), MTC_EVAL_SPLIT (test), MTC_CATALOG (an existing catalog dir),
# MTC_EVAL_BASELINES (notl,tl,full-throttle,shielded-full-throttle; empty:
# the policy alone, e.g. beside the baseline rows of an earlier table on the
# same seeds), MTC_EVAL_WITH_A / MTC_EVAL_WITH_B (eval jobs on the same server
# whose episodes join job A's / B's tables: `mtc results --with`),
# MTC_EVAL_LOW_BASELINES (job B's baselines; default: those of
# full-throttle,shielded-full-throttle that MTC_EVAL_BASELINES names),
# MTC_ALLOW_PARTIAL (0: stop, writing no table, when a job failed or any
# episode failed; 1: write the tables anyway, their cells showing episodes n/N).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="${MTC_BUILD_DIR:-$here/build}/bin"
arg="${1:?usage: eval_table3.sh POLICY.pb|none [NAME]}"
if [ "$arg" = none ]; then
  policy=""
  name="${2:?eval_table3.sh none NAME: the baselines alone need a NAME}"
else
  policy="$(realpath "$arg")"
  name="${2:-$(basename "$policy" .pb)}"
fi
export MTC_HOME="${MTC_HOME:-$here/mtc-data/table3}"
bench="${MTC_BENCHMARK_DIR:-$here/../shared/benchmark}"
workers="${MTC_EVAL_WORKERS:-2}"
repeats="${MTC_EVAL_REPEATS:-3}"
horizon="${MTC_EVAL_HORIZON:-3000}"
low="${MTC_EVAL_LOW_PENS-0.4,0.5,0.6,0.7,0.8,0.9}"
split="${MTC_EVAL_SPLIT:-test}"
baselines="${MTC_EVAL_BASELINES-notl,tl,full-throttle,shielded-full-throttle}"
low_baselines=""
case ",$baselines," in *,full-throttle,*) low_baselines="full-throttle" ;; esac
case ",$baselines," in
  *,shielded-full-throttle,*) low_baselines="${low_baselines:+$low_baselines,}shielded-full-throttle" ;;
esac
low_baselines="${MTC_EVAL_LOW_BASELINES-$low_baselines}"
with_a="${MTC_EVAL_WITH_A:-}"
with_b="${MTC_EVAL_WITH_B:-}"
out="$here/docs/results/table3-$name.md"
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
log() { printf '\033[1m[table3 %s]\033[0m %s\n' "$(date +%H:%M:%S)" "$*" >&2; }

[ -z "$policy" ] || [ -f "$policy" ] || { echo "eval_table3: no policy file $policy" >&2; exit 2; }
[ -n "$policy" ] || [ -n "$baselines" ] || { echo "eval_table3: neither a policy nor baselines" >&2; exit 2; }
# The methods of the jobs: the policy (if any) and the baselines.
methods_a="${policy}${policy:+${baselines:+,}}${baselines}"
methods_b="${policy}${policy:+${low_baselines:+,}}${low_baselines}"
mkdir -p "$MTC_HOME"
catalog="${MTC_CATALOG:-$MTC_HOME/catalog}"
if [ ! -f "$catalog/catalog.json" ]; then
  log "building the benchmark catalog from $bench into $catalog"
  "$bin/mtc-scenarios" build --manifest "$bench/MANIFEST.csv" --osm-dir "$bench/osm" \
    --out "$catalog"
fi
# A policy file is read from its own directory only (mtc-server --policy-dir).
. "$here/deploy/lib.sh"
start_local_server eval_table3 "$bin" "$MTC_HOME" "$catalog" "$workers" \
  "$(dirname "${policy:-$here/models/x}")"

t0=$(date +%s)
log "job A: $name${baselines:+, $baselines} at 100 % RV, $repeats seeds, $horizon steps ($split split)"
a=$("$bin/mtc" submit eval --name "table3-$name-100" --split "$split" \
  --methods "$methods_a" --penetrations 1.0 --repeats "$repeats" \
  --horizon "$horizon" --workers "$workers")
b=""
if [ -n "$low" ] && [ -n "$methods_b" ]; then
  log "job B: $name${low_baselines:+ and $low_baselines} at $low RV, 1 seed"
  b=$("$bin/mtc" submit eval --name "table3-$name-low" --split "$split" \
    --methods "$methods_b" --penetrations "$low" --repeats 1 \
    --horizon "$horizon" --workers "$workers")
fi
"$bin/mtc" watch "$a" | grep -v 'episodes:' || true
[ -z "$b" ] || "$bin/mtc" watch "$b" | grep -v 'episodes:' || true
# watch's exit status is not a result's: a table comes only from a job
# that succeeded with every episode (require_complete, deploy/lib.sh).
require_complete "$bin" "$a"
[ -z "$b" ] || require_complete "$bin" "$b"
t1=$(date +%s)

{
  echo "# Table III: \`$name\` on the $split split"
  echo
  if [ -n "$policy" ]; then
    echo "Policy file \`$(basename "$policy")\` (sha256 \`$(sha256sum "$policy" | cut -c1-16)\`)," \
         "$horizon steps per episode; regenerate with \`bash deploy/eval_table3.sh $1 $name\`."
  else
    echo "The baselines alone, $horizon steps per episode; regenerate with" \
         "\`bash deploy/eval_table3.sh none $name\`."
  fi
  echo "Throughput rate (10⁻³, higher is better), average wait (s, lower is better) and"
  echo "collisions per 1000 vehicles (lower is better) per cell; \`policy\` is the file above."
  echo "Wall time $((t1 - t0)) s with $workers local workers; load average at the end:" \
       "$(cut -d' ' -f1-3 /proc/loadavg)."
  echo
  echo "## 100 % RV ($repeats seeds; NoTL and TL have no RVs)"
  echo
  "$bin/mtc" results "$a" --format md ${with_a:+--with "$with_a"}
  echo
  echo "### Difference from TL (paired over the same scenario x seed episodes)"
  echo
  "$bin/mtc" results "$a" --vs tl ${with_a:+--with "$with_a"}
  echo
  echo "### Collisions by kind and by who (sums over the cell's episodes)"
  echo
  "$bin/mtc" results "$a" --format csv --per-scenario ${with_a:+--with "$with_a"} |
    /usr/bin/python3 "$here/deploy/tools/collision_kinds.py"
  if [ -n "$b" ]; then
    echo
    echo "## 40-90 % RV (1 seed)"
    echo
    "$bin/mtc" results "$b" --format md ${with_b:+--with "$with_b"}
    echo
    echo "### Collisions by kind and by who"
    echo
    "$bin/mtc" results "$b" --format csv --per-scenario ${with_b:+--with "$with_b"} |
      /usr/bin/python3 "$here/deploy/tools/collision_kinds.py"
  fi
} > "$out"
"$bin/mtc" results "$a" --format json --per-scenario ${with_a:+--with "$with_a"} |
  /usr/bin/python3 "$here/deploy/tools/by_demand.py" > "${out%.md}-100-by-demand.md"
"$bin/mtc" results "$a" --format csv ${with_a:+--with "$with_a"} > "${out%.md}-100.csv"
"$bin/mtc" results "$a" --format csv --per-scenario ${with_a:+--with "$with_a"} \
  > "${out%.md}-100-episodes.csv"
[ -z "$b" ] || "$bin/mtc" results "$b" --format csv ${with_b:+--with "$with_b"} > "${out%.md}-low.csv"
log "jobs: A $a, B ${b:-none} (server home $MTC_HOME)"
log "wrote $out"
