// Where RV actions come from: a baseline or a policy network. A real seam
// (random baseline, network policy; tests use both).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <random>
#include <string>

namespace mtc::nn {
class Policy;
}

namespace mtc::worker {

class ActionSource {
 public:
  virtual ~ActionSource() = default;
  // obs: obs_dim x n (column per RV); *actions resized to 1 x n, each in
  // [-limit, limit]. n may be 0. Not thread-safe.
  virtual void Act(const Eigen::MatrixXf& obs, Eigen::MatrixXf* actions) = 0;
  // Version of the policy that chose the last actions (0 for baselines).
  virtual uint64_t version() const = 0;
};

// The `random` baseline: accelerations uniform in [-limit, limit], seeded.
class RandomActions final : public ActionSource {
 public:
  RandomActions(uint64_t seed, float limit = 10.0f) : rng_(seed), limit_(limit) {}
  void Act(const Eigen::MatrixXf& obs, Eigen::MatrixXf* actions) override;
  uint64_t version() const override { return 0; }

 private:
  std::mt19937_64 rng_;
  float limit_;
};

// The `full-throttle` baseline: every RV at the maximum acceleration.
class ConstantActions final : public ActionSource {
 public:
  explicit ConstantActions(float value) : value_(value) {}
  void Act(const Eigen::MatrixXf& obs, Eigen::MatrixXf* actions) override {
    actions->setConstant(1, obs.cols(), value_);
  }
  uint64_t version() const override { return 0; }

 private:
  float value_;
};

// A policy network (nn::Policy, the learner's own network code). The policy
// can be swapped between steps (SetPolicy); stochastic sampling is seeded.
class PolicyActions final : public ActionSource {
 public:
  PolicyActions(std::shared_ptr<const nn::Policy> policy, bool deterministic, uint64_t seed);
  void Act(const Eigen::MatrixXf& obs, Eigen::MatrixXf* actions) override;
  uint64_t version() const override;
  // Replaces the policy used by the next Act (non-null; checked).
  void SetPolicy(std::shared_ptr<const nn::Policy> policy);
  const nn::Policy& policy() const { return *policy_; }

 private:
  std::shared_ptr<const nn::Policy> policy_;
  bool deterministic_;
  std::mt19937_64 rng_;
};

}  // namespace mtc::worker
