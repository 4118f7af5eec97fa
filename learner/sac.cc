#include "learner/sac.h"

#include <cmath>
#include <string>
#include <vector>

namespace mtc::learner {
namespace {

constexpr float kLogStdMin = -20.0f;  // = nn::kLogStdMin
constexpr float kLogStdMax = 2.0f;    // = nn::kLogStdMax
constexpr float kHalfLog2Pi = 0.91893853320467274f;
constexpr float kLog2 = 0.69314718055994531f;

std::vector<int> NetSizes(int in, const mtc::v1::SacConfig& c, int out) {
  std::vector<int> sizes = {in};
  for (uint32_t h : c.hidden()) sizes.push_back(static_cast<int>(h));
  sizes.push_back(out);
  return sizes;
}

// Stable softplus(x) = log(1 + e^x).
Eigen::ArrayXXf Softplus(const Eigen::ArrayXXf& x) {
  return x.max(0.0f) + (-x.abs()).exp().log1p();
}

// The squashed Gaussian of the actor's raw output `out` (2A x B) for fixed
// noise (A x B).
struct Squashed {
  Eigen::ArrayXXf std_dev;   // A x B
  Eigen::ArrayXXf in_range;  // A x B, 1 where log_std was not clamped
  Eigen::ArrayXXf a;         // tanh(u), A x B
  Eigen::RowVectorXf logp;   // 1 x B
};

void Squash(const Eigen::MatrixXf& out, const Eigen::MatrixXf& noise, int act_dim, Squashed* s) {
  Eigen::ArrayXXf raw_ls = out.bottomRows(act_dim).array();
  Eigen::ArrayXXf ls = raw_ls.max(kLogStdMin).min(kLogStdMax);
  s->in_range = ((raw_ls >= kLogStdMin) && (raw_ls <= kLogStdMax)).cast<float>();
  s->std_dev = ls.exp();
  const Eigen::ArrayXXf eps = noise.array();
  Eigen::ArrayXXf u = out.topRows(act_dim).array() + s->std_dev * eps;
  s->a = u.tanh();
  Eigen::ArrayXXf per_dim =
      -0.5f * eps.square() - ls - kHalfLog2Pi - 2.0f * (kLog2 - u - Softplus(-2.0f * u));
  s->logp = per_dim.colwise().sum().matrix();
}

Eigen::MatrixXf DrawNoise(int rows, int cols, std::mt19937_64* rng) {
  std::normal_distribution<float> normal(0.0f, 1.0f);
  Eigen::MatrixXf n(rows, cols);
  for (Eigen::Index i = 0; i < n.size(); ++i) n.data()[i] = normal(*rng);
  return n;
}

void ToState(const nn::Adam& opt, mtc::v1::AdamState* s) {
  s->mutable_m()->Assign(opt.m().data(), opt.m().data() + opt.m().size());
  s->mutable_v()->Assign(opt.v().data(), opt.v().data() + opt.v().size());
  s->set_t(opt.t());
}

void Polyak(const nn::Mlp& src, float tau, nn::Mlp* dst) {
  Eigen::Map<Eigen::VectorXf> t(dst->mutable_params(), static_cast<Eigen::Index>(dst->NumParams()));
  Eigen::Map<const Eigen::VectorXf> s(src.params(), static_cast<Eigen::Index>(src.NumParams()));
  t = (1.0f - tau) * t + tau * s;
}

}  // namespace

mtc::v1::SacConfig WithSacDefaults(mtc::v1::SacConfig c) {
  if (c.obs_dim() == 0) c.set_obs_dim(60);
  if (c.act_dim() == 0) c.set_act_dim(1);
  if (c.hidden_size() == 0) {
    c.add_hidden(256);
    c.add_hidden(256);
  }
  if (c.gamma() == 0) c.set_gamma(0.99f);
  if (c.tau() == 0) c.set_tau(5e-3f);
  if (c.lr() == 0) c.set_lr(3e-4f);
  if (c.batch_size() == 0) c.set_batch_size(256);
  if (c.action_scale() == 0) c.set_action_scale(10.0f);
  if (c.init_alpha() == 0) c.set_init_alpha(1.0f);
  if (c.target_entropy() == 0) c.set_target_entropy(-static_cast<float>(c.act_dim()));
  if (c.replay_capacity() == 0) c.set_replay_capacity(50000);
  if (c.per_alpha() == 0) c.set_per_alpha(0.5f);
  if (c.per_beta0() == 0) c.set_per_beta0(0.4f);
  if (c.per_beta_steps() == 0) c.set_per_beta_steps(100000);
  if (c.per_eps() == 0) c.set_per_eps(1e-6f);
  if (c.samples_per_insert() == 0) c.set_samples_per_insert(8.0f);
  if (c.spi_tolerance() == 0) c.set_spi_tolerance(100.0f * static_cast<float>(c.batch_size()));
  if (c.min_replay() == 0) c.set_min_replay(std::max<uint64_t>(1000, c.batch_size()));
  if (c.publish_every() == 0) c.set_publish_every(100);
  if (c.checkpoint_every() == 0) c.set_checkpoint_every(10000);
  if (c.flood_policy().empty()) c.set_flood_policy("drop");
  return c;
}

Status ValidateSacConfig(const mtc::v1::SacConfig& c) {
  auto bad = [](const std::string& field, const std::string& why) {
    return InvalidArgument("SacConfig." + field + " " + why);
  };
  if (c.obs_dim() == 0 || c.obs_dim() > 100000) return bad("obs_dim", "must be in [1, 1e5]");
  if (c.act_dim() == 0 || c.act_dim() > 1000) return bad("act_dim", "must be in [1, 1000]");
  for (uint32_t h : c.hidden()) {
    if (h == 0 || h > 65536) return bad("hidden", "sizes must be in [1, 65536]");
  }
  if (!(c.gamma() > 0 && c.gamma() < 1)) return bad("gamma", "must be in (0, 1)");
  if (!(c.tau() > 0 && c.tau() <= 1)) return bad("tau", "must be in (0, 1]");
  if (!(c.lr() > 0 && std::isfinite(c.lr()))) return bad("lr", "must be > 0");
  if (c.batch_size() == 0) return bad("batch_size", "must be > 0");
  if (!(c.action_scale() > 0 && std::isfinite(c.action_scale()))) {
    return bad("action_scale", "must be > 0");
  }
  if (!(c.init_alpha() > 0 && std::isfinite(c.init_alpha())))
    return bad("init_alpha", "must be > 0");
  if (c.replay_capacity() < c.batch_size()) {
    return bad("replay_capacity", "must be >= batch_size (" + std::to_string(c.batch_size()) + ")");
  }
  if (c.replay_capacity() > (1ull << 31)) return bad("replay_capacity", "must be < 2^31");
  if (!(c.per_alpha() >= 0 && c.per_alpha() <= 1)) return bad("per_alpha", "must be in [0, 1]");
  if (!(c.per_beta0() >= 0 && c.per_beta0() <= 1)) return bad("per_beta0", "must be in [0, 1]");
  if (!(c.per_eps() > 0)) return bad("per_eps", "must be > 0");
  if (!(c.spi_tolerance() >= 0)) return bad("spi_tolerance", "must be >= 0");
  if (c.min_replay() < c.batch_size()) {
    return bad("min_replay", "must be >= batch_size (" + std::to_string(c.batch_size()) + ")");
  }
  if (c.min_replay() > c.replay_capacity()) {
    return bad("min_replay",
               "must be <= replay_capacity (" + std::to_string(c.replay_capacity()) + ")");
  }
  if (c.samples_per_insert() > 0 &&
      c.spi_tolerance() < c.samples_per_insert() + static_cast<float>(c.batch_size())) {
    return bad("spi_tolerance",
               "must be >= samples_per_insert + batch_size, or the limiter can "
               "block both inserts and samples");
  }
  if (c.flood_policy() != "block" && c.flood_policy() != "drop") {
    return bad("flood_policy", "must be \"block\" or \"drop\", got \"" + c.flood_policy() + "\"");
  }
  return Status::Ok();
}

Sac::Sac(const mtc::v1::SacConfig& config)
    : config_(WithSacDefaults(config)),
      obs_dim_(static_cast<int>(config_.obs_dim())),
      act_dim_(static_cast<int>(config_.act_dim())),
      scale_(config_.action_scale()),
      actor_(NetSizes(obs_dim_, config_, 2 * act_dim_)),
      critic1_(NetSizes(obs_dim_ + act_dim_, config_, 1)),
      critic2_(NetSizes(obs_dim_ + act_dim_, config_, 1)),
      target1_(critic1_),
      target2_(critic2_),
      actor_opt_(actor_.NumParams(), config_.lr()),
      critic1_opt_(critic1_.NumParams(), config_.lr()),
      critic2_opt_(critic2_.NumParams(), config_.lr()),
      alpha_opt_(1, config_.lr()),
      log_alpha_(std::log(config_.init_alpha())) {
  Status st = ValidateSacConfig(config_);
  MTC_CHECK(st.ok(), st.ToString());
  std::mt19937_64 init_rng(config_.seed());
  actor_.InitUniform(&init_rng);
  critic1_.InitUniform(&init_rng);
  critic2_.InitUniform(&init_rng);
  target1_ = critic1_;
  target2_ = critic2_;
  g_actor_.resize(actor_.NumParams());
  g_critic1_.resize(critic1_.NumParams());
  g_critic2_.resize(critic2_.NumParams());
}

float Sac::alpha() const { return std::exp(log_alpha_); }

void Sac::CriticInput(const Eigen::MatrixXf& obs, const Eigen::MatrixXf& a,
                      Eigen::MatrixXf* x) const {
  x->resize(obs_dim_ + act_dim_, obs.cols());
  x->topRows(obs_dim_) = obs;
  x->bottomRows(act_dim_) = a;
}

double Sac::CriticLoss(const Batch& batch, const Eigen::MatrixXf& next_noise, float* grad1,
                       float* grad2, Eigen::VectorXf* td_abs, double* mean_q) const {
  const int n = batch.size();
  const float alpha = this->alpha();
  // Soft target y = r + gamma * (1 - done) * (min Q'(s', a') - alpha * log pi(a'|s')).
  Workspace& ws = ws_;  // persistent buffers: no allocation per update after the first
  Eigen::MatrixXf &out_next = ws.out_next, &x = ws.x, &q1t = ws.q1t, &q2t = ws.q2t, &q1 = ws.q1,
                  &q2 = ws.q2;
  actor_.ForwardTrain(batch.next_obs, &ws.actor_next, &out_next);
  Squashed next;
  Squash(out_next, next_noise, act_dim_, &next);
  CriticInput(batch.next_obs, next.a.matrix(), &x);
  target1_.ForwardTrain(x, &ws.target1, &q1t);
  target2_.ForwardTrain(x, &ws.target2, &q2t);
  Eigen::RowVectorXf v = q1t.cwiseMin(q2t) - alpha * next.logp;
  Eigen::RowVectorXf y =
      batch.reward.array() + config_.gamma() * (1.0f - batch.done.array()) * v.array();

  CriticInput(batch.obs, batch.action / scale_, &x);
  nn::MlpCache &c1 = ws.critic1, &c2 = ws.critic2;
  critic1_.ForwardTrain(x, &c1, &q1);
  critic2_.ForwardTrain(x, &c2, &q2);
  Eigen::RowVectorXf d1 = q1 - y, d2 = q2 - y;
  const Eigen::ArrayXXf w = batch.weight.array();
  double loss = ((w * d1.array().square()).sum() + (w * d2.array().square()).sum()) / n;
  if (grad1 != nullptr)
    critic1_.Backward(c1, (2.0f / n) * (w * d1.array()).matrix(), grad1, nullptr);
  if (grad2 != nullptr)
    critic2_.Backward(c2, (2.0f / n) * (w * d2.array()).matrix(), grad2, nullptr);
  if (td_abs != nullptr) *td_abs = (0.5f * (d1.array().abs() + d2.array().abs())).transpose();
  if (mean_q != nullptr) *mean_q = 0.5 * (q1.mean() + q2.mean());
  return loss;
}

double Sac::ActorLoss(const Batch& batch, const Eigen::MatrixXf& noise, float* grad,
                      Eigen::MatrixXf* actions, Eigen::VectorXf* logp) const {
  const int n = batch.size();
  const float alpha = this->alpha();
  Workspace& w = ws_;
  nn::MlpCache &ca = w.actor, &c1 = w.critic1_pi, &c2 = w.critic2_pi;
  Eigen::MatrixXf &out = w.out, &x = w.xa, &q1 = w.q1a, &q2 = w.q2a;
  actor_.ForwardTrain(batch.obs, &ca, &out);
  Squashed s;
  Squash(out, noise, act_dim_, &s);
  CriticInput(batch.obs, s.a.matrix(), &x);
  critic1_.ForwardTrain(x, &c1, &q1);
  critic2_.ForwardTrain(x, &c2, &q2);
  Eigen::RowVectorXf qmin = q1.cwiseMin(q2);
  double loss = (alpha * s.logp - qmin).mean();
  if (actions != nullptr) *actions = s.a.matrix();
  if (logp != nullptr) *logp = s.logp.transpose();
  if (grad == nullptr) return loss;

  // d min(Q1, Q2) / d a through whichever critic is smaller (critic 1 on ties).
  Eigen::RowVectorXf pick1 = (q1.array() <= q2.array()).cast<float>().matrix();
  Eigen::RowVectorXf pick2 = Eigen::RowVectorXf::Ones(n) - pick1;
  Eigen::MatrixXf &dx1 = w.dx1, &dx2 = w.dx2;
  critic1_.Backward(c1, pick1, nullptr, &dx1);
  critic2_.Backward(c2, pick2, nullptr, &dx2);
  Eigen::ArrayXXf dq_da = (dx1.bottomRows(act_dim_) + dx2.bottomRows(act_dim_)).array();
  // log pi: d/du (-log(1 - tanh^2 u)) = 2 tanh u; u = mean + std * eps.
  Eigen::ArrayXXf dl_du = (alpha * 2.0f * s.a - dq_da * (1.0f - s.a.square())) / n;
  Eigen::MatrixXf& dout = w.dout;
  dout.resize(2 * act_dim_, n);
  dout.topRows(act_dim_) = dl_du.matrix();
  dout.bottomRows(act_dim_) =
      ((-alpha / n + dl_du * s.std_dev * noise.array()) * s.in_range).matrix();
  actor_.Backward(ca, dout, grad, nullptr);
  return loss;
}

double Sac::AlphaLoss(const Eigen::VectorXf& logp, float* grad) const {
  const double m = (logp.array() + config_.target_entropy()).mean();
  if (grad != nullptr) *grad = static_cast<float>(-m);
  return -static_cast<double>(log_alpha_) * m;
}

UpdateStats Sac::Update(const Batch& batch, std::mt19937_64* rng, Eigen::VectorXf* td_abs) {
  MTC_CHECK(batch.obs.rows() == obs_dim_ && batch.next_obs.rows() == obs_dim_ &&
                batch.action.rows() == act_dim_,
            "Sac::Update: batch dimensions do not match the config");
  const int n = batch.size();
  UpdateStats st;
  st.alpha = alpha();

  Eigen::MatrixXf next_noise = DrawNoise(act_dim_, n, rng);
  st.critic_loss =
      CriticLoss(batch, next_noise, g_critic1_.data(), g_critic2_.data(), td_abs, &st.mean_q);
  critic1_opt_.Step(critic1_.mutable_params(), g_critic1_.data());
  critic2_opt_.Step(critic2_.mutable_params(), g_critic2_.data());

  Eigen::MatrixXf noise = DrawNoise(act_dim_, n, rng);
  Eigen::VectorXf logp;
  st.actor_loss = ActorLoss(batch, noise, g_actor_.data(), nullptr, &logp);
  actor_opt_.Step(actor_.mutable_params(), g_actor_.data());
  st.mean_logp = logp.mean();

  float g_alpha = 0;
  st.alpha_loss = AlphaLoss(logp, &g_alpha);
  alpha_opt_.Step(&log_alpha_, &g_alpha);

  Polyak(critic1_, config_.tau(), &target1_);
  Polyak(critic2_, config_.tau(), &target2_);
  ++updates_;
  return st;
}

void Sac::SaveState(mtc::v1::Checkpoint* cp) const {
  auto put = [](const nn::Mlp& net, google::protobuf::RepeatedField<float>* f) {
    f->Assign(net.params(), net.params() + net.NumParams());
  };
  put(actor_, cp->mutable_actor());
  put(critic1_, cp->mutable_critic1());
  put(critic2_, cp->mutable_critic2());
  put(target1_, cp->mutable_target1());
  put(target2_, cp->mutable_target2());
  cp->set_log_alpha(log_alpha_);
  ToState(actor_opt_, cp->mutable_actor_opt());
  ToState(critic1_opt_, cp->mutable_critic1_opt());
  ToState(critic2_opt_, cp->mutable_critic2_opt());
  ToState(alpha_opt_, cp->mutable_alpha_opt());
  cp->set_updates(updates_);
}

Status Sac::LoadState(const mtc::v1::Checkpoint& cp) {
  auto check = [](const std::string& field, int got, size_t want) -> Status {
    if (static_cast<size_t>(got) != want) {
      return InvalidArgument("Checkpoint." + field + " has " + std::to_string(got) +
                             " floats, the config needs " + std::to_string(want));
    }
    return Status::Ok();
  };
  auto check_opt = [&](const std::string& field, const mtc::v1::AdamState& s,
                       size_t want) -> Status {
    MTC_RETURN_IF_ERROR(check(field + ".m", s.m_size(), want));
    return check(field + ".v", s.v_size(), want);
  };
  MTC_RETURN_IF_ERROR(check("actor", cp.actor_size(), actor_.NumParams()));
  MTC_RETURN_IF_ERROR(check("critic1", cp.critic1_size(), critic1_.NumParams()));
  MTC_RETURN_IF_ERROR(check("critic2", cp.critic2_size(), critic2_.NumParams()));
  MTC_RETURN_IF_ERROR(check("target1", cp.target1_size(), target1_.NumParams()));
  MTC_RETURN_IF_ERROR(check("target2", cp.target2_size(), target2_.NumParams()));
  MTC_RETURN_IF_ERROR(check_opt("actor_opt", cp.actor_opt(), actor_.NumParams()));
  MTC_RETURN_IF_ERROR(check_opt("critic1_opt", cp.critic1_opt(), critic1_.NumParams()));
  MTC_RETURN_IF_ERROR(check_opt("critic2_opt", cp.critic2_opt(), critic2_.NumParams()));
  MTC_RETURN_IF_ERROR(check_opt("alpha_opt", cp.alpha_opt(), 1));
  if (!std::isfinite(cp.log_alpha())) return InvalidArgument("Checkpoint.log_alpha is not finite");
  actor_.SetParams(cp.actor().data());
  critic1_.SetParams(cp.critic1().data());
  critic2_.SetParams(cp.critic2().data());
  target1_.SetParams(cp.target1().data());
  target2_.SetParams(cp.target2().data());
  log_alpha_ = cp.log_alpha();
  auto load = [](const mtc::v1::AdamState& s, nn::Adam* opt) {
    opt->SetState(s.m().data(), s.v().data(), s.t());
  };
  load(cp.actor_opt(), &actor_opt_);
  load(cp.critic1_opt(), &critic1_opt_);
  load(cp.critic2_opt(), &critic2_opt_);
  load(cp.alpha_opt(), &alpha_opt_);
  updates_ = cp.updates();
  return Status::Ok();
}

}  // namespace mtc::learner
