#include "worker/actions.h"

#include "common/status.h"
#include "nn/policy.h"

namespace mtc::worker {

void RandomActions::Act(const Eigen::MatrixXf& obs, Eigen::MatrixXf* actions) {
  std::uniform_real_distribution<float> u(-limit_, limit_);
  actions->resize(1, obs.cols());
  for (Eigen::Index j = 0; j < obs.cols(); ++j) (*actions)(0, j) = u(rng_);
}

PolicyActions::PolicyActions(std::shared_ptr<const nn::Policy> policy, bool deterministic,
                             uint64_t seed)
    : policy_(std::move(policy)), deterministic_(deterministic), rng_(seed) {
  MTC_CHECK(policy_ != nullptr, "PolicyActions needs a policy");
}

void PolicyActions::Act(const Eigen::MatrixXf& obs, Eigen::MatrixXf* actions) {
  if (obs.cols() == 0) {
    actions->resize(policy_->act_dim(), 0);
    return;
  }
  policy_->Act(obs, deterministic_, &rng_, actions);
}

uint64_t PolicyActions::version() const { return policy_->version(); }

void PolicyActions::SetPolicy(std::shared_ptr<const nn::Policy> policy) {
  MTC_CHECK(policy != nullptr, "SetPolicy(nullptr)");
  policy_ = std::move(policy);
}

}  // namespace mtc::worker
