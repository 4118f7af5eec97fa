// AVX-512 kernel (compiled with -mavx512f/dq/vl/bw; only called when the CPU has them).
#define Eigen mtc_eigen_avx512
#define MTC_GEMM_KERNEL GemmAvx512
#include "nn/gemm_kernel.inc"
