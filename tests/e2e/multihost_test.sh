#!/usr/bin/env bash
# Members on other hosts (issue 18), with real processes and real sockets:
# the server in one network namespace, a learner and two workers each in
# their own, joined by veth pairs on a bridge inside the server's namespace
# (addresses of this test's namespaces only). Every member runs as the user
# `nobody` with its own home and no read access to the server's home (mode
# 0700, holding the catalog and the artifacts), so everything a member gets
# comes over the cluster API (CURVE): scenarios and policies by hash into its
# cache, the learner's checkpoints and policy by upload.
#
#   1. a training job with periodic evaluation, then an evaluation job of its
#      policy against NoTL and TL: both succeed; the workers' caches fill;
#   2. the same evaluation again: the same metrics, every content a cache hit;
#   3. the same evaluation on one host (loopback, the server's own local
#      workers reading the catalog in place): the same metrics;
#   4. a third worker whose cache is read-only and a fourth whose cache disk
#      is full: their tasks fail naming why and run on the good worker; the
#      job succeeds;
#   5. a training job whose learner is killed: a learner on another host,
#      with an empty home, resumes it from the server's copy of the newest
#      checkpoint (fetched by hash), and the job succeeds.
# Prints the figures of the closing note: first-task content latency with a
# cold and a warm cache, bytes fetched per scenario and per policy version,
# bytes uploaded by the learner.
#
# Needs root (network namespaces, setpriv, tmpfs mounts): exits 77 (skipped)
# without. Usage: multihost_test.sh BIN_DIR
#
# Figures on the benchmark maps instead of the synthetic catalog:
#   MTC_MULTIHOST_CATALOG=DIR      a built catalog (linked into the server's home)
#   MTC_MULTIHOST_TRAIN_SELECT=..  selection flags of the training jobs (default --split train)
#   MTC_MULTIHOST_EVAL_SELECT=..   of the evaluation jobs (default --split test)
set -euo pipefail
bin="$1"
if [ "$(id -u)" != 0 ] || ! command -v ip >/dev/null || ! command -v setpriv >/dev/null; then
  echo "multihost: needs root, ip and setpriv: skipped"; exit 77
fi
tag="mh$$"
probe="${tag}p"
if ! ip netns add "$probe" 2>/dev/null; then
  echo "multihost: cannot create network namespaces here: skipped"; exit 77
fi
ip netns del "$probe"

