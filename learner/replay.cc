#include "learner/replay.h"

#include <algorithm>
#include <cmath>

#include "common/status.h"

namespace mtc::learner {

SumTree::SumTree(size_t capacity) : capacity_(capacity), leaves_(1) {
  MTC_CHECK(capacity > 0, "SumTree capacity must be > 0");
  while (leaves_ < capacity) leaves_ *= 2;
  tree_.assign(2 * leaves_, 0.0);
}

void SumTree::Set(size_t i, double p) {
  MTC_CHECK(i < capacity_, "SumTree::Set index out of range");
  MTC_CHECK(p >= 0 && std::isfinite(p), "SumTree priorities must be finite and >= 0");
  size_t node = leaves_ + i;
  tree_[node] = p;
  for (node /= 2; node >= 1; node /= 2) tree_[node] = tree_[2 * node] + tree_[2 * node + 1];
}

size_t SumTree::Find(double mass) const {
  MTC_CHECK(Total() > 0, "SumTree::Find on an empty tree");
  mass = std::clamp(mass, 0.0, Total());
  size_t node = 1;
  while (node < leaves_) {
    const double left = tree_[2 * node];
    const double right = tree_[2 * node + 1];
    if ((mass < left && left > 0) || right <= 0) {
      node = 2 * node;
    } else {
      mass -= left;
      node = 2 * node + 1;
    }
  }
  return node - leaves_;
}

PrioritizedReplay::PrioritizedReplay(size_t capacity, int obs_dim, int act_dim, float alpha,
                                     float eps)
    : capacity_(capacity),
      obs_dim_(obs_dim),
      act_dim_(act_dim),
      alpha_(alpha),
      eps_(eps),
      tree_(capacity),
      obs_(obs_dim, static_cast<Eigen::Index>(capacity)),
      action_(act_dim, static_cast<Eigen::Index>(capacity)),
      next_obs_(obs_dim, static_cast<Eigen::Index>(capacity)),
      reward_(static_cast<Eigen::Index>(capacity)),
      done_(static_cast<Eigen::Index>(capacity)) {}

void PrioritizedReplay::Insert(const float* obs, const float* action, float reward,
                               const float* next_obs, bool terminal) {
  const auto c = static_cast<Eigen::Index>(next_);
  obs_.col(c) = Eigen::Map<const Eigen::VectorXf>(obs, obs_dim_);
  action_.col(c) = Eigen::Map<const Eigen::VectorXf>(action, act_dim_);
  next_obs_.col(c) = Eigen::Map<const Eigen::VectorXf>(next_obs, obs_dim_);
  reward_[c] = reward;
  done_[c] = terminal ? 1.0f : 0.0f;
  tree_.Set(next_, max_priority_);
  next_ = (next_ + 1) % capacity_;
  size_ = std::min(size_ + 1, capacity_);
}

void PrioritizedReplay::Sample(int n, float beta, std::mt19937_64* rng, Batch* batch,
                               std::vector<uint32_t>* indices) const {
  MTC_CHECK(size_ > 0 && n > 0, "PrioritizedReplay::Sample on an empty buffer");
  batch->obs.resize(obs_dim_, n);
  batch->action.resize(act_dim_, n);
  batch->next_obs.resize(obs_dim_, n);
  batch->reward.resize(n);
  batch->done.resize(n);
  batch->weight.resize(n);
  indices->resize(static_cast<size_t>(n));
  const double total = tree_.Total();
  const double slice = total / n;
  std::uniform_real_distribution<double> u(0.0, 1.0);
  double max_w = 0;
  for (int j = 0; j < n; ++j) {
    size_t i = tree_.Find((j + u(*rng)) * slice);
    (*indices)[static_cast<size_t>(j)] = static_cast<uint32_t>(i);
    const auto c = static_cast<Eigen::Index>(i);
    batch->obs.col(j) = obs_.col(c);
    batch->action.col(j) = action_.col(c);
    batch->next_obs.col(j) = next_obs_.col(c);
    batch->reward[j] = reward_[c];
    batch->done[j] = done_[c];
    const double p = tree_.Get(i) / total;
    const double w = std::pow(static_cast<double>(size_) * p, -static_cast<double>(beta));
    batch->weight[j] = static_cast<float>(w);
    max_w = std::max(max_w, w);
  }
  batch->weight /= static_cast<float>(max_w);
}

void PrioritizedReplay::UpdatePriorities(const std::vector<uint32_t>& indices,
                                         const Eigen::VectorXf& td_abs) {
  MTC_CHECK(static_cast<Eigen::Index>(indices.size()) == td_abs.size(),
            "UpdatePriorities: one TD error per index");
  for (size_t k = 0; k < indices.size(); ++k) {
    float td = td_abs[static_cast<Eigen::Index>(k)];
    if (!std::isfinite(td)) td = 0;  // keep the tree valid; eps keeps it sampleable
    const double p = std::pow(static_cast<double>(std::abs(td)) + eps_, alpha_);
    tree_.Set(indices[k], p);
    max_priority_ = std::max(max_priority_, p);
  }
}

}  // namespace mtc::learner
