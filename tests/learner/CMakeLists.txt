mtc_add_gtest(test_learner
  SOURCES sac_test.cc replay_test.cc trainer_test.cc service_test.cc serve_test.cc
  LIBS mtc_learner TIMEOUT 100)
# serve_test runs the real executable.
add_dependencies(test_learner mtc-learner)
target_compile_definitions(test_learner PRIVATE MTC_LEARNER_EXE="$<TARGET_FILE:mtc-learner>")
