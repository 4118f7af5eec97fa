// Soft Actor-Critic (Haarnoja et al. 2018, with learned temperature) as pure
// math on Eigen batches: no sockets, no replay, no environment. The paper's
// hyper-parameters (Table II) are the defaults of SacConfig.
//
// Conventions:
// - Batches are column-major, one column per transition.
// - Actions in a Batch are in environment units, [-action_scale, action_scale].
//   Critics see the normalized action a / action_scale in [-1, 1].
// - The actor outputs (mean, log_std) per action dimension (nn/policy.h);
//   a = tanh(mean + exp(clamp(log_std)) * eps), eps ~ N(0, 1). log pi is the
//   density of the squashed action in [-1, 1]^A (the constant -A*log(scale)
//   of the final scaling is left out), with the stable correction
//   log(1 - tanh(u)^2) = 2 * (log 2 - u - softplus(-2u)).
// - done = 1 marks a terminal transition (no bootstrap); a time-limit end is
//   done = 0 and bootstraps from next_obs.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <random>

#include "common/status.h"
#include "mtc/v1/learner.pb.h"
#include "nn/mlp.h"

namespace mtc::learner {

// Returns `c` with every zero/empty field set to the paper's default.
mtc::v1::SacConfig WithSacDefaults(mtc::v1::SacConfig c);
// InvalidArgument naming the field when a (defaulted) config is unusable.
Status ValidateSacConfig(const mtc::v1::SacConfig& c);

struct Batch {
  Eigen::MatrixXf obs;        // obs_dim x B
  Eigen::MatrixXf action;     // act_dim x B, environment units
  Eigen::RowVectorXf reward;  // 1 x B
  Eigen::MatrixXf next_obs;   // obs_dim x B
  Eigen::RowVectorXf done;    // 1 x B: 1 terminal, 0 otherwise
  Eigen::RowVectorXf weight;  // 1 x B importance weights (1 for uniform sampling)
  int size() const { return static_cast<int>(obs.cols()); }
};

struct UpdateStats {
  double critic_loss = 0;  // sum over the twin critics of the weighted MSE
  double actor_loss = 0;
  double alpha = 0;  // temperature used in this update
  double alpha_loss = 0;
  double mean_q = 0;     // mean over batch and critics of Q(s, a)
  double mean_logp = 0;  // mean log pi of the actor's fresh actions
};

class Sac {
 public:
  // `config` is passed through WithSacDefaults; it must validate (checked).
  // Networks are initialized from config.seed; targets start equal to critics.
  explicit Sac(const mtc::v1::SacConfig& config);

  // One gradient step on each of: the twin critics, the actor, the
  // temperature; then Polyak-averages the targets. Noise is drawn from *rng.
  // *td_abs (B) receives |TD error| per transition (mean of the two critics),
  // for prioritized replay; may be null. Not thread-safe.
  UpdateStats Update(const Batch& batch, std::mt19937_64* rng, Eigen::VectorXf* td_abs);

  // The losses with their gradients, for fixed noise (act_dim x B), exposed
  // for gradient checks. grad pointers (NumParams of the matching network)
  // may be null. Not thread-safe (they share a workspace). CriticLoss: weighted MSE of both critics
  // against the target computed with the target critics and the actor at next_obs.
  double CriticLoss(const Batch& batch, const Eigen::MatrixXf& next_noise, float* grad1,
                    float* grad2, Eigen::VectorXf* td_abs, double* mean_q) const;
  // ActorLoss: mean(alpha * log pi(a|s) - min(Q1, Q2)(s, a)), a from the actor
  // at obs with `noise`. *actions (normalized, act_dim x B) and *logp (B) may be null.
  double ActorLoss(const Batch& batch, const Eigen::MatrixXf& noise, float* grad,
                   Eigen::MatrixXf* actions, Eigen::VectorXf* logp) const;
  // Temperature loss -log_alpha * mean(logp + target_entropy) and its gradient.
  double AlphaLoss(const Eigen::VectorXf& logp, float* grad) const;

  const mtc::v1::SacConfig& config() const { return config_; }
  const nn::Mlp& actor() const { return actor_; }
  const nn::Mlp& critic1() const { return critic1_; }
  const nn::Mlp& critic2() const { return critic2_; }
  const nn::Mlp& target1() const { return target1_; }
  const nn::Mlp& target2() const { return target2_; }
  nn::Mlp* mutable_actor() { return &actor_; }
  nn::Mlp* mutable_critic1() { return &critic1_; }
  nn::Mlp* mutable_critic2() { return &critic2_; }
  float log_alpha() const { return log_alpha_; }
  void set_log_alpha(float v) { log_alpha_ = v; }
  float alpha() const;
  uint64_t updates() const { return updates_; }

  // Writes networks, targets, temperature, optimizer moments and the update
  // count into *cp (other Checkpoint fields are left alone).
  void SaveState(mtc::v1::Checkpoint* cp) const;
  // Restores what SaveState wrote. InvalidArgument naming the field when a
  // size does not match this Sac's config; *this is unchanged then.
  Status LoadState(const mtc::v1::Checkpoint& cp);

 private:
  // [obs; a] with a already normalized, into *x.
  void CriticInput(const Eigen::MatrixXf& obs, const Eigen::MatrixXf& a, Eigen::MatrixXf* x) const;

  mtc::v1::SacConfig config_;
  int obs_dim_, act_dim_;
  float scale_;
  nn::Mlp actor_, critic1_, critic2_, target1_, target2_;
  nn::Adam actor_opt_, critic1_opt_, critic2_opt_, alpha_opt_;
  float log_alpha_;
  uint64_t updates_ = 0;
  // Gradient buffers, reused across updates.
  std::vector<float> g_actor_, g_critic1_, g_critic2_;
  // Activations and temporaries of the losses, reused across calls (so the
  // const loss functions are not thread-safe either).
  struct Workspace {
    nn::MlpCache actor_next, target1, target2, critic1, critic2, actor, critic1_pi, critic2_pi;
    Eigen::MatrixXf out_next, x, q1t, q2t, q1, q2, out, xa, q1a, q2a, dx1, dx2, dout;
  };
  mutable Workspace ws_;
};

}  // namespace mtc::learner
