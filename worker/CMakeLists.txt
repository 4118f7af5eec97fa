# mtc_worker: the paper's environment on libsumo, baselines, metrics, policy
# inference and the training loop; mtc-worker: its command line.
add_library(mtc_worker STATIC
  actions.cc env.cc observation.cc reward.cc rollout.cc scenario.cc serve.cc sumo_sim.cc
  train_loop.cc)
target_include_directories(mtc_worker PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mtc_worker
  PUBLIC mtc_proto mtc_common mtc_cluster mtc_catalog mtc_nn Eigen3::Eigen
  PRIVATE SUMO::libsumocpp mtc_warnings)

add_executable(mtc-worker main.cc)
target_link_libraries(mtc-worker PRIVATE mtc_worker mtc_common mtc_warnings)

if(MTC_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
