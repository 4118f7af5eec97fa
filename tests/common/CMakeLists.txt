mtc_add_gtest(test_common
  SOURCES transport_test.cc common_test.cc security_test.cc
  LIBS mtc_common)
