#!/usr/bin/env bash
# Measures the footprint of each role (peak RSS, CPU) on this machine with the
# real processes: mtc-server --local-workers 2 (one mtc-learner serve, two
# mtc-worker serve) on the main job's four real maps (synthetic topologies
# when ../shared/benchmark is absent), a training job with the default
# SAC sizes (256,256 hidden, batch 256, replay 5e4), then an evaluation job.
# The Kubernetes requests/limits (deploy/k8s/base) are sized from its output.
#
#   bash deploy/footprint.sh          (MTC_BUILD_DIR, MTC_FOOTPRINT_TRAIN_S=90)
#
# Prints, per role and phase: peak RSS (VmHWM, MiB), mean CPU used (cores),
# the highest CPU sample, and the demand: CPU time used plus time spent
# waiting for a CPU (/proc/PID/task/*/schedstat), which on a shared machine
# bounds from above what the role would use alone (a thread that wakes often
# waits at each wake-up on a loaded machine). The load average is printed.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="${MTC_BUILD_DIR:-$here/build}/bin"
train_s="${MTC_FOOTPRINT_TRAIN_S:-90}"
tmp="$(mktemp -d /tmp/mtc-footprint.XXXXXX)"
server_pid=""
cleanup() {
  [ -z "$server_pid" ] || { kill "$server_pid" 2>/dev/null; wait "$server_pid" 2>/dev/null || true; }
  [ -z "${sampler_pid:-}" ] || kill "$sampler_pid" 2>/dev/null || true
  rm -rf "$tmp"
}
trap cleanup EXIT
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
log() { printf '\033[1m[footprint %s]\033[0m %s\n' "$(date +%H:%M:%S)" "$*" >&2; }

bench="${MTC_BENCHMARK_DIR:-$here/../shared/benchmark}"
maps='^(train-intersection-map_47|train-roundabout-map_1|test-intersection-map-18-new|test-roundabout-map-19-new)$'
if [ -f "$bench/MANIFEST.csv" ] && [ -d "$bench/osm" ]; then
  log "catalog: the main job's four real maps from $bench, 1000 and 3000 veh/h"
  "$bin/mtc-scenarios" build --manifest "$bench/MANIFEST.csv" --osm-dir "$bench/osm" \
    --out "$tmp/catalog" --only "$maps" --demands 1000,3000 --jobs 1 >/dev/null 2>&1
else
  log "catalog: synthetic topologies (no benchmark maps at $bench), 1000 and 3000 veh/h"
  "$bin/mtc-scenarios" synth --out "$tmp/catalog" --demands 1000,3000 --jobs 1 >/dev/null 2>&1
fi
export MTC_HOME="$tmp/home"
"$bin/mtc-server" --home "$MTC_HOME" --catalog "$tmp/catalog" --local-workers 2 \
  --client-bind 'tcp://127.0.0.1:*' --cluster-bind 'tcp://127.0.0.1:*' >"$tmp/server.log" 2>&1 &
server_pid=$!
for _ in $(seq 1 100); do [ -f "$MTC_HOME/server.json" ] && break; sleep 0.1; done
export MTC_SERVER="$(sed -E 's/.*"client":"([^"]+)".*/\1/' "$MTC_HOME/server.json")"

# Sampler: every second, utime+stime (ticks) and VmRSS/VmHWM of the server and
# its children, tagged with the phase named in $tmp/phase.
echo idle >"$tmp/phase"
hz=$(getconf CLK_TCK)
sample() {
  while kill -0 "$server_pid" 2>/dev/null; do
    local phase pids
    phase=$(cat "$tmp/phase")
    pids="$server_pid $(pgrep -P "$server_pid" | tr '\n' ' ')"
    for p in $pids; do
      local role stat rss hwm sched
      role=$(tr '\0' ' ' <"/proc/$p/cmdline" 2>/dev/null | awk '{n=split($1,a,"/"); print a[n]}') || continue
      stat=$(awk '{print $14 + $15}' "/proc/$p/stat" 2>/dev/null) || continue
      rss=$(awk '/VmRSS/{print $2}' "/proc/$p/status" 2>/dev/null)
      hwm=$(awk '/VmHWM/{print $2}' "/proc/$p/status" 2>/dev/null)
      # ns running + ns waiting for a CPU, all threads: the CPU it would use
      # on an idle machine (this one is shared).
      sched=$(cat /proc/"$p"/task/*/schedstat 2>/dev/null | awk '{s += $1 + $2} END {print s + 0}')
      echo "$(date +%s.%N) $phase $p $role $stat $rss $hwm $sched"
    done
    sleep 1
  done
}
sample >"$tmp/samples" &
sampler_pid=$!
sleep 5
echo train >"$tmp/phase"
log "training ${train_s}s (default SAC sizes, 2 workers, 1000 and 3000 veh/h)"
train=$("$bin/mtc" submit train --split train --penetration 1.0 --max-wall-s "$train_s" --workers 2)
"$bin/mtc" watch "$train" >/dev/null
echo eval >"$tmp/phase"
log "evaluating (policy, notl, tl; 2 workers; horizon 1000)"
ev=$("$bin/mtc" submit eval --split test --methods "job:$train,notl,tl" --penetrations 1.0 \
  --repeats 1 --horizon 1000 --workers 2)
"$bin/mtc" watch "$ev" >/dev/null
echo done >"$tmp/phase"
sleep 2
kill "$sampler_pid" 2>/dev/null || true
wait "$sampler_pid" 2>/dev/null || true
sampler_pid=""

echo "# footprint per role: $(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg) at the end"
echo "# role phase peak_rss_mib mean_cpu_cores max_cpu_cores demand_cores samples"
echo "# (cpu: used; demand: used + waited for a CPU, i.e. what it would use unshared)"
awk -v hz="$hz" '
  { t=$1; ph=$2; pid=$3; role=$4; ticks=$5; rss=$6; hwm=$7; sched=$8
    if (role == "mtc-learner" || role == "mtc-worker" || role == "mtc-server") {
      if (pid in lt) {
        dt = t - lt[pid]; if (dt > 0) {
          c = (ticks - lk[pid]) / hz / dt
          key = role SUBSEP ph
          sum[key] += (ticks - lk[pid]) / hz; wall[key] += dt
          # A thread that exits takes its time with it: skip such intervals.
          if (sched >= ls[pid]) dem[key] += (sched - ls[pid]) / 1e9
          if (c > mx[key]) mx[key] = c
          n[key]++
        }
      }
      lt[pid] = t; lk[pid] = ticks; ls[pid] = sched
      key = role SUBSEP ph
      if (hwm / 1024 > peak[key]) peak[key] = hwm / 1024
    }
  }
  END {
    for (k in peak) { split(k, a, SUBSEP)
      printf "%s %s %.0f %.2f %.2f %.2f %d\n", a[1], a[2], peak[k], (wall[k] > 0 ? sum[k] / wall[k] : 0), mx[k], (wall[k] > 0 ? dem[k] / wall[k] : 0), n[k] }
  }' "$tmp/samples" | sort
"$bin/mtc" status "$train" | head -3
