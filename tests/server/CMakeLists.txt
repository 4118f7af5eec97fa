mtc_add_gtest(test_server
  SOURCES job_store_test.cc server_test.cc eval_report_test.cc supervisor_test.cc
  LIBS mtc_server mtc_common
  TIMEOUT 120)
