# mtc_nn: fully connected networks (forward, backward, Adam) and the
# inference-only policy shared by learner (training) and worker (inference).
add_library(mtc_nn STATIC mlp.cc policy.cc)
target_include_directories(mtc_nn PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mtc_nn PUBLIC Eigen3::Eigen mtc_proto mtc_common PRIVATE mtc_warnings)

# Opt-in: compile the network math for this machine's CPU (AVX2/AVX-512,
# FMA). OFF by default so that committed builds stay portable. PUBLIC so that
# every target that instantiates Eigen kernels with these types agrees.
option(MTC_NATIVE "Compile mtc_nn and its users with -march=native" OFF)
if(MTC_NATIVE)
  target_compile_options(mtc_nn PUBLIC -march=native)
endif()
