// AVX2 + FMA kernel (compiled with -mavx2 -mfma; only called when the CPU has them).
#define Eigen mtc_eigen_avx2
#define MTC_GEMM_KERNEL GemmAvx2
#include "nn/gemm_kernel.inc"
