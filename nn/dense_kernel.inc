// The body of one dense-layer kernel (nn/dense.h); included by
// dense_generic.cc, dense_avx2.cc and dense_avx512.cc with MTC_DENSE_KERNEL
// naming the function, MTC_DENSE_WIDTH the floats per vector register (4, 8,
// 16) and MTC_DENSE_PANELS / MTC_DENSE_COLS the register block (panels of 16
// rows x columns). Written with GCC vector extensions so that one source
// compiles to SSE2, AVX2 or AVX-512 code (a vector type wider than the
// registers would be lowered through memory: the width must match); everything but the
// entry point has internal linkage (the variants must not be merged by the
// linker). The ISA variants are compiled with -ffp-contract=fast (FMA).
#include <cstddef>
#include <cstring>

namespace mtc::nn::detail {
namespace {

constexpr int kW = MTC_DENSE_WIDTH;                      // floats per register
constexpr int kV = 16 / kW;                              // registers per 16-row panel
// may_alias: W and b are float arrays read through this type.
typedef float Vec __attribute__((vector_size(4 * kW), __may_alias__));  // aligned to its size

// y[0:16P, 0:C] = act(W[0:16P, :] x[:, 0:C] + b): P panels (each k x 16,
// panel_stride floats apart) times C columns, P*kV*C accumulators.
template <int P, int C>
inline __attribute__((always_inline)) void Block(const float* w, size_t panel_stride,
                                                 const float* b, int k, const float* x, int ldx,
                                                 float* y, int ldy, bool relu) {
  constexpr int R = P * kV;  // registers per column
  Vec acc[R][C];
  for (int i = 0; i < R; ++i)
    for (int c = 0; c < C; ++c) acc[i][c] = Vec{};
  for (int kk = 0; kk < k; ++kk) {
    Vec wv[R];
    for (int p = 0; p < P; ++p)
      for (int v = 0; v < kV; ++v)
        wv[p * kV + v] = *reinterpret_cast<const Vec*>(w + p * panel_stride +
                                                       16 * static_cast<size_t>(kk) + kW * v);
    for (int c = 0; c < C; ++c) {
      const float xs = x[kk + static_cast<ptrdiff_t>(c) * ldx];
      for (int i = 0; i < R; ++i) acc[i][c] += wv[i] * xs;
    }
  }
  const Vec zero{};
  for (int i = 0; i < R; ++i) {
    const Vec bi = *reinterpret_cast<const Vec*>(b + kW * i);
    for (int c = 0; c < C; ++c) {
      Vec v = acc[i][c] + bi;
      if (relu) v = v > zero ? v : zero;
      std::memcpy(y + static_cast<ptrdiff_t>(c) * ldy + kW * i, &v, sizeof v);
    }
  }
}

// The last r < C columns, one block of exactly r.
template <int P, int C>
inline void Tail(int r, const float* w, size_t ps, const float* b, int k, const float* x, int ldx,
                 float* y, int ldy, bool relu) {
  if constexpr (C > 0) {
    if (r == C) {
      Block<P, C>(w, ps, b, k, x, ldx, y, ldy, relu);
    } else {
      Tail<P, C - 1>(r, w, ps, b, k, x, ldx, y, ldy, relu);
    }
  }
}

template <int P>
void Panels(const float* w, size_t ps, const float* b, int k, const float* x, int ldx, int n,
            float* y, int ldy, bool relu) {
  constexpr int C = MTC_DENSE_COLS;
  int j = 0;
  for (; j + C <= n; j += C) {
    Block<P, C>(w, ps, b, k, x + static_cast<ptrdiff_t>(j) * ldx, ldx,
                y + static_cast<ptrdiff_t>(j) * ldy, ldy, relu);
  }
  if (j < n) {
    Tail<P, C - 1>(n - j, w, ps, b, k, x + static_cast<ptrdiff_t>(j) * ldx, ldx,
                   y + static_cast<ptrdiff_t>(j) * ldy, ldy, relu);
  }
}

}  // namespace

// w: rows_pad/16 panels of k x 16 floats (64-byte aligned), b: rows_pad
// floats (aligned); x: k x n, leading dimension ldx; y: rows_pad x n, ldy.
void MTC_DENSE_KERNEL(const float* w, const float* b, int k, int rows_pad, const float* x, int ldx,
                      int n, float* y, int ldy, bool relu) {
  constexpr int P = MTC_DENSE_PANELS;
  const int panels = rows_pad / 16;
  const size_t ps = 16 * static_cast<size_t>(k);
  int p = 0;
  for (; p + P <= panels; p += P) {
    Panels<P>(w + p * ps, ps, b + 16 * p, k, x, ldx, n, y + 16 * p, ldy, relu);
  }
  for (; p < panels; ++p) {
    Panels<1>(w + p * ps, ps, b + 16 * p, k, x, ldx, n, y + 16 * p, ldy, relu);
  }
}

}  // namespace mtc::nn::detail
