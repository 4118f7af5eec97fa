mtc_add_gtest(test_server
  SOURCES job_store_test.cc server_test.cc supervisor_test.cc
          eval_plan_test.cc members_test.cc artifacts_test.cc scheduler_test.cc
          periodic_eval_test.cc
  LIBS mtc_server mtc_cluster mtc_common
  TIMEOUT 120)

# Hostile peers on the control plane (issue 14): ctest -L security.
mtc_add_gtest(test_security
  SOURCES security_test.cc
  LIBS mtc_server mtc_cluster mtc_common
  LABELS security
  TIMEOUT 60)
