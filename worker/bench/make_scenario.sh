#!/usr/bin/env bash
# Builds a benchmark scenario directory (one *.net.xml + one *.rou.xml) from one
# OSM map of the benchmark, the way the scenario pipeline does: passenger
# roads, roundabouts guessed, junctions joined, signals kept as static
# programs; randomTrips from fringe edges (-p 1.2 s = 3000 veh/h) + duarouter.
# The output is derived from OpenStreetMap data (ODbL): keep it out of the repo.
#
#   make_scenario.sh OSM_FILE OUT_DIR [PERIOD_S=1.2] [END_S=3600] [SEED=42]
set -euo pipefail
osm=${1:?OSM file}; out=${2:?output dir}; period=${3:-1.2}; end=${4:-3600}; seed=${5:-42}
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo}
py=/usr/bin/python3; [ -x "$py" ] || py=python3
mkdir -p "$out"
tmp=$(mktemp -d "$out/.build-XXXXXX")
trap 'rm -rf "$tmp"' EXIT
netconvert --osm-files "$osm" --keep-edges.by-vclass passenger --roundabouts.guess \
  --junctions.join --remove-edges.isolated --no-turnarounds --geometry.remove \
  --output-file "$tmp/scenario.net.xml" > "$tmp/netconvert.log" 2>&1 ||
  { echo "netconvert failed on $osm:" >&2; tail -5 "$tmp/netconvert.log" >&2; exit 1; }
"$py" "$SUMO_HOME/tools/randomTrips.py" -n "$tmp/scenario.net.xml" -o "$tmp/trips.xml" \
  -r "$tmp/scenario.rou.xml" -b 0 -e "$end" -p "$period" --fringe-factor max --seed "$seed" \
  --validate > "$tmp/randomtrips.log" 2>&1 ||
  { echo "randomTrips failed on $osm:" >&2; tail -5 "$tmp/randomtrips.log" >&2; exit 1; }
mv "$tmp/scenario.net.xml" "$tmp/scenario.rou.xml" "$out/"
echo "$out: $(grep -c '<vehicle ' "$out/scenario.rou.xml") vehicles"
