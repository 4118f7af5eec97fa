mtc_add_gtest(test_nn SOURCES nn_test.cc LIBS mtc_nn TIMEOUT 60)
