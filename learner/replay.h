// Proportional prioritized experience replay (Schaul et al. 2016) over a
// sum-tree. Storage is column-major Eigen, FIFO-overwritten when full.
// Memory: capacity * (2*obs_dim + act_dim + 2) floats, about 0.5 KB per
// transition at the paper's sizes (5e4 -> 24 MB, 1e6 -> 490 MB).
// Not thread-safe: owned by the training loop.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <random>
#include <vector>

#include "learner/sac.h"

namespace mtc::learner {

// Binary tree of partial sums over `capacity` non-negative leaves. Set and
// Find are O(log capacity); parents are recomputed from their children, so
// the sums never drift.
class SumTree {
 public:
  explicit SumTree(size_t capacity);
  size_t capacity() const { return capacity_; }
  // Sets leaf i (< capacity) to p >= 0 (checked).
  void Set(size_t i, double p);
  double Get(size_t i) const { return tree_[leaves_ + i]; }
  double Total() const { return tree_[1]; }
  // The leaf i whose cumulative range [prefix(i), prefix(i) + p_i) holds
  // `mass`; masses outside [0, Total()) are clamped. Never returns a leaf of
  // priority 0 while Total() > 0. Requires Total() > 0 (checked).
  size_t Find(double mass) const;

 private:
  size_t capacity_, leaves_;
  std::vector<double> tree_;  // 1-based heap layout; leaves at [leaves_, 2*leaves_)
};

class PrioritizedReplay {
 public:
  // alpha: priority exponent (0 = uniform); eps added to |TD error|.
  PrioritizedReplay(size_t capacity, int obs_dim, int act_dim, float alpha, float eps);

  // Stores one transition with the largest priority seen so far (1 at
  // first), overwriting the oldest when full. Arrays hold obs_dim/act_dim
  // floats; terminal = no bootstrap.
  void Insert(const float* obs, const float* action, float reward, const float* next_obs,
              bool terminal);

  size_t size() const { return size_; }
  size_t capacity() const { return capacity_; }

  // Stratified proportional sample of n transitions (one per equal slice of
  // the total priority) into *batch, with importance weights
  // w_i = (size * P(i))^-beta divided by the batch's largest weight.
  // *indices receives the slots, for UpdatePriorities. Requires size() > 0.
  void Sample(int n, float beta, std::mt19937_64* rng, Batch* batch,
              std::vector<uint32_t>* indices) const;

  // Sets priority (|td| + eps)^alpha for each sampled slot.
  void UpdatePriorities(const std::vector<uint32_t>& indices, const Eigen::VectorXf& td_abs);

  // P(i) = p_i^alpha / sum_k p_k^alpha, for tests and metrics.
  double Probability(size_t i) const { return tree_.Get(i) / tree_.Total(); }
  double max_priority() const { return max_priority_; }

 private:
  size_t capacity_;
  int obs_dim_, act_dim_;
  float alpha_, eps_;
  size_t size_ = 0, next_ = 0;
  double max_priority_ = 1.0;  // already raised to alpha
  SumTree tree_;
  Eigen::MatrixXf obs_, action_, next_obs_;
  Eigen::RowVectorXf reward_, done_;
};

}  // namespace mtc::learner
