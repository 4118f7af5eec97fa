#!/usr/bin/env bash
# Fault tests of the job service, on loopback with real processes: mtc-server
# with its supervised local learner and workers (real SUMO on synthetic
# scenarios) and the real mtc client. One case per run:
#
#   worker_kill   a training worker gets SIGKILL: declared dead within the
#                 heartbeat timeout, its share goes to another worker, the job
#                 completes; transitions lost are counted
#   learner_kill  the learner gets SIGKILL: restarted from the newest
#                 checkpoint, workers follow the new endpoints, the job
#                 completes; updates lost are counted
#   server_kill   the server gets SIGKILL (its pool goes with it) and is
#                 restarted on the same MTC_HOME: the running and the queued
#                 job come back from the store and finish
#   worker_stop   a training worker gets SIGSTOP: declared dead, replaced;
#                 after SIGCONT its stale reports (server) and transitions
#                 (learner) are refused and counted
#   disk_full     MTC_HOME/artifacts on a tiny tmpfs that is then filled: an
#                 eval report and a training checkpoint fail to write, their
#                 jobs fail naming the path and the error, and everything
#                 stored before is intact (exit 77 = skipped when tmpfs cannot
#                 be mounted here)
#   server_restart_fast
#                 the server gets SIGKILL and a new one starts on the same
#                 MTC_HOME within 100 ms: the old pool is gone before the new
#                 server is up, nothing of it registers or reports there, no
#                 artifact is written between the kill and the restart, and
#                 the job resumes from its checkpoint and finishes
#   store_full_eval
#                 as store_full, during an evaluation: results that cannot
#                 be stored are not acknowledged and are run again; the job
#                 ends succeeded with every result stored once
#   store_full    all of MTC_HOME on a small tmpfs, filled mid-training so
#                 that the job store cannot be written: the server says why,
#                 refuses submissions, keeps serving reads, schedules
#                 nothing; once space is freed it writes what it held back
#                 and the job ends in a stored state, its events numbered
#                 without a gap or a duplicate, within its wall budget
#
# Usage: faults_test.sh BIN_DIR CASE. Prints FAULT-FIGURE lines with the
# measured figures.
set -euo pipefail
bin="$1"
case_name="$2"
tmp="$(mktemp -d /tmp/mtc-faults.XXXXXX)"
export MTC_HOME="$tmp/home"
mkdir -p "$MTC_HOME"
server_pid=""
mounted=""
stopped_pid=""
hb_ms=200
liveness=10  # 2 s: six engineers share 2 cores here, and a starved heartbeat is a false death
timeout_ms=$((hb_ms * liveness))

cleanup() {
  [ -n "$stopped_pid" ] && kill -CONT "$stopped_pid" 2>/dev/null
  if [ -n "$server_pid" ]; then
    kill "$server_pid" 2>/dev/null && wait "$server_pid" 2>/dev/null
  fi
  [ -n "$mounted" ] && umount "$mounted" 2>/dev/null
  rm -rf "$tmp"
}
trap cleanup EXIT
fail() {
  trap - ERR
  echo "FAULT TEST $case_name FAILED: $*" >&2
  echo "--- server log (tail)" >&2
  tail -60 "$tmp/server.log" >&2 || true
  exit 1
}
set -E
trap 'fail "command failed at line $LINENO: $BASH_COMMAND"' ERR
now_ms() { date +%s%3N; }
mtc() { "$bin/mtc" "$@"; }

