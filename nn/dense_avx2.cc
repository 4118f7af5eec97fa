// AVX2+FMA dense-layer kernel (only called when the CPU has them): a panel
// is two ymm registers, 1 panel x 6 columns = 12 accumulators of 16.
#define MTC_DENSE_KERNEL DenseAvx2
#define MTC_DENSE_WIDTH 8
#define MTC_DENSE_PANELS 1
#define MTC_DENSE_COLS 6
#include "nn/dense_kernel.inc"
