# One GoogleTest binary per module, in tests/<module>/. Each is added when
# present. mtc_add_gtest(NAME SOURCES ... LIBS ... [LABELS ...]) builds one
# test binary and registers its tests with CTest.
include(GoogleTest)

function(mtc_add_gtest name)
  cmake_parse_arguments(T "" "TIMEOUT" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main mtc_warnings)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
  if(NOT T_TIMEOUT)
    set(T_TIMEOUT 120)
  endif()
  # One variable only: a ';' inside ENVIRONMENT would split the property list
  # of gtest_discover_tests. Tests run in the source dir (WORKING_DIRECTORY).
  set(props TIMEOUT ${T_TIMEOUT} ENVIRONMENT "MTC_BINARY_DIR=${PROJECT_BINARY_DIR}")
  if(T_LABELS)
    list(APPEND props LABELS "${T_LABELS}")
  endif()
  gtest_discover_tests(${name}
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
    DISCOVERY_TIMEOUT 60
    PROPERTIES ${props})
endfunction()

# cli smoke tests: every executable answers --help and --version with exit 0.
function(mtc_add_cli_smoke target)
  add_test(NAME cli.${target}.help COMMAND ${target} --help)
  add_test(NAME cli.${target}.version COMMAND ${target} --version)
  set_tests_properties(cli.${target}.help PROPERTIES PASS_REGULAR_EXPRESSION "usage: ")
  set_tests_properties(cli.${target}.version PROPERTIES PASS_REGULAR_EXPRESSION "${PROJECT_VERSION}")
endfunction()

file(GLOB MTC_TEST_DIRS LIST_DIRECTORIES true ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(dir ${MTC_TEST_DIRS})
  if(IS_DIRECTORY ${dir} AND EXISTS ${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()

foreach(exe mtc mtc-server mtc-worker mtc-learner mtc-scenarios)
  if(TARGET ${exe})
    mtc_add_cli_smoke(${exe})
  endif()
endforeach()

# The thin client links neither SUMO nor SQLite (Eigen is header-only: the
# client's sources include none of it, see client/CMakeLists.txt).
if(TARGET mtc)
  add_test(NAME cli.mtc.links_no_sumo_or_sqlite
           COMMAND sh -c "ldd '$<TARGET_FILE:mtc>' | grep -E 'sumo|sqlite|eigen' && exit 1 || exit 0")
endif()

# The server reads catalogs only (mtc_catalog): nothing the pipeline alone
# uses (pugixml, libcurl) is linked into it.
if(TARGET mtc-server)
  add_test(NAME cli.mtc-server.links_no_pipeline
           COMMAND sh -c "ldd '$<TARGET_FILE:mtc-server>' | grep -E 'pugixml|curl' && exit 1 || exit 0")
endif()

# A directory named like a map file is named as a directory, not "no such file".
if(TARGET mtc-scenarios)
  file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/cli-fixtures/x.osm)
  add_test(NAME cli.mtc-scenarios.directory_as_map
           COMMAND mtc-scenarios import --map ${CMAKE_CURRENT_BINARY_DIR}/cli-fixtures/x.osm
                   --out ${CMAKE_CURRENT_BINARY_DIR}/cli-fixtures/out)
  set_tests_properties(cli.mtc-scenarios.directory_as_map PROPERTIES
    PASS_REGULAR_EXPRESSION "x.osm: is a directory, not a map file")
endif()

# Usage errors and per-command help of every executable (common/flags on CLI11).
if(TARGET mtc AND TARGET mtc-worker AND TARGET mtc-scenarios)
  add_test(NAME cli.usage COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_usage_test.sh
                                  ${CMAKE_BINARY_DIR}/bin)
  set_tests_properties(cli.usage PROPERTIES TIMEOUT 60)
endif()
