// Portable dense-layer kernel (project default flags: SSE2 on x86-64): 4-float
// registers, 1 panel (4 registers) x 2 columns = 8 accumulators of 16.
#define MTC_DENSE_KERNEL DenseGeneric
#define MTC_DENSE_WIDTH 4
#define MTC_DENSE_PANELS 1
#define MTC_DENSE_COLS 2
#include "nn/dense_kernel.inc"