# Milliseconds now without a fork (bash 5): for the restart-gap figure.
epoch_ms() { local t=${EPOCHREALTIME/./}; REPLY=$((t / 1000)); }
start_server() {  # start_server LOCAL_WORKERS (sets server_spawn_ms)
  [ ! -e "$MTC_HOME/server.json" ] || rm -f "$MTC_HOME/server.json"
  epoch_ms
  server_spawn_ms=$REPLY
  "$bin/mtc-server" --home "$MTC_HOME" --catalog "$tmp/catalog" --local-workers "$1" \
    --client-bind 'tcp://127.0.0.1:*' --cluster-bind 'tcp://127.0.0.1:*' \
    --heartbeat-ms "$hb_ms" --liveness "$liveness" >> "$tmp/server.log" 2>&1 &
  server_pid=$!
  for _ in $(seq 1 100); do [ -f "$MTC_HOME/server.json" ] && return 0; sleep 0.1; done
  fail "server did not start"
}
# child_pid MEMBER_ID: pid of the server's supervised child with that member id.
child_pid() { pgrep -P "$server_pid" -f -- "--member-id $1\$" | head -1; }
state_of() { mtc status "$1" | awk '{print $3}'; }
# wait_for SECONDS CMD...: polls CMD (a command or function) every 0.2 s.
wait_for() {
  local n=$(($1 * 5)); shift
  for _ in $(seq 1 "$n"); do "$@" && return 0; sleep 0.2; done
  return 1
}
updates_at_least() { [ "$(last_updates "$1")" -ge "$2" ]; }
worker_assigned() { [ -n "$(worker_of "$1")" ]; }
episodes_at_least() { [ "$(episodes_done "$1" "$2")" -ge "$3" ]; }
worker_other_than() { local w; w=$(worker_of "$1"); [ -n "$w" ] && [ "$w" != "$2" ]; }
is_state() { [ "$(state_of "$1")" = "$2" ]; }
not_running() { ! kill -0 "$1" 2>/dev/null; }
log_has() { grep -Eq -- "$1" "$tmp/server.log"; }
has_periodic_ckpt() { ls "$1" 2>/dev/null | grep -Eq '^ckpt-0*[1-9][0-9]*\.pb$'; }
events() { mtc events "$1"; }
# The value of the updates column of the newest event that has one.
last_updates() { events "$1" | awk -F, 'NR > 1 && $4 > 0 {u = $4} END {print u + 0}'; }
has_event() { local e; e=$(events "$1"); grep -q -- "$2" <<< "$e"; }
worker_of() {  # the worker currently assigned to a train job (newest "assigned" event)
  events "$1" | grep -o 'worker local-worker-[0-9]* assigned' | tail -1 | awk '{print $2}'
}
episodes_done() { events "$1" | grep -c "worker $2: episode" || true; }
# events_contiguous JOB: its events are numbered 1..n without a gap or a
# duplicate; sets n.
events_contiguous() {
  local seqs
  seqs=$(events "$1" | awk -F, 'NR > 1 {print $1}')
  n=$(echo "$seqs" | wc -l)
  [ "$(echo "$seqs" | sort -n | uniq | wc -l)" -eq "$n" ] || fail "duplicated events"
  [ "$(echo "$seqs" | tail -1)" -eq "$n" ] ||
    fail "events have a gap: $n events, last seq $(echo "$seqs" | tail -1)"
}
# All of MTC_HOME on a 24 MiB tmpfs (the store_full cases); exit 77 =
# skipped where none can be mounted.
home_on_small_tmpfs() {
  if ! mount -t tmpfs -o size=24m tmpfs "$MTC_HOME" 2>/dev/null; then
    echo "$case_name: cannot mount a tmpfs here (not root or no CAP_SYS_ADMIN): skipped"
    exit 77
  fi
  mounted="$MTC_HOME"
}
watch_ok() { timeout "$2" "$bin/mtc" watch "$1" > "$tmp/$1.watch" 2>&1; }
# A small training job with a wall-clock budget (the learner runs 100 to 2000
# updates/s here depending on the machine's load, so an update budget would
# end some jobs before the fault is injected).
# pick_victim JOB MIN_EPISODES: waits for the worker training JOB to finish
# MIN_EPISODES episodes; sets $victim (member id) and $pid (its process).
pick_victim() {
  wait_for 60 worker_assigned "$1" || fail "no worker assigned"
  victim=$(worker_of "$1")
  wait_for 60 episodes_at_least "$1" "$victim" "$2" || fail "$victim finished fewer than $2 episodes"
  pid=$(child_pid "$victim")
  [ -n "$pid" ] || fail "no pid for $victim"
}

submit_train() {  # submit_train MAX_WALL_S WORKERS [extra flags]
  local t="$1" w="$2"; shift 2
  mtc submit train --split train --penetration 1.0 --max-wall-s "$t" --episode-steps 150 \
    --checkpoint-every 100 --batch-size 64 --hidden 32,32 --workers "$w" "$@"
}

"$bin/mtc-scenarios" synth --out "$tmp/catalog" --demands 1000 > "$tmp/synth.log" 2>&1 || fail "synth"

