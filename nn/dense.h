// Inference-only forward pass of an Mlp, for the worker's policy: the weights
// are repacked once into 16-row panels, and one kernel computes each layer's
// act(W x + b) for all columns (vehicles) at once, with the accumulators in
// registers and no packing per call. Eigen's GEMM (nn/gemm.h) repacks W on
// every product, which at the worker's batch sizes (tens to a few hundred
// RVs) is a fifth of the time.
//
// Same kernel choice as Gemm (run-time CPU check; MTC_GEMM_ISA forces one).
// Results equal Mlp::Forward up to float rounding (another summation order;
// FMA on AVX2/AVX-512).
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <new>
#include <vector>

#include "nn/mlp.h"

namespace mtc::nn {

// std::allocator with 64-byte (cache line, one AVX-512 register) alignment.
template <class T>
struct CacheAligned {
  using value_type = T;
  CacheAligned() = default;
  template <class U>
  CacheAligned(const CacheAligned<U>&) {}  // NOLINT: rebinding
  T* allocate(size_t n) {
    return static_cast<T*>(::operator new (n * sizeof(T), std::align_val_t{64}));
  }
  void deallocate(T* p, size_t) { ::operator delete (p, std::align_val_t{64}); }
  template <class U>
  bool operator==(const CacheAligned<U>&) const {
    return true;
  }
};

using AlignedFloats = std::vector<float, CacheAligned<float>>;

class PackedMlp {
 public:
  PackedMlp() = default;
  // Copies and repacks `net`'s parameters (later changes to net are not seen).
  explicit PackedMlp(const Mlp& net);

  int input_dim() const { return layers_.empty() ? 0 : layers_.front().in; }
  int output_dim() const { return layers_.empty() ? 0 : layers_.back().out; }

  // As Mlp::Forward: ReLU after every layer but the last. x: input_dim x n
  // (checked). Thread-safe (per-thread scratch).
  void Forward(const Eigen::MatrixXf& x, Eigen::MatrixXf* y) const;
  // For tests and benchmarks: with kernel `isa` (GemmIsaAvailable, checked).
  void ForwardWith(const char* isa, const Eigen::MatrixXf& x, Eigen::MatrixXf* y) const;

 private:
  struct Layer {
    int in = 0, out = 0, out_pad = 0;  // out_pad: out rounded up to 16
    AlignedFloats w;  // panel p (rows 16p..16p+15), then k, then row: w[(p*in + k)*16 + r]
    AlignedFloats b;  // out_pad, zero-padded
  };
  using Kernel = void (*)(const float* w, const float* b, int k, int rows_pad, const float* x,
                          int ldx, int n, float* y, int ldy, bool relu);
  void Run(Kernel kernel, const Eigen::MatrixXf& x, Eigen::MatrixXf* y) const;

  std::vector<Layer> layers_;
};

}  // namespace mtc::nn
