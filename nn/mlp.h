// Fully connected network with ReLU between layers and a linear output, on
// column-major float32 batches (features x batch, one column per sample).
//
// Parameters live in one contiguous vector (what PolicyWeights carries):
// layer by layer, W (out x in, column-major) then b (out). Gradients use the
// same layout, so Adam, Polyak averaging and checkpoints work on flat vectors.
// Value type; thread-compatible (const methods may run concurrently).
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <random>
#include <vector>

namespace mtc::nn {

// Activations kept by ForwardTrain for Backward: inputs[l] is the input of
// layer l (inputs[0] is x, inputs[l>0] are post-ReLU hidden activations).
// Backward's scratch lives here too, so that a cache reused across batches of
// one size allocates nothing after the first use.
struct MlpCache {
  std::vector<Eigen::MatrixXf> inputs;
  mutable Eigen::MatrixXf delta, prev;  // Backward scratch
};

class Mlp {
 public:
  // sizes = {in, hidden..., out}; at least two entries, all positive.
  // Parameters start at zero; call InitUniform (or SetParams) before use.
  explicit Mlp(std::vector<int> sizes);

  const std::vector<int>& sizes() const { return sizes_; }
  int num_layers() const { return static_cast<int>(sizes_.size()) - 1; }
  int input_dim() const { return sizes_.front(); }
  int output_dim() const { return sizes_.back(); }

  // PyTorch's nn.Linear default: W, b ~ U(-1/sqrt(in), 1/sqrt(in)); deterministic in *rng.
  void InitUniform(std::mt19937_64* rng);

  // Inference, no caching. x: input_dim x n; *y resized to output_dim x n.
  void Forward(const Eigen::MatrixXf& x, Eigen::MatrixXf* y) const;
  // Training forward: as Forward, and keeps what Backward needs in *cache.
  void ForwardTrain(const Eigen::MatrixXf& x, MlpCache* cache, Eigen::MatrixXf* y) const;
  // Back-propagates dy (output_dim x n, d loss / d y) through the batch of the
  // last ForwardTrain that filled `cache`. grad (NumParams floats, flat layout)
  // is overwritten with d loss / d params unless null; *dx (input_dim x n) gets
  // d loss / d x unless null. Skipping either saves its matrix products.
  void Backward(const MlpCache& cache, const Eigen::MatrixXf& dy, float* grad,
                Eigen::MatrixXf* dx) const;

  size_t NumParams() const { return static_cast<size_t>(params_.size()); }
  void GetParams(float* out) const;  // flattened: per layer W (out x in, column-major) then b (out)
  void SetParams(const float* in);
  const float* params() const { return params_.data(); }
  float* mutable_params() { return params_.data(); }
  // Offsets of layer l's W and b inside the flat vector.
  size_t WeightOffset(int layer) const { return offsets_[layer]; }
  size_t BiasOffset(int layer) const;

 private:
  // *y (already sized out x n) = W(l) * x, through the dispatched Gemm.
  void Product(int l, const Eigen::MatrixXf& x, Eigen::MatrixXf* y) const;
  Eigen::Map<const Eigen::MatrixXf> W(int l) const;
  Eigen::Map<const Eigen::VectorXf> B(int l) const;

  std::vector<int> sizes_;
  std::vector<size_t> offsets_;  // start of layer l's W
  Eigen::VectorXf params_;
};

// Adam (Kingma & Ba) on a flat parameter vector, with bias correction.
// Thread-compatible value type.
class Adam {
 public:
  Adam(size_t n, float lr, float beta1 = 0.9f, float beta2 = 0.999f, float eps = 1e-8f);
  // params -= lr * mhat / (sqrt(vhat) + eps), both arrays of size().
  void Step(float* params, const float* grad);
  size_t size() const { return static_cast<size_t>(m_.size()); }
  float lr() const { return lr_; }
  uint64_t t() const { return t_; }
  const Eigen::VectorXf& m() const { return m_; }
  const Eigen::VectorXf& v() const { return v_; }
  // Restores moments and step count (sizes must equal size(); checked).
  void SetState(const float* m, const float* v, uint64_t t);

 private:
  float lr_, beta1_, beta2_, eps_;
  Eigen::VectorXf m_, v_;
  uint64_t t_ = 0;
};

}  // namespace mtc::nn
