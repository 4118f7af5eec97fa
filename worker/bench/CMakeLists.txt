add_executable(bench_worker bench_worker.cc)
target_link_libraries(bench_worker PRIVATE mtc_worker mtc_nn mtc_common mtc_warnings)
target_compile_definitions(bench_worker PRIVATE MTC_SUMO_BINARY="${SUMO_BINARY}")
