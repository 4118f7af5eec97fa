mtc_add_gtest(test_proto SOURCES proto_roundtrip_test.cc LIBS mtc_proto mtc_common)
