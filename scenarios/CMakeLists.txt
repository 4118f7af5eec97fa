# mtc_scenarios: the benchmark pipeline (OSM -> SUMO network -> demands ->
# catalog) on top of mtc_catalog, and the mtc-scenarios CLI. Runs the
# SUMO tools (netconvert, duarouter, randomTrips.py, sumo) as subprocesses;
# never links libsumo.
find_package(pugixml REQUIRED)

# mtc_catalog: what a reader of a catalog needs (the server, the worker):
# catalog.json and scenario.json, selection, the manifest, the .net.xml
# reader. No SUMO tools, no downloads, no demand generation.
add_library(mtc_catalog STATIC catalog.cc manifest.cc net_reader.cc)
target_include_directories(mtc_catalog PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mtc_catalog
  PUBLIC mtc_common mtc_proto
  PRIVATE pugixml::pugixml mtc_warnings)

add_library(mtc_scenarios STATIC
  build.cc
  demand.cc
  download.cc
  geo.cc
  import.cc
  report.cc
  subprocess.cc
  sumo_check.cc
  synthetic.cc
  tools.cc
  topology.cc)
target_include_directories(mtc_scenarios PUBLIC ${PROJECT_SOURCE_DIR})
find_package(CURL REQUIRED)
target_link_libraries(mtc_scenarios
  PUBLIC mtc_catalog mtc_common mtc_proto
  PRIVATE CURL::libcurl pugixml::pugixml Threads::Threads mtc_warnings)
# Build-time defaults for the SUMO tools; every one can be overridden at run
# time (SUMO_HOME, PATH, MTC_NETCONVERT, ...), see tools.h.
target_compile_definitions(mtc_scenarios PRIVATE
  MTC_SUMO_BINARY="${SUMO_BINARY}"
  MTC_SUMO_NETCONVERT="${SUMO_NETCONVERT}"
  MTC_SUMO_DUAROUTER="${SUMO_DUAROUTER}"
  MTC_SUMO_HOME="${SUMO_HOME_DIR}")

add_executable(mtc-scenarios main.cc)
target_link_libraries(mtc-scenarios PRIVATE mtc_scenarios mtc_common mtc_warnings)
