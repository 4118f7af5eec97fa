# Tests of the scenario pipeline: unit tests (sha256, manifest, geometry,
# topology, selection) and integration tests with the real SUMO tools on
# synthetic nets and a few small real maps from ../shared/benchmark.
find_package(pugixml REQUIRED)
mtc_add_gtest(test_scenarios
  SOURCES
    test_util.cc
    sha256_test.cc
    manifest_test.cc
    subprocess_test.cc
    topology_test.cc
    build_test.cc
    catalog_test.cc
    catalog_merge_test.cc
    download_test.cc
    report_test.cc
    roundabout_test.cc
  LIBS mtc_scenarios mtc_common pugixml::pugixml
  TIMEOUT 120)
