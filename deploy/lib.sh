# Shared by the deploy scripts (sourced): a local mtc-server with its
# supervised learner and workers, stopped when the script exits.
#
# start_local_server NAME BIN HOME CATALOG WORKERS POLICY_DIR
#   starts BIN/mtc-server on loopback (any free ports), MTC_HOME = HOME,
#   evaluations may name policy files under POLICY_DIR; sets server_pid and
#   returns once HOME/server.json is written, or exits naming the log.
start_local_server() {
  local name="$1" bin="$2" home="$3" catalog="$4" workers="$5" policy_dir="$6"
  rm -f "$home/server.json"
  "$bin/mtc-server" --home "$home" --catalog "$catalog" --local-workers "$workers" \
    --policy-dir "$policy_dir" \
    --client-bind 'tcp://127.0.0.1:*' --cluster-bind 'tcp://127.0.0.1:*' \
    > "$home/server.log" 2>&1 &
  server_pid=$!
  trap 'kill $server_pid 2>/dev/null; wait $server_pid 2>/dev/null || true' EXIT
  for _ in $(seq 1 100); do
    [ -f "$home/server.json" ] && return 0
    kill -0 "$server_pid" 2>/dev/null || break
    sleep 0.1
  done
  echo "$name: mtc-server did not start; see $home/server.log:" >&2
  tail -5 "$home/server.log" >&2
  exit 1
}

# require_complete BIN JOB
#   returns when JOB succeeded with every episode of every cell (the
#   episodes and episodes_total columns of `mtc results --format csv` agree);
#   otherwise names the job's state or the cells with failed episodes on
#   stderr and exits 1, so that no table is built from a failed or partial
#   job. MTC_ALLOW_PARTIAL=1 turns the stop into a warning (the tables then
#   show episodes n/N where episodes failed).
require_complete() {
  local bin="$1" job="$2" state partial
  state="$("$bin/mtc" status "$job" | awk '{print $3}')"
  partial="$("$bin/mtc" results "$job" --format csv 2>/dev/null | awk -F, '
    NR == 1 { for (i = 1; i <= NF; i++) col[$i] = i; next }
    !("episodes_total" in col) { print "results without episodes_total (an older mtc?)"; exit }
    $col["episodes"] != $col["episodes_total"] {
      printf "%s at %s %s: %s/%s episodes; ", $col["method"], $col["penetration"], $col["subset"],
        $col["episodes"], $col["episodes_total"] }')"
  if [ "$state" = succeeded ] && [ -z "$partial" ]; then return 0; fi
  local why="job $job is ${state:-unknown}${partial:+; failed episodes: $partial}"
  if [ "${MTC_ALLOW_PARTIAL:-0}" = 1 ]; then
    echo "warning: $why (going on: MTC_ALLOW_PARTIAL=1)" >&2
    return 0
  fi
  echo "error: $why; no table written (set MTC_ALLOW_PARTIAL=1 to write it anyway, marked n/N)" >&2
  exit 1
}
