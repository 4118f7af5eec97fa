// AVX-512 dense-layer kernel (only called when the CPU has it): 2 panels x 6
// columns = 12 zmm accumulators of 32.
#define MTC_DENSE_KERNEL DenseAvx512
#define MTC_DENSE_WIDTH 16
#define MTC_DENSE_PANELS 2
#define MTC_DENSE_COLS 6
#include "nn/dense_kernel.inc"
