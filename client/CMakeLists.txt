# mtc: the thin client. Links proto + ZeroMQ (through mtc_common) only:
# never SUMO, Eigen or SQLite.
add_executable(mtc main.cc cli.cc submit.cc watch.cc status.cc results.cc download.cc keygen.cc)
target_link_libraries(mtc PRIVATE mtc_common mtc_report mtc_warnings)
