#!/usr/bin/env bash
# `mtc-worker rollout --gui` in sumo-gui under a virtual X server (Xvfb): the
# shipped policy drives a synthetic roundabout, sumo-gui writes a screenshot
# (a PNG with RVs red, HVs grey), the metrics JSON on stdout stays parseable
# and equals the headless run's (same episode, same seed; also with
# collisions, which libtraci reports otherwise than libsumo). Skipped (77)
# without xvfb-run or mtc-worker-gui.
#   tests/worker/gui_test.sh BIN_DIR POLICY
set -uo pipefail
bin="$1" policy="$2"
command -v xvfb-run > /dev/null || { echo "SKIPPED: no xvfb-run (apt-get install xvfb)"; exit 77; }
[ -x "$bin/mtc-worker-gui" ] || { echo "SKIPPED: no mtc-worker-gui (needs libtracicpp)"; exit 77; }
command -v sumo-gui > /dev/null || { echo "SKIPPED: no sumo-gui"; exit 77; }
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
fail() { echo "FAIL: $*"; exit 1; }
"$bin/mtc-scenarios" synth --out "$tmp/cat" --topologies roundabout:4:1:test --demands 1000 \
  > /dev/null 2>&1 || fail "synth"
scen="$tmp/cat/scenarios/synth-roundabout-4leg-1000"
args=(rollout --scenario "$scen" --policy "$policy" --penetration 0.6 --steps 150 --seed 3 --log error)
timeout 120 xvfb-run -a -s "-screen 0 1280x1024x24" "$bin/mtc-worker" "${args[@]}" --gui --gui-delay 0 \
  --screenshot "$tmp/view.png" --screenshot-step 140 --fcd-output "$tmp/fcd.xml" \
  > "$tmp/gui.json" 2> "$tmp/gui.err" || { tail -5 "$tmp/gui.err"; fail "rollout --gui"; }
[ "$(head -c 8 "$tmp/view.png" | od -An -tx1 | tr -d ' \n')" = "89504e470d0a1a0a" ] || fail "no PNG screenshot"
[ "$(stat -c %s "$tmp/view.png")" -gt 3000 ] || fail "screenshot too small"
grep -q "<timestep" "$tmp/fcd.xml" || fail "no --fcd-output"
"$bin/mtc-worker" "${args[@]}" > "$tmp/headless.json" || fail "headless rollout"
/usr/bin/python3 - "$tmp/gui.json" "$tmp/headless.json" <<'PY' || fail "gui and headless metrics differ"
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
skip = {"wall_s"}
diff = {k: (a[k], b.get(k)) for k in a if k not in skip and a[k] != b.get(k)}
assert a["departed"] > 10, a
if diff:
    print("differ:", diff)
    sys.exit(1)
PY
# With collisions (speed mode 39, full throttle): counted as headless.
crash=(rollout --scenario "$scen" --policy full-throttle --rules paper --penetration 1 --steps 200 --seed 2 --log error)
timeout 120 xvfb-run -a "$bin/mtc-worker" "${crash[@]}" --gui --gui-delay 0 > "$tmp/gui2.json" 2> /dev/null ||
  fail "rollout --gui (collisions)"
"$bin/mtc-worker" "${crash[@]}" > "$tmp/headless2.json" || fail "headless rollout (collisions)"
/usr/bin/python3 - "$tmp/gui2.json" "$tmp/headless2.json" <<'PY' || fail "gui and headless collisions differ"
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
assert b["collisions"] > 0, b
assert (a["collisions"], a["arrived"]) == (b["collisions"], b["arrived"]), (a, b)
PY
echo "gui: screenshot $(stat -c %s "$tmp/view.png") bytes, metrics equal the headless run's"
