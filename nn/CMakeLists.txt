# mtc_nn: fully connected networks (forward, backward, Adam) and the
# inference-only policy shared by learner (training) and worker (inference).
add_library(mtc_nn STATIC mlp.cc policy.cc gemm_isa.cc gemm_generic.cc dense.cc dense_generic.cc)
target_include_directories(mtc_nn PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mtc_nn PUBLIC Eigen3::Eigen mtc_proto mtc_common PRIVATE mtc_warnings)

# Run-time dispatched GEMM kernels for x86-64 CPUs with AVX2+FMA or AVX-512:
# only these two files get the instruction-set flags, and they are only
# called after a CPU check (nn/gemm.h), so the library stays portable.
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$" AND
   CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_sources(mtc_nn PRIVATE gemm_avx2.cc gemm_avx512.cc dense_avx2.cc dense_avx512.cc)
  set_source_files_properties(gemm_avx2.cc PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma")
  set_source_files_properties(gemm_avx512.cc PROPERTIES COMPILE_OPTIONS
    "-mavx2;-mfma;-mavx512f;-mavx512dq;-mavx512vl;-mavx512bw;-Wno-maybe-uninitialized;-Wno-uninitialized")
  # (GCC 12 warns inside its own avx512fintrin.h for Eigen's packet transposes.)
  set_source_files_properties(gemm_isa.cc dense.cc PROPERTIES COMPILE_DEFINITIONS
    MTC_GEMM_X86_VARIANTS=1)
  # The dense-layer kernels (nn/dense.h) are written with vector extensions;
  # -ffp-contract=fast lets a*b+c become one FMA (ISO C++ mode turns it off).
  set_source_files_properties(dense_avx2.cc PROPERTIES COMPILE_OPTIONS
    "-mavx2;-mfma;-ffp-contract=fast")
  set_source_files_properties(dense_avx512.cc PROPERTIES COMPILE_OPTIONS
    "-mavx2;-mfma;-mavx512f;-mavx512dq;-mavx512vl;-mavx512bw;-ffp-contract=fast")
endif()

# Opt-in: compile the network math for this machine's CPU (AVX2/AVX-512,
# FMA) everywhere, not only in the dispatched GEMM. OFF by default so that
# committed builds stay portable. PUBLIC so that every target that
# instantiates Eigen kernels with these types agrees.
option(MTC_NATIVE "Compile mtc_nn and its users with -march=native" OFF)
if(MTC_NATIVE)
  target_compile_options(mtc_nn PUBLIC -march=native)
endif()
