mtc_add_gtest(test_worker
  SOURCES observation_test.cc reward_test.cc env_test.cc rules_test.cc sumo_test.cc train_loop_test.cc serve_test.cc
  LIBS mtc_worker mtc_nn
  TIMEOUT 120)
target_compile_definitions(test_worker PRIVATE MTC_NETCONVERT="${SUMO_NETCONVERT}")