case "$case_name" in
worker_kill)
  start_server 2
  job=$(submit_train 12 1)
  pick_victim "$job" 2
  t_kill=$(now_ms)
  kill -KILL "$pid"
  watch_ok "$job" 120 || { cat "$tmp/$job.watch"; fail "job did not succeed after the kill"; }
  events "$job" > "$tmp/events.csv"
  lost_line=$(grep "worker $victim lost" "$tmp/events.csv" | head -1)
  [ -n "$lost_line" ] || fail "the server never declared $victim lost"
  # The supervisor reaps its child and tells the scheduler at once (a remote
  # member would miss its heartbeats: worker_stop shows that path).
  how=$(echo "$lost_line" | grep -Eo "process exited: signal 9|missed heartbeats" || true)
  [ -n "$how" ] || fail "not detected by heartbeats: $lost_line"
  t_lost=$(echo "$lost_line" | cut -d, -f2)
  detect=$((t_lost - t_kill))
  [ "$detect" -le $((timeout_ms + 500)) ] ||
    fail "detected after $detect ms, heartbeat timeout $timeout_ms ms"
  assignment=$(echo "$lost_line" | grep -o 'assignment [^ ]*' | awk '{print $2}')
  reported=$(echo "$lost_line" | grep -o 'reported [0-9]*' | awk '{print $2}')
  # Another worker (or the restarted one) took the share after the loss.
  awk -F, -v t="$t_lost" '$2 >= t && /worker local-worker-[0-9]* assigned/' "$tmp/events.csv" |
    grep -q . || fail "no worker assigned after the loss"
  lease=$(grep "lease ended $victim/$assignment:" "$tmp/server.log" | head -1)
  [ -n "$lease" ] || fail "the learner did not end the lease $victim/$assignment"
  received=$(echo "$lease" | grep -o 'received [0-9]*' | awk '{print $2}')
  upto=$(echo "$lease" | grep -o 'produced up to [0-9]*' | awk '{print $4}')
  produced=$((reported > upto ? reported : upto))
  lost=$((produced - received))
  # Lower bound: what the worker reported or numbered beyond what arrived.
  # Bound: the open batch + the send queue (64 batches) + the PUSH HWM (64), 512 each.
  bound=$(((64 + 64 + 1) * 512))
  [ "$lost" -ge 0 ] && [ "$lost" -le "$bound" ] || fail "lost $lost transitions, bound $bound"
  echo "FAULT-FIGURE worker_kill: detected after $detect ms ($how; timeout $timeout_ms ms);" \
    "transitions produced >= $produced (last report $reported, batches up to $upto)," \
    "received $received, lost >= $lost (bound $bound); job $(state_of "$job")"
  ;;

learner_kill)
  start_server 2
  job=$(submit_train 15 2)
  wait_for 90 updates_at_least "$job" 250 ||
    fail "the learner did not reach 250 updates"
  pid=$(child_pid local-learner-0)
  [ -n "$pid" ] || fail "no learner pid"
  before=$(last_updates "$job")
  t_kill=$(now_ms)
  kill -KILL "$pid"
  watch_ok "$job" 120 || { cat "$tmp/$job.watch"; fail "job did not succeed after the kill"; }
  events "$job" > "$tmp/events.csv"
  lost_line=$(grep "learner local-learner-0 lost" "$tmp/events.csv" | head -1)
  [ -n "$lost_line" ] || fail "the server never declared the learner lost"
  t_lost=$(echo "$lost_line" | cut -d, -f2)
  detect=$((t_lost - t_kill))
  ready=$(awk -F, -v t="$t_lost" '$2 >= t && /learner local-learner-0 ready/' "$tmp/events.csv" |
    head -1)
  echo "$ready" | grep -q "resumed at update" || fail "the new learner did not resume: $ready"
  resumed=$(echo "$ready" | grep -o 'resumed at update [0-9]*' | awk '{print $4}')
  [ "$resumed" -gt 0 ] || fail "resumed at update 0"
  # Updates lost are those after the newest checkpoint: fewer than the interval.
  lost=$((before - resumed))
  [ "$lost" -lt 100 ] || fail "resumed at $resumed, $before updates were reported before the kill"
  # Both workers followed the new endpoints: the new learner got transitions from each.
  for w in local-worker-0 local-worker-1; do
    awk -v t="$t_lost" '/resuming job/ {r = 1} r && /lease at finish '"$w"'\//' "$tmp/server.log" |
      grep -q 'received [1-9]' || fail "$w sent nothing to the restarted learner"
  done
  final=$(last_updates "$job")
  [ "$final" -gt "$resumed" ] || fail "no update after the resume (ended at $final)"
  low=$((lost > 0 ? lost : 0))
  echo "FAULT-FIGURE learner_kill: detected after $detect ms (timeout $timeout_ms ms);" \
    "last reported updates $before, resumed at update $resumed (newest checkpoint):" \
    "updates lost in [$low, 99] (checkpoint interval 100); finished at $final updates;" \
    "job $(state_of "$job")"
  ;;

