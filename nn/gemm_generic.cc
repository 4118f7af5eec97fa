// Portable kernel: compiled with the project's default flags.
#define MTC_GEMM_KERNEL GemmGeneric
#include "nn/gemm_kernel.inc"
