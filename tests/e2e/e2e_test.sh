#!/usr/bin/env bash
# End-to-end test of the job service on loopback with real processes:
# server + local learner + 2 local workers on tiny synthetic scenarios:
# train (with checkpoints), evaluate against NoTL/TL, results; cancel
# mid-run; a job on a missing scenario fails with that reason.
set -euo pipefail
bin="$1"
tmp="$(mktemp -d /tmp/mtc-e2e.XXXXXX)"
server_pid=""
cleanup() {
  [ -n "$server_pid" ] && kill "$server_pid" 2>/dev/null && wait "$server_pid" 2>/dev/null
  rm -rf "$tmp"
}
trap cleanup EXIT
fail() { echo "E2E FAILED: $*" >&2; echo "--- server log" >&2; tail -50 "$tmp/server.log" >&2 || true; exit 1; }

"$bin/mtc-scenarios" synth --out "$tmp/catalog" --demands 1000 >/dev/null || fail "synth"
export MTC_HOME="$tmp/home"
"$bin/mtc-server" --home "$MTC_HOME" --catalog "$tmp/catalog" --local-workers 2 \
  --client-bind 'tcp://127.0.0.1:*' --cluster-bind 'tcp://127.0.0.1:*' --heartbeat-ms 200 \
  > "$tmp/server.log" 2>&1 &
server_pid=$!
for _ in $(seq 1 100); do [ -f "$MTC_HOME/server.json" ] && break; sleep 0.1; done
[ -f "$MTC_HOME/server.json" ] || fail "server did not start"

# Train: small network and batch so that it runs in seconds on 2 cores.
train=$("$bin/mtc" submit train --name e2e --split train --penetration 1.0 --max-updates 300 \
  --episode-steps 150 --checkpoint-every 100 --batch-size 64 --hidden 32,32 --workers 2 \
  --eval-every 150 --eval-split test)
"$bin/mtc" watch "$train" > "$tmp/train.watch" || { cat "$tmp/train.watch"; fail "train job did not succeed"; }
grep -q "updates" "$tmp/train.watch" || fail "no progress events"
"$bin/mtc" download "$train" policy --out "$tmp/policy.pb" >/dev/null || fail "no policy artifact"
"$bin/mtc" download "$train" checkpoint --out "$tmp/ckpt.pb" >/dev/null || fail "no checkpoint artifact"
[ -s "$tmp/policy.pb" ] && [ -s "$tmp/ckpt.pb" ] || fail "empty artifacts"
# Periodic evaluation: at least the final policy was evaluated on the test
# split, the results of a train job are those evaluations, and the best one
# is an artifact.
grep -q "periodic evaluation at" "$tmp/train.watch" || fail "no periodic evaluation event"
"$bin/mtc" results "$train" --format csv > "$tmp/periodic.csv" || fail "no periodic results"
grep -q "^policy@[0-9]*,1.00,all," "$tmp/periodic.csv" || { cat "$tmp/periodic.csv"; fail "periodic rows"; }
"$bin/mtc" download "$train" best --out "$tmp/best.pb" >/dev/null || fail "no best artifact"
[ -s "$tmp/best.pb" ] || fail "empty best policy"
# Training metrics as data (artifact "metrics": metrics.csv) and their plot.
"$bin/mtc" download "$train" metrics --out "$tmp/metrics.csv" >/dev/null || fail "no metrics artifact"
head -1 "$tmp/metrics.csv" | grep -q '^kind,unix_ms,wall_s,updates,env_steps,' || fail "metrics header"
grep -q '^learner,' "$tmp/metrics.csv" || fail "no learner rows in metrics.csv"
awk -F, '$1 == "episode" && $15 ~ /^synth-/ && $16 != "" && $22 != "" { n++ } END { exit !(n > 0) }' \
  "$tmp/metrics.csv" || { head -5 "$tmp/metrics.csv"; fail "no episode rows with scenario ids"; }
grep -q '^eval,.*,policy,[^,]*$' "$tmp/metrics.csv" || fail "no periodic evaluation rows in metrics.csv"
"$bin/mtc" plot "$train" --out "$tmp/metrics.png" > /dev/null || fail "mtc plot"
[ "$(head -c 8 "$tmp/metrics.png" | od -An -tx1 | tr -d ' \n')" = "89504e470d0a1a0a" ] || fail "mtc plot wrote no PNG"
[ "$(stat -c %s "$tmp/metrics.png")" -gt 10000 ] || fail "mtc plot: PNG too small"

# Evaluate the trained policy against the baselines.
ev=$("$bin/mtc" submit eval --split test --methods "job:$train,job:$train:best,notl,tl" --penetrations 1.0 \
  --repeats 1 --horizon 150 --workers 2)
