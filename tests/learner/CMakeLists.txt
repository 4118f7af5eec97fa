mtc_add_gtest(test_learner
  SOURCES sac_test.cc replay_test.cc trainer_test.cc service_test.cc
  LIBS mtc_learner TIMEOUT 100)
