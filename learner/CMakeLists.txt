# mtc_learner: SAC, prioritized replay, samples-per-insert limiter, trainer
# and checkpoints (pure math, no sockets), plus the socket service around it.
add_library(mtc_learner STATIC
  sac.cc replay.cc rate_limiter.cc trainer.cc learner_service.cc)
target_include_directories(mtc_learner PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mtc_learner PUBLIC mtc_nn mtc_proto mtc_common Eigen3::Eigen
  PRIVATE mtc_warnings)

add_executable(mtc-learner main.cc serve.cc)
target_link_libraries(mtc-learner PRIVATE mtc_learner mtc_cluster mtc_warnings)

if(MTC_BUILD_BENCHMARKS AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/bench/CMakeLists.txt)
  add_subdirectory(bench)
endif()
