#!/usr/bin/env bash
# The container test (too long for CI; run by hand, root or rootful podman):
#
#   bash deploy/container_test.sh
#
#   1. builds the image (deploy/container/image.sh: local Debian 12 base,
#      multi-stage build with ccache) and reports its size;
#   2. podman, host network: a catalog, then mtc-server, mtc-learner serve
#      and two mtc-worker serve, each its own container, only the server on
#      the volume (members get their content over the cluster API); from
#      the host, `mtc` submits a tiny training job and an evaluation job of
#      its policy against NoTL and TL, and fetches the results;
#   3. compose (deploy/compose.yaml, podman-compose): CURVE keys made by its
#      keygen service (a client without one is refused), the stack with two
#      workers, then scaled to three; the third registers by itself and runs
#      tasks of an evaluation job (shown from its log and the job's results).
#
# Needs: podman, runc, podman-compose, the dnsname CNI plugin
# (golang-github-containernetworking-plugin-dnsname) for the compose network,
# and a host build of `mtc` (bash deploy/setup.sh). Environment: MTC_BUILD_DIR,
# MTC_IMAGE (default localhost/mtc:latest), MTC_JOBS (compile jobs of the
# image build), MTC_CONTAINER_KEEP=1 leaves the containers running.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="${MTC_BUILD_DIR:-$here/build}/bin"
work="${MTC_CONTAINER_WORK:-$here/build-container}"
export MTC_IMAGE="${MTC_IMAGE:-localhost/mtc:latest}"
tag="mtc-ct-$$"
project="mtcct$$"
mkdir -p "$work"
source "$here/deploy/container/host_quirks.sh"
t_start=$(date +%s)
log() { printf '\033[1m[container-test %s +%ss]\033[0m %s\n' "$(date +%H:%M:%S)" "$(( $(date +%s) - t_start ))" "$*" >&2; }
fail() { echo "CONTAINER TEST FAILED: $*" >&2; exit 1; }
[ -x "$bin/mtc" ] || fail "$bin/mtc is missing: run 'bash deploy/setup.sh' first"
command -v podman-compose >/dev/null || fail "podman-compose is missing (apt-get install podman-compose)"

compose() { MTC_CLIENT_PORT="$compose_port" podman-compose -p "$project" -f "$here/deploy/compose.yaml" "$@"; }
cleanup() {
  [ "${MTC_CONTAINER_KEEP:-0}" = "1" ] && return
  podman rm -f -t 2 "$tag-server" "$tag-learner" "$tag-worker-1" "$tag-worker-2" >/dev/null 2>&1 || true
  podman volume rm -f "$tag-home" >/dev/null 2>&1 || true
  [ -z "${compose_port:-}" ] || compose down -v >/dev/null 2>&1 || true
  # podman-compose 1.0.3 leaves the named volumes and the network behind.
  podman volume rm -f "${project}_mtc-home" "${project}_mtc-keys" >/dev/null 2>&1 || true
  podman network rm -f "${project}_default" >/dev/null 2>&1 || true
}
trap cleanup EXIT
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
elapsed() { echo $(( $(date +%s) - $1 )); }

# 1. The image.
t=$(date +%s)
MTC_IMAGE="$MTC_IMAGE" bash "$here/deploy/container/image.sh" 2>&1 | tee "$work/image-build.log" | grep -E 'STEP|\[image|Hits|Misses|Cache size|rror' >&2 || true
podman image exists "$MTC_IMAGE" || fail "image build failed: see $work/image-build.log"
log "image $MTC_IMAGE ready in $(elapsed "$t") s; size $(podman image inspect "$MTC_IMAGE" --format '{{.Size}}' | awk '{printf "%.0f MB", $1 / 1e6}')"
podman volume create "$tag-home" >/dev/null
run_image() { podman run --rm -v "$tag-home:/var/lib/mtc" "$MTC_IMAGE" "$@"; }
[ "$(run_image id -u)" = "10001" ] || fail "the image does not run as uid 10001"

# 2. One container per role, host network.
t=$(date +%s)
run_image mtc-scenarios synth --out /var/lib/mtc/catalog --demands 1000 --jobs 1 >/dev/null ||
  fail "mtc-scenarios synth in the container"
log "catalog built in a container in $(elapsed "$t") s"
t=$(date +%s)
podman run -d --name "$tag-server" --network host -v "$tag-home:/var/lib/mtc" "$MTC_IMAGE" \
  mtc-server --client-bind 'tcp://127.0.0.1:*' --cluster-bind 'tcp://127.0.0.1:*' \
  --catalog /var/lib/mtc/catalog --heartbeat-ms 200 >/dev/null