server_kill)
  start_server 1
  train=$(submit_train 15 1)
  ev=$(mtc submit eval --split test --methods notl --repeats 1 --horizon 60 --workers 1)
  wait_for 90 updates_at_least "$train" 150 ||
    fail "the learner did not reach 150 updates"
  [ "$(state_of "$ev")" = queued ] || fail "eval job is not queued"
  children=$(pgrep -P "$server_pid" | tr '\n' ' ')
  kill -KILL "$server_pid"
  wait "$server_pid" 2>/dev/null || true
  server_pid=""
  # Its pool goes with it (SIGKILL on parent death): no orphan keeps running,
  # writes into the artifacts or reports into the next server.
  for c in $children; do
    wait_for 10 not_running "$c" || fail "child $c outlived the server"
  done
  start_server 1
  watch_ok "$train" 120 || { cat "$tmp/$train.watch"; fail "train job did not finish"; }
  watch_ok "$ev" 60 || { cat "$tmp/$ev.watch"; fail "eval job did not finish"; }
  has_event "$train" "server restarted: job will resume" || fail "no resume event"
  resumed=$(events "$train" | grep -o 'resumed at update [0-9]*' | tail -1 | awk '{print $4}')
  [ -n "$resumed" ] && [ "$resumed" -gt 0 ] || fail "train job did not resume from a checkpoint"
  mtc results "$ev" --format csv > "$tmp/ev.csv"
  grep -q '^notl,.*,all,' "$tmp/ev.csv" || fail "no notl row"
  echo "FAULT-FIGURE server_kill: pool exited with the server; train resumed at update" \
    "$resumed and $(state_of "$train"), queued eval $(state_of "$ev")"
  ;;

worker_stop)
  start_server 2
  job=$(submit_train 20 1)
  pick_victim "$job" 1
  t_stop=$(now_ms)
  kill -STOP "$pid"
  stopped_pid="$pid"
  wait_for 10 has_event "$job" "worker $victim lost (missed heartbeats)" ||
    fail "$victim not declared dead"
  t_lost=$(events "$job" | grep "worker $victim lost" | head -1 | cut -d, -f2)
  detect=$((t_lost - t_stop))
  [ "$detect" -le $((timeout_ms + 500)) ] ||
    fail "detected after $detect ms, heartbeat timeout $timeout_ms ms"
  other=""
  wait_for 30 worker_other_than "$job" "$victim" ||
    fail "no other worker took over"
  other=$(worker_of "$job")
  wait_for 60 episodes_at_least "$job" "$other" 1 ||
    fail "$other finished no episode"
  [ "$(state_of "$job")" = running ] || fail "job no longer running when $victim wakes up"
  kill -CONT "$pid"
  stopped_pid=""
  # After waking, the victim's reports are refused by the server and its
  # transitions by the learner (lease ended); both are counted.
  wait_for 15 log_has "refused stale WorkerProgress from $victim|refused mtc.v1.WorkerProgress from unknown member '$victim'" ||
    fail "no stale report of $victim refused"
  wait_for 15 log_has "refused TransitionBatch from worker '$victim'" ||
    fail "no stale transitions of $victim refused by the learner"
  stale_reports=$(grep -Ec "refused stale [A-Za-z]+ from $victim|from unknown member '$victim'" \
    "$tmp/server.log")
  watch_ok "$job" 120 || { cat "$tmp/$job.watch"; fail "job did not succeed"; }
  # The learner logs each refused batch (the first 10, then every 1000th).
  stale_batches=$(grep -c "refused TransitionBatch from worker '$victim'" "$tmp/server.log")
  echo "FAULT-FIGURE worker_stop: declared dead after $detect ms (timeout $timeout_ms ms);" \
    "$other took over; after SIGCONT refused $stale_reports stale reports (server) and" \
    "$stale_batches stale batches (learner); job $(state_of "$job")"
  ;;

