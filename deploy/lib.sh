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
