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

# A build on a full disk names the cause and the path; the catalog stays.
if(TARGET mtc-scenarios)
  add_test(NAME scenarios.disk_full
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/disk_full_test.sh $<TARGET_FILE_DIR:mtc-scenarios>)
  set_tests_properties(scenarios.disk_full PROPERTIES TIMEOUT 120 SKIP_RETURN_CODE 77
    ENVIRONMENT "SUMO_HOME=/usr/share/sumo")
endif()
