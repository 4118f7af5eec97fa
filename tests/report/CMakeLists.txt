# The paper's Table III from episodes (report/eval_report.h).
mtc_add_gtest(test_report SOURCES eval_report_test.cc LIBS mtc_report TIMEOUT 60)
