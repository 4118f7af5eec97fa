mtc_add_gtest(test_worker
  SOURCES observation_test.cc reward_test.cc env_test.cc rules_test.cc sumo_test.cc train_loop_test.cc serve_test.cc
          shield_test.cc
  LIBS mtc_worker mtc_nn
  TIMEOUT 120)
target_compile_definitions(test_worker PRIVATE MTC_NETCONVERT="${SUMO_NETCONVERT}")

# sumo-gui under Xvfb (skipped without xvfb-run or mtc-worker-gui).
if(TARGET mtc-worker AND TARGET mtc-scenarios)
  add_test(NAME worker.gui_screenshot
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/gui_test.sh ${CMAKE_BINARY_DIR}/bin
                   ${PROJECT_SOURCE_DIR}/models/mtc-conflict-v3.pb)
  set_tests_properties(worker.gui_screenshot PROPERTIES TIMEOUT 180 SKIP_RETURN_CODE 77
    ENVIRONMENT "SUMO_HOME=/usr/share/sumo")
endif()
