#!/usr/bin/env bash
# Builds the libFuzzer targets (fuzz/) with clang, ASan and UBSan in
# ./build-fuzz, writes their seed corpora (made by code: mtc-fuzz-seeds), and
# runs each target for a bounded time.
#
#   bash deploy/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]   default 600 s; all four targets
#   bash deploy/fuzz.sh 15                                # the short run CI does (~1 min)
#
# Targets: envelope server learner worker. Bounds: -max_len 65536 bytes per
# input, -rss_limit_mb 2048, -timeout 10 s per input. New corpus entries are
# kept in build-fuzz/corpus/<target>; crashes, leaks, OOMs and timeouts are
# written to build-fuzz/artifacts/ and make the script exit 1. Prints one line
# per target: executions, corpus size, peak RSS. Environment: MTC_FUZZ_BUILD_DIR
# (default ./build-fuzz), MTC_JOBS (build jobs, default nproc).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
seconds="${1:-600}"
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(envelope server learner worker)
build_dir="${MTC_FUZZ_BUILD_DIR:-$here/build-fuzz}"
jobs="${MTC_JOBS:-$(nproc)}"
log() { printf '\033[1m[fuzz]\033[0m %s\n' "$*" >&2; }

command -v clang++ >/dev/null || { echo "deploy/fuzz.sh: clang++ not found (apt-get install clang libclang-rt-dev)" >&2; exit 2; }
t0=$(date +%s)
log "configuring $build_dir (clang, libFuzzer + ASan + UBSan)"
cmake -S "$here" -B "$build_dir" -G Ninja -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=Debug \
  -DMTC_FUZZ=ON -DMTC_BUILD_TESTS=OFF -DMTC_BUILD_BENCHMARKS=OFF >/dev/null
log "building the fuzz targets with $jobs jobs"
cmake --build "$build_dir" -j "$jobs" --target mtc_fuzz
t1=$(date +%s)
log "build took $((t1 - t0)) s"

rm -rf "$build_dir/seeds"
"$build_dir/bin/mtc-fuzz-seeds" "$build_dir/seeds" >/dev/null
mkdir -p "$build_dir/artifacts"
failed=0
for t in "${targets[@]}"; do
  corpus="$build_dir/corpus/$t"
  mkdir -p "$corpus"
  out="$build_dir/fuzz_$t.log"
  set +e
  "$build_dir/bin/fuzz_$t" -max_total_time="$seconds" -max_len=65536 -rss_limit_mb=2048 \
    -timeout=10 -print_final_stats=1 -artifact_prefix="$build_dir/artifacts/$t-" \
    "$corpus" "$build_dir/seeds/$t" >"$out" 2>&1
  rc=$?
  set -e
  execs=$(awk '/stat::number_of_executed_units:/{print $2}' "$out")
  rss=$(awk '/stat::peak_rss_mb:/{print $2}' "$out")
  units=$(ls "$corpus" | wc -l)
  if [ $rc -ne 0 ]; then
    failed=1
    log "fuzz_$t FAILED (exit $rc) after ${execs:-?} executions; see $out and $build_dir/artifacts/"
    grep -E "ERROR: |SUMMARY: |==[0-9]+==" "$out" | head -5 >&2 || true
  else
    echo "fuzz_$t: ${execs} executions in ${seconds} s, corpus ${units} inputs, peak RSS ${rss} MB, no crash/leak/OOM/timeout"
  fi
done
exit $failed
