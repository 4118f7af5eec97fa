# mtc: the thin client. Links proto + ZeroMQ (through mtc_common) only:
# never SUMO, Eigen or SQLite.
add_executable(mtc main.cc)
target_link_libraries(mtc PRIVATE mtc_common mtc_report mtc_warnings)
