// Single-precision matrix product used by Mlp, with the kernel chosen at run
// time for the CPU it runs on: the portable build stays portable (SSE2) while
// machines with AVX2+FMA or AVX-512 use kernels compiled for them (Eigen's
// GEMM, built three times in separate translation units; see gemm_isa.cc).
// MTC_GEMM_ISA=generic|avx2|avx512 in the environment forces a kernel (the
// request is ignored, with a warning, when the CPU lacks it).
#pragma once

namespace mtc::nn {

// C (m x n) = alpha * op(A) * op(B) + beta * C, column-major with leading
// dimensions lda/ldb/ldc; op(X) = X^T when trans_x. beta == 0 ignores C's
// old contents (NaNs included). Thread-safe; single-threaded inside.
void Gemm(bool trans_a, bool trans_b, int m, int n, int k, float alpha, const float* a, int lda,
          const float* b, int ldb, float beta, float* c, int ldc);

// "avx512", "avx2" or "generic": the kernel Gemm uses.
const char* GemmIsa();

// For tests and benchmarks: whether kernel `isa` exists in this build and
// runs on this CPU, and Gemm through that kernel (checked: must be available).
bool GemmIsaAvailable(const char* isa);
void GemmWith(const char* isa, bool trans_a, bool trans_b, int m, int n, int k, float alpha,
              const float* a, int lda, const float* b, int ldb, float beta, float* c, int ldc);

}  // namespace mtc::nn
