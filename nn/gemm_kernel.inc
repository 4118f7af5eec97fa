// The body of one GEMM kernel; included by gemm_generic.cc, gemm_avx2.cc and
// gemm_avx512.cc with MTC_GEMM_KERNEL naming the function. The ISA variants
// rename the Eigen namespace first (#define Eigen ...) so that their
// instantiations, compiled with other instruction sets, can not be merged by
// the linker with the portable ones (one-definition rule); helpers here have
// internal linkage for the same reason, and no std:: template is used.
//
// Eigen's GEMM is called through its internal entry point with a persistent
// packing workspace per shape: the public `C.noalias() += A * B` allocates
// and frees ~256 KB of packing buffers per call, and glibc returns that
// memory to the kernel each time (heap trim), so every product paid page
// faults (5x slower at 256x256x256 on the development machine).
#include <Eigen/Core>

namespace mtc::nn::detail {
namespace {

using Blocking = Eigen::internal::gemm_blocking_space<Eigen::ColMajor, float, float, Eigen::Dynamic,
                                                      Eigen::Dynamic, Eigen::Dynamic, 1, false>;

struct CachedBlocking {
  int m = -1, n = -1, k = -1;
  Blocking* blocking = nullptr;  // owned by BlockingCache
};

// A handful of shapes per thread (an MLP update uses about a dozen); freed
// when the thread exits.
constexpr int kCacheSlots = 32;
struct BlockingCache {
  CachedBlocking slots[kCacheSlots];
  int next = 0;
  ~BlockingCache() {
    for (CachedBlocking& e : slots) delete e.blocking;
  }
};
thread_local BlockingCache tls_cache;

Blocking& BlockingFor(int m, int n, int k) {
  for (CachedBlocking& e : tls_cache.slots) {
    if (e.m == m && e.n == n && e.k == k) return *e.blocking;
  }
  CachedBlocking& e = tls_cache.slots[tls_cache.next];
  tls_cache.next = (tls_cache.next + 1) % kCacheSlots;
  delete e.blocking;
  e.blocking = new Blocking(m, n, k, 1, true);
  e.blocking->allocateAll();
  e.m = m;
  e.n = n;
  e.k = k;
  return *e.blocking;
}

template <int kOrderA, int kOrderB>
void Run(int m, int n, int k, float alpha, const float* a, int lda, const float* b, int ldb,
         float* c, int ldc) {
  Eigen::internal::general_matrix_matrix_product<Eigen::Index, float, kOrderA, false, float,
                                                 kOrderB, false, Eigen::ColMajor, 1>::
      run(m, n, k, a, lda, b, ldb, c, 1, ldc, alpha, BlockingFor(m, n, k), nullptr);
}

}  // namespace

void MTC_GEMM_KERNEL(bool trans_a, bool trans_b, int m, int n, int k, float alpha, const float* a,
                     int lda, const float* b, int ldb, float beta, float* c, int ldc) {
  Eigen::Map<Eigen::MatrixXf, 0, Eigen::OuterStride<>> cm(c, m, n, Eigen::OuterStride<>(ldc));
  if (beta == 0.0f) {
    cm.setZero();
  } else if (beta != 1.0f) {
    cm *= beta;
  }
  if (m == 0 || n == 0 || k == 0) return;
  // A row-major view with stride lda of a column-major matrix is its transpose.
  constexpr int kCol = Eigen::ColMajor, kRow = Eigen::RowMajor;
  if (!trans_a && !trans_b) {
    Run<kCol, kCol>(m, n, k, alpha, a, lda, b, ldb, c, ldc);
  } else if (trans_a && !trans_b) {
    Run<kRow, kCol>(m, n, k, alpha, a, lda, b, ldb, c, ldc);
  } else if (!trans_a && trans_b) {
    Run<kCol, kRow>(m, n, k, alpha, a, lda, b, ldb, c, ldc);
  } else {
    Run<kRow, kRow>(m, n, k, alpha, a, lda, b, ldb, c, ldc);
  }
}

}  // namespace mtc::nn::detail
