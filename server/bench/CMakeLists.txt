# mtc-bench-server-load: reply latency of mtc-server under 200 polling clients,
# 50 submissions and 32 simulated members; checks that nothing was lost.
add_executable(mtc-bench-server-load bench_server_load.cc)
target_link_libraries(mtc-bench-server-load PRIVATE mtc_cluster mtc_common mtc_proto mtc_warnings)
target_include_directories(mtc-bench-server-load PRIVATE ${PROJECT_SOURCE_DIR})
