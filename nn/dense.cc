#include "nn/dense.h"

#include <algorithm>
#include <cstring>
#include <string>

#include "common/status.h"
#include "nn/gemm.h"

namespace mtc::nn {
namespace detail {
void DenseGeneric(const float*, const float*, int, int, const float*, int, int, float*, int, bool);
#if MTC_GEMM_X86_VARIANTS
void DenseAvx2(const float*, const float*, int, int, const float*, int, int, float*, int, bool);
void DenseAvx512(const float*, const float*, int, int, const float*, int, int, float*, int, bool);
#endif
}  // namespace detail

namespace {
constexpr int kPanel = 16;
// Columns per chunk (a multiple of every kernel's column block: 2 and 6).
constexpr int kChunkCols = 48;

using KernelFn = void (*)(const float*, const float*, int, int, const float*, int, int, float*, int,
                          bool);

KernelFn KernelFor(const std::string& isa) {
#if MTC_GEMM_X86_VARIANTS
  if (isa == "avx512") return &detail::DenseAvx512;
  if (isa == "avx2") return &detail::DenseAvx2;
#endif
  (void)isa;
  return &detail::DenseGeneric;
}

// Activations between layers, per thread (Forward is const and may run on
// several threads); grown, never shrunk.
struct Scratch {
  AlignedFloats a, b;
};
thread_local Scratch tls_scratch;
}  // namespace

PackedMlp::PackedMlp(const Mlp& net) {
  const std::vector<int>& sizes = net.sizes();
  std::vector<float> params(net.NumParams());
  net.GetParams(params.data());
  for (int l = 0; l < net.num_layers(); ++l) {
    Layer layer;
    layer.in = sizes[l];
    layer.out = sizes[l + 1];
    layer.out_pad = (layer.out + kPanel - 1) / kPanel * kPanel;
    layer.w.assign(static_cast<size_t>(layer.out_pad) * layer.in, 0.0f);
    layer.b.assign(static_cast<size_t>(layer.out_pad), 0.0f);
    // Mlp stores W column-major (out x in) at WeightOffset, then the bias.
    const float* w = params.data() + net.WeightOffset(l);
    const float* b = params.data() + net.BiasOffset(l);
    for (int r = 0; r < layer.out; ++r) {
      const int p = r / kPanel, q = r % kPanel;
      for (int k = 0; k < layer.in; ++k) {
        layer.w[(static_cast<size_t>(p) * layer.in + k) * kPanel + q] =
            w[static_cast<size_t>(k) * layer.out + r];
      }
      layer.b[static_cast<size_t>(r)] = b[r];
    }
    layers_.push_back(std::move(layer));
  }
}

void PackedMlp::Run(Kernel kernel, const Eigen::MatrixXf& x, Eigen::MatrixXf* y) const {
  MTC_CHECK(!layers_.empty(), "PackedMlp::Forward on an empty network");
  MTC_CHECK(x.rows() == input_dim(), "PackedMlp::Forward: input has " + std::to_string(x.rows()) +
                                         " rows, expected " + std::to_string(input_dim()));
  const int n = static_cast<int>(x.cols());
  y->resize(output_dim(), n);
  if (n == 0) return;
  // Column chunks through all layers: the activations between layers stay
  // in L1/L2 (2 x 256 x 48 floats) instead of spanning the whole batch.
  AlignedFloats* bufs[2] = {&tls_scratch.a, &tls_scratch.b};
  size_t widest = 0;
  for (const Layer& layer : layers_) widest = std::max(widest, static_cast<size_t>(layer.out_pad));
  const int chunk = std::min(n, kChunkCols);
  for (AlignedFloats* b : bufs) {
    if (b->size() < widest * static_cast<size_t>(chunk)) b->resize(widest * chunk);
  }
  const int rows = output_dim();
  for (int j0 = 0; j0 < n; j0 += chunk) {
    const int cols = std::min(chunk, n - j0);
    const float* in = x.data() + static_cast<ptrdiff_t>(j0) * x.rows();
    int ld_in = static_cast<int>(x.rows());
    for (size_t l = 0; l < layers_.size(); ++l) {
      const Layer& layer = layers_[l];
      AlignedFloats& out = *bufs[l % 2];
      const bool last = l + 1 == layers_.size();
      kernel(layer.w.data(), layer.b.data(), layer.in, layer.out_pad, in, ld_in, cols, out.data(),
             layer.out_pad, !last);
      in = out.data();
      ld_in = layer.out_pad;
    }
    for (int j = 0; j < cols; ++j) {
      std::memcpy(y->col(j0 + j).data(), in + static_cast<size_t>(j) * ld_in, sizeof(float) * rows);
    }
  }
}

void PackedMlp::Forward(const Eigen::MatrixXf& x, Eigen::MatrixXf* y) const {
  static const KernelFn kernel = KernelFor(GemmIsa());
  Run(kernel, x, y);
}

void PackedMlp::ForwardWith(const char* isa, const Eigen::MatrixXf& x, Eigen::MatrixXf* y) const {
  MTC_CHECK(GemmIsaAvailable(isa),
            std::string("PackedMlp::ForwardWith: kernel not available: ") + isa);
  Run(KernelFor(isa), x, y);
}

}  // namespace mtc::nn