tmp="$(mktemp -d /tmp/mtc-multihost.XXXXXX)"
chmod 755 "$tmp"
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
pids=()
mounts=()
namespaces=()
t_start=$(date +%s)
log() { printf '[multihost +%ss] %s\n' "$(( $(date +%s) - t_start ))" "$*" >&2; }
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
  for m in "${mounts[@]}"; do umount "$m" 2>/dev/null || true; done
  for n in "${namespaces[@]}"; do ip netns del "$n" 2>/dev/null || true; done
  [ "${MTC_MULTIHOST_KEEP:-0}" = 1 ] || rm -rf "$tmp"
}
trap cleanup EXIT
fail() {
  echo "MULTIHOST TEST FAILED: $*" >&2
  for f in "$tmp"/*.log; do echo "--- $f" >&2; tail -25 "$f" >&2 || true; done
  exit 1
}

# --- network: ns-s holds the bridge; each member namespace one veth to it.
srv="${tag}s"
ip netns add "$srv"; namespaces+=("$srv")
ip -n "$srv" link set lo up
ip -n "$srv" link add br0 type bridge
ip -n "$srv" addr add 10.213.0.1/24 dev br0
ip -n "$srv" link set br0 up
declare -A addr
n=2
for m in l l2 w1 w2 w3 w4; do
  ns="${tag}$m"
  ip netns add "$ns"; namespaces+=("$ns")
  ip link add "${tag}$m" type veth peer name "${tag}${m}x"
  ip link set "${tag}$m" netns "$srv"
  ip link set "${tag}${m}x" netns "$ns"
  ip -n "$srv" link set "${tag}$m" master br0 up
  ip -n "$ns" link set lo up
  ip -n "$ns" addr add "10.213.0.$n/24" dev "${tag}${m}x"
  ip -n "$ns" link set "${tag}${m}x" up
  addr[$m]="10.213.0.$n"
  n=$((n + 1))
done

# --- the server's home: root only. The catalog lives inside it.
shome="$tmp/server"
mkdir -p "$shome"
chmod 700 "$shome"
if [ -n "${MTC_MULTIHOST_CATALOG:-}" ]; then
  ln -s "$(cd "$MTC_MULTIHOST_CATALOG" && pwd)" "$shome/catalog"
else
  "$bin/mtc-scenarios" synth --out "$shome/catalog" --demands 1000 > /dev/null || fail "synth"
fi
read -r -a train_sel <<< "${MTC_MULTIHOST_TRAIN_SELECT:---split train}"
read -r -a eval_sel <<< "${MTC_MULTIHOST_EVAL_SELECT:---split test}"
keys="$tmp/keys"
mkdir -p "$keys"
"$bin/mtc" keygen --out "$keys/server" > /dev/null
"$bin/mtc" keygen --out "$keys/member" > /dev/null
"$bin/mtc" keygen --out "$keys/client" > /dev/null
cat "$keys/member.pub" > "$keys/members.allow"
cat "$keys/client.pub" > "$keys/clients.allow"

ip netns exec "$srv" "$bin/mtc-server" --home "$shome" --catalog "$shome/catalog" \
  --client-bind 'tcp://127.0.0.1:*' --cluster-bind 'tcp://10.213.0.1:*' --heartbeat-ms 200 \
  --curve-secret "$keys/server.key" --curve-allow-members "$keys/members.allow" \
  --curve-allow-clients "$keys/clients.allow" > "$tmp/server.log" 2>&1 &
pids+=($!)
for _ in $(seq 1 100); do [ -f "$shome/server.json" ] && break; sleep 0.1; done
[ -f "$shome/server.json" ] || fail "server did not start"
client=$(sed -n 's/.*"client":"\([^"]*\)".*/\1/p' "$shome/server.json")
cluster=$(sed -n 's/.*"cluster":"\([^"]*\)".*/\1/p' "$shome/server.json")
mtc() {
  ip netns exec "$srv" env MTC_SERVER="$client" MTC_CURVE_SECRET="$keys/client.key" \
    MTC_CURVE_SERVER_KEY="$keys/server.pub" "$bin/mtc" "$@"
}
log "server at $cluster (client API $client in its namespace)"

# --- members: user nobody, own home, own namespace. Their binaries are
# copied out of the build tree (a checkout under /root is not open to
# nobody); /tmp must let nobody run them.
mbin="$tmp/bin"
mkdir -p "$mbin"
cp "$bin/mtc-worker" "$bin/mtc-learner" "$mbin/"
chmod 755 "$mbin" "$mbin"/*
if ! setpriv --reuid 65534 --regid 65534 --clear-groups "$mbin/mtc-worker" --version > /dev/null 2>&1; then
  echo "multihost: user nobody cannot run binaries from $mbin (noexec /tmp?): skipped"; exit 77
fi
member() {  # member NAME ROLE [extra flags]
  local name="$1" role="$2"; shift 2
  local home="$tmp/home-$name"
  mkdir -p "$home"
  cp "$keys/member.key" "$keys/server.pub" "$home/"
  chown 65534:65534 "$home" "$home"/* 2>/dev/null || true  # a mounted cache keeps its owner
  chmod 700 "$home"
  local extra=()
  [ "$role" = learner ] && extra=(--bind-host "${addr[$name]}")
  ip netns exec "${tag}$name" setpriv --reuid 65534 --regid 65534 --clear-groups \
    env HOME="$home" SUMO_HOME="$SUMO_HOME" "$mbin/mtc-$role" serve --server "$cluster" \
    --home "$home" --curve-secret "$home/member.key" --curve-server-key "$home/server.pub" \
    "${extra[@]}" "$@" --member-id "$name" > "$tmp/$name.log" 2>&1 &
  pids+=($!)
}
# The point of the test: a member cannot read the server's files.
if setpriv --reuid 65534 --regid 65534 --clear-groups cat "$shome/catalog/catalog.json" \
  > /dev/null 2>&1; then
  fail "user nobody can read the server's home: the test would prove nothing"
fi
member l learner
member w1 worker
member w2 worker

# --- 1. train, then evaluate its policy.
train=$(mtc submit train --name multihost "${train_sel[@]}" --penetration 1.0 --max-updates 300 \
  --episode-steps 150 --checkpoint-every 100 --batch-size 64 --hidden 32,32 --workers 2 \
  --eval-every 150 --eval-split test)
mtc watch "$train" > "$tmp/train.watch" 2>&1 || { cat "$tmp/train.watch"; fail "train job did not succeed"; }
log "train $train succeeded"
mtc download "$train" policy --out "$tmp/policy.pb" > /dev/null || fail "no policy artifact"
mtc download "$train" checkpoint --out "$tmp/ckpt.pb" > /dev/null || fail "no checkpoint artifact"
[ -s "$tmp/policy.pb" ] && [ -s "$tmp/ckpt.pb" ] || fail "empty artifacts"
ls "$shome/artifacts/$train/checkpoints/" | grep -q '^ckpt-.*\.pb$' || fail "no uploaded checkpoint"
ls "$tmp/home-l/jobs/"*"-$train/checkpoints/" | grep -q '^ckpt-' || fail "the learner kept no checkpoint of its own"
grep -q "uploaded [1-9][0-9]* files" "$tmp/l.log" || fail "the learner logged no uploads"

evalspec=("${eval_sel[@]}" --methods "job:$train,notl,tl" --penetrations 1.0 --repeats 1 --horizon 150 --workers 2)
ev1=$(mtc submit eval "${evalspec[@]}")
mtc watch "$ev1" > "$tmp/ev1.watch" 2>&1 || { cat "$tmp/ev1.watch"; fail "eval job 1 did not succeed"; }
mtc results "$ev1" --format csv > "$tmp/ev1.csv"
log "eval $ev1 succeeded"
for w in w1 w2; do
  grep -q "content of task .* fetched [1-9][0-9]* bytes" "$tmp/$w.log" || fail "$w fetched nothing"
  [ -n "$(ls "$tmp/home-$w/cache/scenario" 2>/dev/null)" ] || fail "$w's cache is empty"
done

# --- 2. the same evaluation: same metrics, only cache hits.
marks=()
for w in w1 w2; do marks+=("$(wc -l < "$tmp/$w.log")"); done
ev2=$(mtc submit eval "${evalspec[@]}")
mtc watch "$ev2" > "$tmp/ev2.watch" 2>&1 || fail "eval job 2 did not succeed"
mtc results "$ev2" --format csv > "$tmp/ev2.csv"
cmp -s "$tmp/ev1.csv" "$tmp/ev2.csv" || { diff "$tmp/ev1.csv" "$tmp/ev2.csv" >&2; fail "eval 2 differs from eval 1"; }
# A worker fetches in the second job only what it never had (a scenario or
# the policy of tasks that ran on the other worker the first time); there
# are hits.
i=0
hits=0
for w in w1 w2; do
  head -n "${marks[i]}" "$tmp/$w.log" > "$tmp/$w.first"
  tail -n +"$((marks[i] + 1))" "$tmp/$w.log" > "$tmp/$w.second"
  i=$((i + 1))
  hits=$((hits + $(grep -c "content of task .*scenario hit" "$tmp/$w.second" || true)))
  while read -r key; do
    scen="${key%%|*}"
    if grep -q "content of task $scen|.*, scenario " "$tmp/$w.first"; then
      grep "content of task $scen|" "$tmp/$w.second" >&2
      fail "$w fetched scenario $scen again (its cache had it)"
    fi
  done < <(grep "content of task .*scenario fetched" "$tmp/$w.second" |
             sed 's/.*content of task \([^:]*\):.*/\1/')
  if grep -q "policy fetched" "$tmp/$w.second" && grep -q "policy \(hit\|fetched\)" "$tmp/$w.first"; then
    fail "$w fetched the policy again (its cache had it)"
  fi
done
[ "$hits" -gt 0 ] || fail "no cache hit in the second job"
log "eval $ev2: same results, $hits tasks' content from the caches, no content fetched twice"

# --- 3. the same evaluation on one host: the server's local workers on
# loopback, reading the catalog in place.
ohome="$tmp/onehost"
mkdir -p "$ohome/policies"
cp "$tmp/policy.pb" "$ohome/policies/policy.pb"
"$bin/mtc-server" --home "$ohome" --catalog "$shome/catalog" --local-workers 2 \
  --client-bind 'tcp://127.0.0.1:*' --cluster-bind 'tcp://127.0.0.1:*' --heartbeat-ms 200 \
  > "$tmp/onehost.log" 2>&1 &
pids+=($!)
for _ in $(seq 1 100); do [ -f "$ohome/server.json" ] && break; sleep 0.1; done
oclient=$(sed -n 's/.*"client":"\([^"]*\)".*/\1/p' "$ohome/server.json")
omtc() { MTC_SERVER="$oclient" "$bin/mtc" "$@"; }
ev3=$(omtc submit eval "${eval_sel[@]}" --methods "$ohome/policies/policy.pb,notl,tl" \
  --penetrations 1.0 --repeats 1 --horizon 150 --workers 2)
omtc watch "$ev3" > "$tmp/ev3.watch" 2>&1 || fail "one-host eval did not succeed"
omtc results "$ev3" --format csv > "$tmp/ev3.csv"
# Rows without the method column (job:<id> there, the file path here).
strip() { cut -d, -f2- "$1" | sort; }
[ "$(strip "$tmp/ev1.csv")" = "$(strip "$tmp/ev3.csv")" ] ||
  { diff <(strip "$tmp/ev1.csv") <(strip "$tmp/ev3.csv") >&2; fail "one host and several hosts differ"; }
log "one host ($ev3): the same metrics"

# --- 4. a worker whose cache is read-only, one whose cache disk is full.
for w in w3 w4; do mkdir -p "$tmp/home-$w/cache"; done
mount -t tmpfs -o size=1m,ro tmpfs "$tmp/home-w3/cache" 2>/dev/null && mounts+=("$tmp/home-w3/cache") ||
  fail "cannot mount a tmpfs"
mount -t tmpfs -o size=16k,uid=65534,gid=65534 tmpfs "$tmp/home-w4/cache" && mounts+=("$tmp/home-w4/cache")
# w4's disk is full before it starts.
dd if=/dev/zero of="$tmp/home-w4/cache/filler" bs=4k 2> /dev/null || true
member w3 worker
member w4 worker
sleep 1
ev4=$(mtc submit eval "${eval_sel[@]}" --methods notl --penetrations 1.0 --repeats 3 --horizon 60 --workers 4)
mtc watch "$ev4" > "$tmp/ev4.watch" 2>&1 || { cat "$tmp/ev4.watch"; fail "eval 4 did not succeed"; }
mtc events "$ev4" > "$tmp/ev4.events"
grep -q "failed on w3: .*Read-only file system" "$tmp/ev4.events" ||
  { cat "$tmp/ev4.events" >&2; fail "no task failed on w3 naming its read-only cache"; }
grep -q "failed on w4: .*disk is full" "$tmp/ev4.events" ||
  { grep "failed on" "$tmp/ev4.events" >&2; fail "no task failed on w4 naming its full disk"; }
grep "failed on w3" "$tmp/ev4.events" | head -1 | grep -q "$tmp/home-w3/cache" || fail "w3's reason lacks its cache path"
log "eval $ev4: tasks failed on w3 (read-only) and w4 (full) ran on w1/w2"

# --- 5. the learner dies; another one on another host resumes the job.
long=$(mtc submit train "${train_sel[@]}" --penetration 1.0 --max-wall-s 12 --episode-steps 150 \
  --checkpoint-every 200 --batch-size 64 --hidden 32,32 --workers 2)
for _ in $(seq 1 300); do
  ls "$shome/artifacts/$long/checkpoints/" 2>/dev/null | grep -qv 'ckpt-000000000000.pb' && break
  sleep 0.1
done
ls "$shome/artifacts/$long/checkpoints/" | grep -qv 'ckpt-000000000000.pb' || fail "no checkpoint uploaded"
lpid=$(pgrep -f -- "--member-id l\$" | head -1)
[ -n "$lpid" ] || fail "no learner process"
kill -9 "$lpid"
member l2 learner
mtc watch "$long" > "$tmp/long.watch" 2>&1 || { tail "$tmp/long.watch"; fail "the resumed job did not succeed"; }
mtc events "$long" > "$tmp/long.events"
grep -q "learner l2 ready .*resumed at update [1-9][0-9]* from server:artifacts/$long/checkpoints/ckpt-" "$tmp/long.events" ||
  { grep "learner" "$tmp/long.events" >&2; fail "l2 did not resume from the server's checkpoint"; }
log "train $long: learner l killed, l2 resumed it from the server's checkpoint ($(grep -o 'resumed at update [0-9]*' "$tmp/long.events" | tail -1))"

# --- figures.
echo "--- figures (catalog: ${MTC_MULTIHOST_CATALOG:-synthetic}; 2 CPU, load $(cut -d' ' -f1-3 /proc/loadavg))"
for w in w1 w2; do
  cold=$(grep -m1 "content of task .*scenario fetched" "$tmp/$w.log" | sed 's/.*content of task [^ ]*: //')
  warm=$(grep -m1 "content of task .*scenario hit" "$tmp/$w.second" 2>/dev/null | sed 's/.*content of task [^ ]*: //')
  echo "$w first task content: cold: $cold; warm: ${warm:-n/a}"
  grep "content of train job" "$tmp/$w.log" | sed 's/.*content of train job/  train job/'
done
echo "policy fetches: $(cat "$tmp/w1.log" "$tmp/w2.log" | grep -o 'policy fetched [0-9]* bytes' | sort | uniq -c | tr '\n' ';')"
grep "uploaded" "$tmp/l.log" | tail -1 | sed 's/.*learner for/learner for/'
echo "policy file $(stat -c %s "$tmp/policy.pb") bytes, checkpoint $(stat -c %s "$tmp/ckpt.pb") bytes"
echo "multihost: train $train, eval $ev1 / $ev2 (= one host $ev3), bad caches $ev4: ok"
