add_executable(bench_worker bench_worker.cc)
target_link_libraries(bench_worker PRIVATE mtc_worker SUMO::libsumocpp mtc_warnings)