disk_full)
  art="$MTC_HOME/artifacts"
  mkdir -p "$art"
  if ! mount -t tmpfs -o size=2m tmpfs "$art" 2>/dev/null; then
    echo "disk_full: cannot mount a tmpfs here (not root or no CAP_SYS_ADMIN): skipped"
    exit 77
  fi
  mounted="$art"
  start_server 1
  # Job 1 stores a report while there is room.
  ev1=$(mtc submit eval --split test --methods notl --repeats 1 --horizon 40 --workers 1)
  watch_ok "$ev1" 60 || fail "first eval job failed"
  mtc results "$ev1" --format csv > "$tmp/ev1.before"
  sum1=$(sha256sum "$art/$ev1/report.pb" "$art/$ev1/report.md")
  # Job 2 trains while there is room, then the disk fills mid-run.
  train=$(submit_train 600 1 --checkpoint-every 50)
  wait_for 90 has_periodic_ckpt "$art/$train/checkpoints" ||
    fail "no periodic checkpoint"
  dd if=/dev/zero of="$art/filler" bs=64k 2> /dev/null || true  # until ENOSPC
  ckpts=$(ls "$art/$train/checkpoints/" | grep '\.pb$' | tr '\n' ' ')
  sums2=$(cd "$art/$train/checkpoints" && sha256sum $ckpts)
  wait_for 90 is_state "$train" failed ||
    fail "train job did not fail on the full disk"
  reason2=$(mtc status "$train")
  echo "$reason2" | grep -q "No space left on device" || fail "reason lacks the error: $reason2"
  echo "$reason2" | grep -q "$art/$train/checkpoints/ckpt-" || fail "reason lacks the path: $reason2"
  # Job 3: its report cannot be written.
  ev3=$(mtc submit eval --split test --methods notl --repeats 1 --horizon 40 --workers 1)
  if watch_ok "$ev3" 60; then fail "eval job succeeded on a full disk"; fi
  reason3=$(mtc status "$ev3")
  echo "$reason3" | grep -q "No space left on device" || fail "reason lacks the error: $reason3"
  echo "$reason3" | grep -q "$art/$ev3/report" || fail "reason lacks the path: $reason3"
  # Nothing stored before was damaged, nothing half-written is left.
  [ "$(sha256sum "$art/$ev1/report.pb" "$art/$ev1/report.md")" = "$sum1" ] || fail "report changed"
  mtc results "$ev1" --format csv | cmp -s - "$tmp/ev1.before" || fail "results of $ev1 changed"
  for c in $ckpts; do
    [ -f "$art/$train/checkpoints/$c" ] || fail "checkpoint $c was deleted"
  done
  [ "$(cd "$art/$train/checkpoints" && sha256sum $ckpts)" = "$sums2" ] || fail "checkpoints changed"
  mtc download "$train" checkpoint --out "$tmp/ckpt.pb" > "$tmp/dl.out" 2>&1 ||
    fail "checkpoint download: $(cat "$tmp/dl.out")"
  cmp -s "$tmp/ckpt.pb" "$art/$train/checkpoints/$(ls "$art/$train/checkpoints" | grep '\.pb$' | tail -1)" ||
    fail "downloaded checkpoint is not the newest one"
  leftovers=$(find "$art" -name '*.tmp.*' | wc -l)
  [ "$leftovers" -eq 0 ] || fail "$leftovers temporary files left behind"
  [ "$(sqlite3 "$MTC_HOME/jobs.sqlite" 'PRAGMA integrity_check')" = ok ] || fail "store damaged"
  [ "$(state_of "$ev1")" = succeeded ] || fail "$ev1 no longer succeeded"
  echo "FAULT-FIGURE disk_full: $train -> $(echo "$reason2" | cut -c1-400)"
  echo "FAULT-FIGURE disk_full: $ev3 -> $(echo "$reason3" | cut -c1-400)"
  echo "FAULT-FIGURE disk_full: $ev1 report and ${ckpts}intact, no temp files, store ok"
  ;;

