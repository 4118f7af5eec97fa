#!/usr/bin/env bash
# Command-line usage of every executable (CLI11 through common/flags): each
# (sub)command's --help lists its own options only, required options are
# marked and a missing one is a usage error (exit 2) naming it, values
# outside their choices and misspelt options are named with the closest
# valid spelling, global client options may come before the command.
#   tests/cli_usage_test.sh BIN_DIR
set -uo pipefail
bin="$1"
fails=0
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }

# expect RC PATTERN CMD...: exit code RC and PATTERN (grep -E) in stdout+stderr.
expect() {
  local rc="$1" pat="$2"
  shift 2
  "$@" > "$tmp/out" 2>&1
  local got=$?
  [ "$got" = "$rc" ] || fail "$* exited $got, want $rc: $(head -3 "$tmp/out")"
  grep -qE -- "$pat" "$tmp/out" || fail "$*: no /$pat/ in: $(head -5 "$tmp/out")"
}
# lacks PATTERN CMD...: PATTERN not in the output.
lacks() {
  local pat="$1"
  shift
  "$@" > "$tmp/out" 2>&1
  ! grep -qE -- "$pat" "$tmp/out" || fail "$*: /$pat/ should not be there"
}

# Per-command help: its own options only.
expect 0 "--format md\|csv\|json" "$bin/mtc" results --help
expect 0 "--vs" "$bin/mtc" results --help
lacks "--limit|--out |--methods" "$bin/mtc" results --help
expect 0 "--limit" "$bin/mtc" list --help
lacks "--format|--per-scenario|--out " "$bin/mtc" list --help
expect 0 "--out VALUE" "$bin/mtc" download --help
lacks "--format|--limit" "$bin/mtc" download --help
expect 0 "--verbose, --no-verbose" "$bin/mtc" watch --help
expect 0 "--max-wall-s" "$bin/mtc" submit train --help
lacks "--methods|--repeats" "$bin/mtc" submit train --help
expect 0 "--methods" "$bin/mtc" submit eval --help
lacks "--max-updates|--init-from" "$bin/mtc" submit eval --help
expect 0 "--rules mtc\|paper" "$bin/mtc-worker" rollout --help
expect 0 "--scenario VALUE .*\(required\)" "$bin/mtc-worker" rollout --help
expect 0 "--progress, --no-progress .*\(default: on\)" "$bin/mtc-scenarios" build --help

# Global options before the command.
expect 0 "usage: mtc list" "$bin/mtc" --server tcp://127.0.0.1:1 list --help
expect 3 "UNAVAILABLE" "$bin/mtc" --server=ipc://"$tmp"/none list

# Required options: exit 2 naming them.
expect 2 "--scenario" "$bin/mtc-worker" rollout
expect 2 "--out" "$bin/mtc" keygen
expect 2 "--catalog" "$bin/mtc-scenarios" stats
expect 2 "--out" "$bin/mtc-scenarios" synth
expect 2 "--osm-dir $tmp/no-maps: no such directory" \
  "$bin/mtc-scenarios" build --out "$tmp/cat" --manifest "" --osm-dir "$tmp/no-maps"

# Choices and spelling.
expect 2 "--rules: 'papr' is not one of mtc\|paper \(did you mean 'paper'\?\)" \
  "$bin/mtc-worker" rollout --scenario "$tmp" --rules papr
expect 2 "--format: 'xml' is not one of md\|csv\|json" "$bin/mtc" results job-1 --format xml
expect 2 "unknown option --limt \(did you mean --limit\?\)" "$bin/mtc" list --limt 3
expect 2 "unknown command 'lsit' \(did you mean 'list'\?\)" "$bin/mtc" lsit
expect 2 "needs JOB" "$bin/mtc" status
expect 2 "unknown option --stepz \(did you mean --steps\?\)" "$bin/mtc-worker" rollout --scenario "$tmp" --stepz 3

# --config FILE: the same options as `name = value` lines (here a missing
# catalog, checked at start, shows the file was read).
printf 'catalog = %s\nclient-bind = ipc://%s/c\n' "$tmp/no-catalog" "$tmp" > "$tmp/server.ini"
expect 2 "--catalog $tmp/no-catalog" "$bin/mtc-server" --home "$tmp/home" --config "$tmp/server.ini"
printf 'catalgo = x\n' > "$tmp/bad.ini"
expect 2 "catalgo" "$bin/mtc-server" --home "$tmp/home" --config "$tmp/bad.ini"
expect 0 "--config FILE" "$bin/mtc-server" --help
lacks "--format|--methods" "$bin/mtc-server" --help
expect 2 "--demands expects numbers, got 'x'" "$bin/mtc-scenarios" synth --out "$tmp/s" --demands 1000,x

[ "$fails" -eq 0 ] && echo "cli usage: all checks passed" || { echo "cli usage: $fails failed"; exit 1; }
