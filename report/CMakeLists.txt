# mtc_report: the paper's Table III from evaluation episodes (rows, Markdown,
# CSV). Pure functions on mtc.v1 messages; used by the server and the client.
add_library(mtc_report STATIC eval_report.cc)
target_link_libraries(mtc_report PUBLIC mtc_common PRIVATE mtc_warnings)
