#!/usr/bin/env bash
# Learning curve of a training job: episode returns (per worker episode) and
# SAC updates against environment steps, as CSV and a PNG (gnuplot); with
# periodic evaluation (--eval-every), also the held-out throughput rate and
# average wait of each evaluated snapshot against updates ($out-eval.png).
#
#   bash deploy/learning_curve.sh JOB_ID OUT_PREFIX
#
# Needs a running mtc-server (MTC_SERVER / MTC_HOME as for `mtc`).
set -euo pipefail
job="$1"
out="${2:-$job}"
bin="${MTC_BUILD_DIR:-$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/build}/bin"
"$bin/mtc" events "$job" > "$out-events.csv"
# Worker episode ends carry the episode return; keep those rows.
grep -E '^[0-9]+,.*,"worker .*episode' "$out-events.csv" |
  awk -F, '{print $5, $6, $4}' > "$out-returns.dat" || true
if [ ! -s "$out-returns.dat" ]; then
  echo "learning_curve: no episode events for $job" >&2
  exit 1
fi
# Moving average over 10 episodes.
awk '{ s[NR % 10] = $2; n = (NR < 10 ? NR : 10); t = 0; for (i in s) t += s[i];
       print $1, $2, t / n, $3 }' "$out-returns.dat" > "$out-curve.dat"
gnuplot <<GP
set terminal png size 900,500
set output "$out-curve.png"
set title "mtc training $job: episode return vs environment steps"
set xlabel "environment steps (all workers)"
set ylabel "episode return (sum of global reward)"
set y2label "SAC updates"
set y2tics
set key bottom right
plot "$out-curve.dat" using 1:2 with points pt 7 ps 0.4 title "episode return", \
     "$out-curve.dat" using 1:3 with lines lw 2 title "moving mean (10)", \
     "$out-curve.dat" using 1:4 axes x1y2 with lines dt 2 title "updates"
GP
echo "$out-curve.png"
# Periodic evaluations: rows "policy@<updates>,<pen>,all,thr,wait,coll,n".
if "$bin/mtc" results "$job" --format csv > "$out-eval.csv" 2>/dev/null; then
  grep -E '^policy@[0-9]+,[^,]*,all,' "$out-eval.csv" |
    awk -F, '{sub("policy@", "", $1); print $1, $4, $5, $6}' > "$out-eval.dat" || true
  if [ -s "$out-eval.dat" ]; then
    gnuplot <<GP
set terminal png size 900,500
set output "$out-eval.png"
set title "mtc training $job: periodic evaluation on held-out scenarios"
set xlabel "SAC updates"
set ylabel "throughput rate (1e-3)"
set y2label "average wait (s)"
set y2tics
set key top right
plot "$out-eval.dat" using 1:2 with linespoints lw 2 title "throughput rate", \
     "$out-eval.dat" using 1:3 axes x1y2 with linespoints dt 2 title "average wait", \
     "$out-eval.dat" using 1:4 axes x1y2 with linespoints dt 3 title "collisions / 1000 veh"
GP
    echo "$out-eval.png"
  fi
fi
