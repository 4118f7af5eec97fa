# mtc-bench-learner: SAC update rate beside PyTorch, ingest rate over TCP.
add_executable(mtc-bench-learner bench_learner.cc)
target_link_libraries(mtc-bench-learner PRIVATE mtc_learner mtc_warnings)