"$bin/mtc" watch "$ev" > "$tmp/eval.watch" || { cat "$tmp/eval.watch"; fail "eval job did not succeed"; }
"$bin/mtc" results "$ev" --format csv > "$tmp/results.csv"
for m in "job:$train" "job:$train:best" notl tl; do
  grep -q "^$m,.*,all," "$tmp/results.csv" || { cat "$tmp/results.csv"; fail "no '$m' row"; }
done
"$bin/mtc" results "$ev" --format md | grep -q '| tl |' || fail "markdown table"
rc=0; "$bin/mtc" plot "$ev" --out "$tmp/none.png" 2> "$tmp/plot.err" || rc=$?
[ "$rc" = 4 ] && grep -q "has no metrics" "$tmp/plot.err" || fail "mtc plot of an eval job: rc $rc, $(cat "$tmp/plot.err")"
"$bin/mtc" results "$ev" --format csv --per-scenario | head -1 | grep -q '^scenario_id,category,method,' ||
  fail "per-scenario CSV"
# Paired differences from TL (issue 26): a row per cell of the other
# methods; a method the job did not run is refused naming those it has.
"$bin/mtc" results "$ev" --vs tl --format csv > "$tmp/vs.csv" || fail "mtc results --vs tl"
head -1 "$tmp/vs.csv" | grep -q '^method,penetration,subset,reference,pairs,unpaired,throughput_e3_diff,' ||
  { cat "$tmp/vs.csv"; fail "--vs CSV header"; }
grep -q "^notl,0.00,all,tl," "$tmp/vs.csv" || { cat "$tmp/vs.csv"; fail "no notl - tl row"; }
"$bin/mtc" results "$ev" --vs tl --format md | grep -q 'established' || fail "--vs markdown"
rc=0; "$bin/mtc" results "$ev" --vs random 2> "$tmp/vs.err" || rc=$?
[ "$rc" = 4 ] && grep -q "no method 'random' (it has: job:$train, job:$train:best, notl, tl)" "$tmp/vs.err" ||
  fail "--vs random: rc $rc, $(cat "$tmp/vs.err")"

# Two jobs queued together run one after the other: the second starts only
# after the first has ended (event timestamps from the store).
qa=$("$bin/mtc" submit eval --split test --methods notl --repeats 1 --horizon 60)
qb=$("$bin/mtc" submit eval --split test --methods tl --repeats 1 --horizon 60)
"$bin/mtc" watch "$qb" > /dev/null || fail "second queued job did not succeed"
"$bin/mtc" status "$qa" | grep -q succeeded || fail "first queued job did not succeed"
# One table of two jobs (issue 25: baselines once, a policy later): qa ran
# notl, qb tl on the same scenarios and seed; --with joins their episodes.
"$bin/mtc" results "$qa" --with "$qb" --vs tl --format csv > "$tmp/with.csv" ||
  fail "mtc results --with"
grep -q "^notl,0.00,all,tl," "$tmp/with.csv" || { cat "$tmp/with.csv"; fail "--with: no notl - tl row"; }
"$bin/mtc" results "$qa" --format csv | grep -q '^tl,' && fail "qa alone has a tl row"
"$bin/mtc" results "$qa" --with "$qb" --format csv | grep -q '^tl,0.00,all,' ||
  fail "--with: no tl row in the joined table"
rc=0; "$bin/mtc" results "$qa" --with job-999 2> "$tmp/with.err" || rc=$?
[ "$rc" != 0 ] && grep -q "job-999" "$tmp/with.err" || fail "--with job-999: rc $rc, $(cat "$tmp/with.err")"
a_end=$("$bin/mtc" events "$qa" | grep -m1 'job succeeded' | cut -d, -f2)
b_start=$("$bin/mtc" events "$qb" | grep -m1 ',"job started"' | cut -d, -f2)
[ -n "$a_end" ] && [ -n "$b_start" ] || fail "queued jobs: missing start/end events"
[ "$a_end" -le "$b_start" ] || fail "queued jobs overlapped: $qa ended $a_end, $qb started $b_start"

# Cancel mid-run.
long=$("$bin/mtc" submit train --split train --max-updates 100000000 --batch-size 64 --hidden 32,32)
for _ in $(seq 1 100); do
  "$bin/mtc" status "$long" | grep -q running && break
  sleep 0.2
done
"$bin/mtc" cancel "$long" | grep -q cancelled || fail "cancel"
if "$bin/mtc" watch "$long" >/dev/null; then fail "watch of a cancelled job must exit non-zero"; fi

# A job on a missing scenario fails with that reason.
if "$bin/mtc" submit eval --ids nowhere-1000 --methods notl --repeats 1 --horizon 10 --wait \
  > "$tmp/missing.out" 2>&1; then
  fail "job on a missing scenario succeeded"
fi
grep -q "nowhere-1000" "$tmp/missing.out" || { cat "$tmp/missing.out"; fail "reason does not name the scenario"; }
echo "e2e: train $train, eval $ev, cancel $long: ok"
cat "$tmp/results.csv"