server_restart_fast)
  start_server 1
  train=$(submit_train 25 1)
  wait_for 90 updates_at_least "$train" 150 || fail "the learner did not reach 150 updates"
  children=$(pgrep -P "$server_pid" | tr '\n' ' ')
  [ -n "$children" ] || fail "the server has no pool processes"
  old_inc=$(sed -n 's/.*"incarnation":"\([0-9a-f]*\)".*/\1/p' "$MTC_HOME/server.json")
  log_lines=$(wc -l < "$tmp/server.log")
  rm -f "$MTC_HOME/server.json"  # (the new server writes its own)
  # Nothing that forks between the kill and the new server's spawn.
  kill -KILL "$server_pid"
  epoch_ms
  t_kill=$REPLY
  server_pid=""
  start_server 1
  t_up=$(now_ms)
  gap=$((server_spawn_ms - t_kill))
  [ "$gap" -le 100 ] || fail "the new server started $gap ms after the kill (want <= 100)"
  # The old pool dies with its server (SIGKILL on parent death): gone (or a
  # zombie) before the new server has written server.json.
  alive=""
  for c in $children; do
    if [ -e "/proc/$c" ] && ! grep -q ') Z ' "/proc/$c/stat" 2>/dev/null; then alive="$alive $c"; fi
  done
  [ -z "$alive" ] || fail "old pool processes$alive still ran when the new server was up"
  new_inc=$(sed -n 's/.*"incarnation":"\([0-9a-f]*\)".*/\1/p' "$MTC_HOME/server.json")
  [ -n "$new_inc" ] && [ "$new_inc" != "$old_inc" ] || fail "incarnation did not change ($old_inc)"
  # No file of the job was written between the kill and the new server.
  written=$(find "$MTC_HOME/artifacts/$train" -type f -printf '%T@ %p\n' |
    awk -v a="$t_kill" -v b="$t_up" '{ms = $1 * 1000} ms > a + 1 && ms < b {print $2}')
  [ -z "$written" ] || fail "written between the kill and the restart: $written"
  watch_ok "$train" 120 || { cat "$tmp/$train.watch"; fail "train job did not finish"; }
  [ "$(state_of "$train")" = succeeded ] || fail "train job $(state_of "$train")"
  # Every member the new server registered is a new process.
  tail -n +$((log_lines + 1)) "$tmp/server.log" > "$tmp/new.log"
  regs=$(grep -o 'registered ([A-Z_]*, host [^,]*, pid [0-9]*)' "$tmp/new.log" | grep -o '[0-9]*)$' | tr -d ')')
  [ -n "$regs" ] || fail "the new server registered no member"
  for p in $regs; do
    for c in $children; do [ "$p" != "$c" ] || fail "old pool process $c registered with the new server"; done
  done
  resumed=$(events "$train" | grep -o 'resumed at update [0-9]*' | tail -1 | awk '{print $4}')
  [ -n "$resumed" ] && [ "$resumed" -gt 0 ] || fail "train job did not resume from a checkpoint"
  refused=$(grep -c "from unknown member" "$tmp/new.log" || true)
  echo "FAULT-FIGURE server_restart_fast: new server spawned $gap ms after SIGKILL, up after" \
    "$((t_up - t_kill)) ms; the old pool ($(echo $children | wc -w) processes) was gone by then;" \
    "$(echo $regs | wc -w) registrations, all new processes; $refused old-incarnation reports" \
    "refused; no artifact written in between; resumed at update $resumed, job succeeded"
  ;;