for _ in $(seq 1 100); do podman logs "$tag-server" 2>/dev/null | grep -q '"cluster"' && break; sleep 0.2; done
endpoints=$(podman logs "$tag-server" 2>/dev/null | grep '"cluster"' | head -1)
[ -n "$endpoints" ] || { podman logs "$tag-server" >&2; fail "mtc-server did not start"; }
client=$(sed -E 's/.*"client":"([^"]+)".*/\1/' <<<"$endpoints")
cluster=$(sed -E 's/.*"cluster":"([^"]+)".*/\1/' <<<"$endpoints")
# The members share no volume with the server (issue 18): each its own home
# in its container; scenarios and policies come over the cluster API.
podman run -d --name "$tag-learner" --network host "$MTC_IMAGE" \
  mtc-learner serve --server "$cluster" --bind-host 127.0.0.1 --health-file /tmp/mtc-health >/dev/null
for i in 1 2; do
  podman run -d --name "$tag-worker-$i" --network host "$MTC_IMAGE" \
    mtc-worker serve --server "$cluster" --health-file /tmp/mtc-health >/dev/null
done
for _ in $(seq 1 100); do
  [ "$(podman logs "$tag-server" 2>&1 | grep -c 'registered (')" -ge 3 ] && break
  sleep 0.2
done
[ "$(podman logs "$tag-server" 2>&1 | grep -c 'registered (')" -ge 3 ] || fail "members did not register"
log "server + learner + 2 workers up and registered in $(elapsed "$t") s (client API $client)"
export MTC_SERVER="$client"
t=$(date +%s)
train=$("$bin/mtc" submit train --name container-test --split train --penetration 1.0 \
  --max-updates 300 --episode-steps 150 --checkpoint-every 100 --batch-size 64 --hidden 32,32 \
  --workers 2)
"$bin/mtc" watch "$train" >"$work/train.watch" || { cat "$work/train.watch" >&2; fail "train job"; }
log "train job $train succeeded in $(elapsed "$t") s: $(tail -1 "$work/train.watch")"
# The members' probes, as the compose file and the k8s manifests run them.
for c in "$tag-learner" "$tag-worker-1"; do
  podman exec "$c" sh -c 'test $(( $(date +%s) - $(stat -c %Y /tmp/mtc-health) )) -lt 20' ||
    fail "health probe of $c"
done
"$bin/mtc" list --limit 1 >/dev/null || fail "the server's probe request"
podman stats --no-stream --format '{{.Name}} {{.MemUsage}} {{.CPUPerc}}' \
  "$tag-server" "$tag-learner" "$tag-worker-1" "$tag-worker-2" >"$work/stats.txt" 2>/dev/null || true
t=$(date +%s)
ev=$("$bin/mtc" submit eval --split test --methods "job:$train,notl,tl" --penetrations 1.0 \
  --repeats 1 --horizon 150 --workers 2)
"$bin/mtc" watch "$ev" >"$work/eval.watch" || { cat "$work/eval.watch" >&2; fail "eval job"; }
"$bin/mtc" results "$ev" --format csv >"$work/results.csv"
for m in policy notl tl; do
  grep -q "^$m,.*,all," "$work/results.csv" || { cat "$work/results.csv" >&2; fail "no '$m' row"; }
done
log "eval job $ev succeeded in $(elapsed "$t") s; results:"
"$bin/mtc" results "$ev" --format md >&2
"$bin/mtc" download "$train" policy --out "$work/policy.pb" >/dev/null
[ -s "$work/policy.pb" ] || fail "policy download"
log "container memory/CPU (podman stats, after training):"; cat "$work/stats.txt" >&2
podman rm -f -t 5 "$tag-server" "$tag-learner" "$tag-worker-1" "$tag-worker-2" >/dev/null

# 3. Compose: 2 workers, then 3.
compose_port=$(free_port)
t=$(date +%s)
MTC_WORKERS=2 compose up -d >"$work/compose-up.log" 2>&1 || { cat "$work/compose-up.log" >&2; fail "compose up"; }
podman wait "${project}_catalog_1" >/dev/null 2>&1 || true
[ "$(podman inspect "${project}_catalog_1" --format '{{.State.ExitCode}}')" = "0" ] ||
  { podman logs "${project}_catalog_1" >&2; fail "compose catalog service"; }
podman wait "${project}_keygen_1" >/dev/null 2>&1 || true
[ "$(podman inspect "${project}_keygen_1" --format '{{.State.ExitCode}}')" = "0" ] ||
  { podman logs "${project}_keygen_1" >&2; fail "compose keygen service"; }
# The host's client: client.key and server.pub from the key volume.
for f in client.key server.pub; do
  podman run --rm -v "${project}_mtc-keys:/k:ro" "$MTC_IMAGE" cat "/k/$f" >"$work/$f"
