#!/usr/bin/env bash
# A catalog build on a full disk (issue 17): the output directory on a 1 MiB
# tmpfs holds a small catalog; a second build that cannot fit is rejected
# naming "no space left on device" and the path, whatever the tool said, and
# the catalog that was there stays byte-identical. Exit 77 (skipped) where a
# tmpfs cannot be mounted (not root, no CAP_SYS_ADMIN).
# Usage: disk_full_test.sh BIN_DIR
set -euo pipefail
bin="$1"
tmp="$(mktemp -d /tmp/mtc-scen-full.XXXXXX)"
out="$tmp/out"
mkdir -p "$out"
cleanup() { umount "$out" 2>/dev/null || true; rm -rf "$tmp"; }
trap cleanup EXIT
if ! mount -t tmpfs -o size=1m tmpfs "$out" 2>/dev/null; then
  echo "disk_full: cannot mount a tmpfs here (not root or no CAP_SYS_ADMIN): skipped"
  exit 77
fi
fail() { echo "SCENARIOS DISK FULL TEST FAILED: $*" >&2; exit 1; }
"$bin/mtc-scenarios" synth --out "$out" --demands 400 > "$tmp/first.log" 2>&1 ||
  fail "the small build failed: $(tail -3 "$tmp/first.log")"
before=$(sha256sum "$out/catalog.json")
rc=0
"$bin/mtc-scenarios" synth --out "$out" --demands 5000,3000 \
  --topologies roundabout:6:2:train,intersection:5:2:test,intersection:6:2:train \
  > "$tmp/second.log" 2>&1 || rc=$?
[ "$rc" -ne 0 ] || fail "the build that cannot fit succeeded"
grep -q "rejected synth-.*: no space left on device while writing $out" "$tmp/second.log" ||
  fail "no rejection names the full disk and the path: $(cat "$tmp/second.log")"
[ "$(sha256sum "$out/catalog.json")" = "$before" ] || fail "catalog.json changed"
leftovers=$(find "$out" -maxdepth 1 -name '.tmp-*' | wc -l)
[ "$leftovers" -eq 0 ] || fail "$leftovers temporary directories left behind"
echo "scenarios disk_full: $(grep -c 'no space left on device' "$tmp/second.log") rejections name" \
  "the full disk; catalog.json byte-identical; no temporary directory left"