store_full_eval)
  home_on_small_tmpfs
  start_server 1
  ev=$(mtc submit eval --split test --methods notl,tl --repeats 4 --horizon 150 --workers 1)
  wait_for 60 has_event "$ev" "episodes: " || fail "no episode finished"
  [ "$(state_of "$ev")" = running ] || fail "$ev is not running when the disk fills"
  t_fill=$(now_ms)
  dd if=/dev/zero of="$MTC_HOME/filler" bs=16k 2> /dev/null || true  # until ENOSPC
  wait_for 60 log_has "job store: cannot write" || fail "the server did not notice the full store"
  t_noticed=$(now_ms)
  mtc status "$ev" > /dev/null || fail "status is not served while the store is full"
  sleep 3
  rm -f "$MTC_HOME/filler"
  t_freed=$(now_ms)
  wait_for 30 log_has "job store writable again" || fail "the server did not resume writing"
  watch_ok "$ev" 180 || true
  st=$(state_of "$ev")
  [ "$st" = succeeded ] || fail "$ev ended $st: $(mtc status "$ev")"
  kill "$server_pid"; wait "$server_pid" 2>/dev/null || true; server_pid=""
  stored=$(sqlite3 "$MTC_HOME/jobs.sqlite" "SELECT state FROM jobs WHERE id = '$ev'")
  [ "$stored" -eq 3 ] || fail "final state of $ev not stored (state $stored)"
  results=$(sqlite3 "$MTC_HOME/jobs.sqlite" "SELECT COUNT(*) FROM results WHERE job_id = '$ev'")
  unacked=$(grep -c "result not stored" "$tmp/server.log" || true)
  start_server 0
  total=$(events "$ev" | grep -o '[0-9]*/[0-9]* episodes' | tail -1 | cut -d/ -f2 | awk '{print $1}')
  [ "$results" -eq "$total" ] || fail "$results results stored for $total episodes"
  events_contiguous "$ev"
  echo "FAULT-FIGURE store_full_eval: store failure noticed $((t_noticed - t_fill)) ms after the" \
    "disk filled; freed after $((t_freed - t_noticed)) ms; $ev succeeded (stored) with" \
    "$results/$total results, each once ($unacked not acknowledged while full, run again);" \
    "$n events without gap or duplicate"
  ;;

store_full)
  home_on_small_tmpfs
  start_server 1
  budget=40
  train=$(submit_train "$budget" 1 --checkpoint-every 100000)
  wait_for 90 updates_at_least "$train" 50 || fail "the learner did not start"
  t_fill=$(now_ms)
  dd if=/dev/zero of="$MTC_HOME/filler" bs=16k 2> /dev/null || true  # until ENOSPC
  # Progress reports write every ~2 s: the store fails soon.
  wait_for 60 log_has "job store: cannot write" || fail "the server did not notice the full store"
  t_noticed=$(now_ms)
  if mtc submit eval --split test --methods notl --repeats 1 --horizon 20 > "$tmp/sub.out" 2>&1; then
    fail "a job was accepted while the store could not be written"
  fi
  grep -q "takes no jobs now" "$tmp/sub.out" || fail "submit refusal does not say why: $(cat "$tmp/sub.out")"
  mtc list > "$tmp/list.out" || fail "reads are not served while the store is full"
  grep -q "$train" "$tmp/list.out" || fail "list lost $train"
  sleep 3
  rm -f "$MTC_HOME/filler"
  t_freed=$(now_ms)
  wait_for 30 log_has "job store writable again" || fail "the server did not resume writing"
  watch_ok "$train" 180 || true
  st=$(state_of "$train")
  case "$st" in succeeded|failed) ;; *) fail "$train ended in state '$st'" ;; esac
  # Stored: the store itself says so (state column), after the server stops.
  kill "$server_pid"; wait "$server_pid" 2>/dev/null || true; server_pid=""
  stored=$(sqlite3 "$MTC_HOME/jobs.sqlite" "SELECT state FROM jobs WHERE id = '$train'")
  [ "$stored" -ge 3 ] || fail "final state of $train not stored (state $stored)"  # SUCCEEDED 3, FAILED 4
  start_server 0
  events_contiguous "$train"
  # Wall time from the submission event to the last one (the final state).
  wall=$(events "$train" | awk -F, 'NR == 2 {a = $2} {b = $2} END {print int((b - a) / 1000)}')
  [ "$wall" -le $((budget * 11 / 10 + 15)) ] || fail "ran $wall s on a $budget s budget"
  echo "FAULT-FIGURE store_full: store failure noticed $((t_noticed - t_fill)) ms after the disk" \
    "filled; submissions refused, reads served; freed after $((t_freed - t_noticed)) ms;" \
    "$train ended $st (stored), $n events without gap or duplicate, $wall s on a $budget s budget"
  ;;

*)
  echo "unknown case '$case_name'" >&2
  exit 2
  ;;
esac
echo "fault test $case_name: ok"
