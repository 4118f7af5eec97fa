#include "nn/mlp.h"

#include <cmath>
#include <string>

#include "common/status.h"
#include "nn/gemm.h"

namespace mtc::nn {

namespace {
// g[i] = 0 where the ReLU output a[i] is 0. Branch-free so that it
// vectorizes (a branch on random signs mispredicts half the time).
void ReluMask(const float* __restrict a, float* __restrict g, Eigen::Index n) {
  for (Eigen::Index i = 0; i < n; ++i) g[i] = a[i] > 0.0f ? g[i] : 0.0f;
}
}  // namespace

Mlp::Mlp(std::vector<int> sizes) : sizes_(std::move(sizes)) {
  MTC_CHECK(sizes_.size() >= 2, "Mlp needs at least an input and an output size");
  size_t off = 0;
  for (size_t l = 0; l + 1 < sizes_.size(); ++l) {
    MTC_CHECK(sizes_[l] > 0 && sizes_[l + 1] > 0, "Mlp layer sizes must be positive");
    offsets_.push_back(off);
    off += static_cast<size_t>(sizes_[l + 1]) * (static_cast<size_t>(sizes_[l]) + 1);
  }
  params_ = Eigen::VectorXf::Zero(static_cast<Eigen::Index>(off));
}

size_t Mlp::BiasOffset(int l) const {
  return offsets_[l] + static_cast<size_t>(sizes_[l + 1]) * static_cast<size_t>(sizes_[l]);
}

Eigen::Map<const Eigen::MatrixXf> Mlp::W(int l) const {
  return {params_.data() + offsets_[l], sizes_[l + 1], sizes_[l]};
}

Eigen::Map<const Eigen::VectorXf> Mlp::B(int l) const {
  return {params_.data() + BiasOffset(l), sizes_[l + 1]};
}

void Mlp::Product(int l, const Eigen::MatrixXf& x, Eigen::MatrixXf* y) const {
  // y = W(l) * x
  Gemm(false, false, sizes_[l + 1], static_cast<int>(x.cols()), sizes_[l], 1.0f,
       params_.data() + offsets_[l], sizes_[l + 1], x.data(), sizes_[l], 0.0f, y->data(),
       sizes_[l + 1]);
}

void Mlp::InitUniform(std::mt19937_64* rng) {
  for (int l = 0; l < num_layers(); ++l) {
    float bound = 1.0f / std::sqrt(static_cast<float>(sizes_[l]));
    std::uniform_real_distribution<float> u(-bound, bound);
    size_t n = static_cast<size_t>(sizes_[l + 1]) * (static_cast<size_t>(sizes_[l]) + 1);
    for (size_t i = 0; i < n; ++i) params_[static_cast<Eigen::Index>(offsets_[l] + i)] = u(*rng);
  }
}

void Mlp::Forward(const Eigen::MatrixXf& x, Eigen::MatrixXf* y) const {
  MTC_CHECK(x.rows() == input_dim(), "Mlp::Forward: input has " + std::to_string(x.rows()) +
                                         " rows, expected " + std::to_string(input_dim()));
  Eigen::MatrixXf h = x, next;
  for (int l = 0; l < num_layers(); ++l) {
    next.resize(sizes_[l + 1], h.cols());
    Product(l, h, &next);
    next.colwise() += B(l);
    if (l + 1 < num_layers()) next = next.cwiseMax(0.0f);
    h.swap(next);
  }
  y->swap(h);
}

void Mlp::ForwardTrain(const Eigen::MatrixXf& x, MlpCache* cache, Eigen::MatrixXf* y) const {
  MTC_CHECK(x.rows() == input_dim(), "Mlp::ForwardTrain: input has " + std::to_string(x.rows()) +
                                         " rows, expected " + std::to_string(input_dim()));
  cache->inputs.resize(static_cast<size_t>(num_layers()));
  cache->inputs[0] = x;
  for (int l = 0; l < num_layers(); ++l) {
    Eigen::MatrixXf& out = (l + 1 < num_layers()) ? cache->inputs[l + 1] : *y;
    out.resize(sizes_[l + 1], x.cols());
    Product(l, cache->inputs[l], &out);
    out.colwise() += B(l);
    if (l + 1 < num_layers()) out = out.cwiseMax(0.0f);
  }
}

void Mlp::Backward(const MlpCache& cache, const Eigen::MatrixXf& dy, float* grad,
                   Eigen::MatrixXf* dx) const {
  MTC_CHECK(cache.inputs.size() == static_cast<size_t>(num_layers()),
            "Mlp::Backward without a matching ForwardTrain");
  MTC_CHECK(dy.rows() == output_dim() && dy.cols() == cache.inputs[0].cols(),
            "Mlp::Backward: dy shape does not match the cached batch");
  Eigen::MatrixXf& delta = cache.delta;
  Eigen::MatrixXf& prev = cache.prev;
  delta = dy;
  for (int l = num_layers() - 1; l >= 0; --l) {
    const Eigen::MatrixXf& in = cache.inputs[static_cast<size_t>(l)];
    if (grad != nullptr) {
      Eigen::Map<Eigen::MatrixXf> gw(grad + offsets_[l], sizes_[l + 1], sizes_[l]);
      Eigen::Map<Eigen::VectorXf> gb(grad + BiasOffset(l), sizes_[l + 1]);
      // gw = delta * in^T
      Gemm(false, true, sizes_[l + 1], sizes_[l], static_cast<int>(delta.cols()), 1.0f,
           delta.data(), sizes_[l + 1], in.data(), sizes_[l], 0.0f, gw.data(), sizes_[l + 1]);
      gb = delta.col(0);
      for (Eigen::Index j = 1; j < delta.cols(); ++j) gb += delta.col(j);
    }
    if (l == 0 && dx == nullptr) break;
    prev.resize(sizes_[l], delta.cols());
    // prev = W^T * delta
    Gemm(true, false, sizes_[l], static_cast<int>(delta.cols()), sizes_[l + 1], 1.0f,
         params_.data() + offsets_[l], sizes_[l + 1], delta.data(), sizes_[l + 1], 0.0f,
         prev.data(), sizes_[l]);
    if (l > 0) ReluMask(in.data(), prev.data(), prev.size());
    delta.swap(prev);
  }
  if (dx != nullptr) *dx = delta;
}

void Mlp::GetParams(float* out) const {
  Eigen::Map<Eigen::VectorXf>(out, params_.size()) = params_;
}

void Mlp::SetParams(const float* in) {
  params_ = Eigen::Map<const Eigen::VectorXf>(in, params_.size());
}

Adam::Adam(size_t n, float lr, float beta1, float beta2, float eps)
    : lr_(lr),
      beta1_(beta1),
      beta2_(beta2),
      eps_(eps),
      m_(Eigen::VectorXf::Zero(static_cast<Eigen::Index>(n))),
      v_(Eigen::VectorXf::Zero(static_cast<Eigen::Index>(n))) {}

void Adam::Step(float* params, const float* grad) {
  ++t_;
  Eigen::Map<Eigen::VectorXf> p(params, m_.size());
  Eigen::Map<const Eigen::VectorXf> g(grad, m_.size());
  m_ = beta1_ * m_ + (1.0f - beta1_) * g;
  v_ = beta2_ * v_ + (1.0f - beta2_) * g.cwiseProduct(g);
  const double t = static_cast<double>(t_);
  const float bc1 = static_cast<float>(1.0 - std::pow(static_cast<double>(beta1_), t));
  const float bc2 = static_cast<float>(1.0 - std::pow(static_cast<double>(beta2_), t));
  const float step = lr_ / bc1;
  const float inv_sqrt_bc2 = 1.0f / std::sqrt(bc2);
  p.array() -= step * m_.array() / (v_.array().sqrt() * inv_sqrt_bc2 + eps_);
}

void Adam::SetState(const float* m, const float* v, uint64_t t) {
  m_ = Eigen::Map<const Eigen::VectorXf>(m, m_.size());
  v_ = Eigen::Map<const Eigen::VectorXf>(v, v_.size());
  t_ = t;
}

}  // namespace mtc::nn