done
chmod 600 "$work/client.key"
export MTC_SERVER="tcp://127.0.0.1:$compose_port"
if env -u MTC_CURVE_SECRET "$bin/mtc" list >/dev/null 2>"$work/nokey.err"; then
  fail "a client without a key was served by the compose server"
fi
export MTC_CURVE_SECRET="$work/client.key" MTC_CURVE_SERVER_KEY="$work/server.pub"
registered() { podman logs "${project}_server_1" 2>&1 | grep -c 'registered (' || true; }
for _ in $(seq 1 150); do [ "$(registered)" -ge 3 ] && break; sleep 0.2; done
[ "$(registered)" -ge 3 ] || { podman logs "${project}_server_1" >&2; fail "compose members did not register"; }
"$bin/mtc" list >/dev/null || fail "client API through the published port $compose_port"
log "compose stack up (keys, server, learner, 2 workers; CURVE) in $(elapsed "$t") s; without a key: $(head -1 "$work/nokey.err")"
t=$(date +%s)
# podman-compose 1.0.3 ignores --scale (it reads deploy.replicas): give both.
MTC_WORKERS=3 compose up -d --scale worker=3 worker >"$work/compose-scale.log" 2>&1 || true
w3="${project}_worker_3"
podman container exists "$w3" || { cat "$work/compose-scale.log" >&2; fail "no third worker container"; }
for _ in $(seq 1 150); do [ "$(registered)" -ge 4 ] && break; sleep 0.2; done
[ "$(registered)" -ge 4 ] || fail "the third worker did not register"
log "scaled to 3 workers: $w3 registered in $(elapsed "$t") s: $(podman logs "$w3" 2>&1 | grep registered | head -1)"
t=$(date +%s)
ev=$("$bin/mtc" submit eval --split test --methods notl,tl --penetrations 1.0 --repeats 2 \
  --horizon 150 --workers 3)
"$bin/mtc" watch "$ev" >"$work/eval3.watch" || { cat "$work/eval3.watch" >&2; fail "eval job on 3 workers"; }
# podman's log pipeline (conmon) can lag the container by a moment: a run
# failed here once with the line arriving just after the check. Poll.
in_log() { for _ in $(seq 1 50); do podman logs "$1" 2>&1 | grep -q "$2" && return 0; sleep 0.2; done; return 1; }
in_log "$w3" "starting assignment .* of $ev" ||
  { podman logs "$w3" >&2; fail "the third worker was given no work of $ev"; }
log "eval job $ev on 3 workers succeeded in $(elapsed "$t") s; the third worker's work:"
podman logs "$w3" 2>&1 | grep "assignment" >&2
"$bin/mtc" results "$ev" --format md >&2
# Training across the compose network: the learner's data sockets on its
# eth0 address, three workers streaming to it.
t=$(date +%s)
train=$("$bin/mtc" submit train --name compose-train --split train --max-wall-s 15 \
  --episode-steps 150 --batch-size 64 --hidden 32,32 --workers 3)
"$bin/mtc" watch "$train" >"$work/train3.watch" || { cat "$work/train3.watch" >&2; fail "train job on compose"; }
ready=$("$bin/mtc" events "$train" | grep -o 'learner [^ ]* ready at [^,"]*' | head -1)
log "train job $train on compose (3 workers, 15 s) succeeded in $(elapsed "$t") s; $ready; $(tail -1 "$work/train3.watch")"
in_log "$w3" "starting assignment .* of $train" || fail "the third worker did not train"
# No volume of the server's in any member (issue 18): their content came
# over the cluster API into their own homes.
for c in learner_1 worker_1 worker_3; do
  if podman inspect "${project}_$c" --format '{{range .Mounts}}{{.Name}} {{end}}' | grep -q "${project}_mtc-home"; then
    fail "${project}_$c mounts the server's volume"
  fi
done
# Its scenarios came by hash (fetched, or hits of the replicas' cache:
# podman-compose 1.0.3 gives the replicas of a service one volume for an
# anonymous one; the cache is safe for several processes), never linked
# from a path of the server's.
in_log "$w3" "content of task .*scenario \(fetched\|hit\)" || fail "the third worker got no scenario by hash"
if podman logs "$w3" 2>&1 | grep -q "files linked)"; then fail "the third worker read a file of the server's"; fi
# The compose healthchecks, run once by hand (podman runs them from systemd
# timers, which this host lacks).
for c in server_1 learner_1 worker_3; do
  podman healthcheck run "${project}_$c" >/dev/null || fail "healthcheck of ${project}_$c"
done
log "healthchecks of server, learner and worker 3: healthy"
podman ps --filter "label=com.docker.compose.project=$project" --format '{{.Names}} {{.Status}}' >&2
log "container test passed in $(elapsed "$t_start") s"
