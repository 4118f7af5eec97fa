// Finite-difference gradient checks of the SAC losses with respect to their
// parameters, and basic properties of one update.
#include "learner/sac.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace mtc::learner {
namespace {

mtc::v1::SacConfig SmallConfig() {
  mtc::v1::SacConfig c;
  c.set_obs_dim(3);
  c.set_act_dim(2);
  c.add_hidden(8);
  c.add_hidden(8);
  c.set_batch_size(6);
  c.set_replay_capacity(100);
  c.set_min_replay(6);
  c.set_action_scale(2.0f);
  c.set_seed(17);
  return c;
}

Batch RandomBatch(const mtc::v1::SacConfig& c, int n, std::mt19937_64* rng) {
  std::normal_distribution<float> normal(0.0f, 1.0f);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  Batch b;
  auto fill = [&](Eigen::MatrixXf* m, int rows) {
    m->resize(rows, n);
    for (Eigen::Index i = 0; i < m->size(); ++i) m->data()[i] = normal(*rng);
  };
  fill(&b.obs, static_cast<int>(c.obs_dim()));
  fill(&b.next_obs, static_cast<int>(c.obs_dim()));
  b.action.resize(c.act_dim(), n);
  for (Eigen::Index i = 0; i < b.action.size(); ++i) {
    b.action.data()[i] = c.action_scale() * (2 * unit(*rng) - 1);
  }
  b.reward.resize(n);
  b.done.resize(n);
  b.weight.resize(n);
  for (int i = 0; i < n; ++i) {
    b.reward[i] = normal(*rng);
    b.done[i] = (i % 3 == 0) ? 1.0f : 0.0f;
    b.weight[i] = 0.2f + unit(*rng);
  }
  return b;
}

std::vector<bool> Pattern(const nn::Mlp& net, const Eigen::MatrixXf& x) {
  nn::MlpCache cache;
  Eigen::MatrixXf y;
  net.ForwardTrain(x, &cache, &y);
  std::vector<bool> p;
  for (size_t l = 1; l < cache.inputs.size(); ++l) {
    for (Eigen::Index i = 0; i < cache.inputs[l].size(); ++i)
      p.push_back(cache.inputs[l].data()[i] > 0);
  }
  return p;
}

Eigen::MatrixXf CriticX(const Batch& b, const Eigen::MatrixXf& a_norm) {
  Eigen::MatrixXf x(b.obs.rows() + a_norm.rows(), b.obs.cols());
  x << b.obs, a_norm;
  return x;
}

// Every non-smooth switch the critic loss goes through as critic params move.
std::vector<bool> CriticSignature(const Sac& sac, const Batch& b) {
  Eigen::MatrixXf x = CriticX(b, b.action / sac.config().action_scale());
  auto p = Pattern(sac.critic1(), x);
  auto p2 = Pattern(sac.critic2(), x);
  p.insert(p.end(), p2.begin(), p2.end());
  return p;
}

// ... and the actor loss: actor ReLUs, log-std clamp, critic ReLUs at the
// actor's action, and which critic is the minimum.
std::vector<bool> ActorSignature(const Sac& sac, const Batch& b, const Eigen::MatrixXf& noise) {
  Eigen::MatrixXf a, out, q1, q2;
  sac.ActorLoss(b, noise, nullptr, &a, nullptr);
  auto p = Pattern(sac.actor(), b.obs);
  sac.actor().Forward(b.obs, &out);
  const int ad = static_cast<int>(sac.config().act_dim());
  for (Eigen::Index i = 0; i < out.cols(); ++i) {
    for (int k = 0; k < ad; ++k) p.push_back(out(ad + k, i) > -20.0f && out(ad + k, i) < 2.0f);
  }
  Eigen::MatrixXf x = CriticX(b, a);
  auto p1 = Pattern(sac.critic1(), x), p2 = Pattern(sac.critic2(), x);
  p.insert(p.end(), p1.begin(), p1.end());
  p.insert(p.end(), p2.begin(), p2.end());
  sac.critic1().Forward(x, &q1);
  sac.critic2().Forward(x, &q2);
  for (Eigen::Index i = 0; i < q1.cols(); ++i) p.push_back(q1(0, i) <= q2(0, i));
  return p;
}

// Central differences over every parameter of *net against `grad`; loss() is
// re-evaluated at each perturbation, signature() detects kinks.
template <typename LossFn, typename SigFn>
void CheckAgainstFiniteDifferences(nn::Mlp* net, const std::vector<float>& grad, LossFn loss,
                                   SigFn signature, const std::string& name) {
  const float h = 1e-3f;
  const auto base = signature();
  std::vector<float> p(net->NumParams());
  net->GetParams(p.data());
  int checked = 0, skipped = 0;
  double max_abs_grad = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    const float orig = p[i];
    p[i] = orig + h;
    net->SetParams(p.data());
    const double lp = loss();
    bool kink = signature() != base;
    p[i] = orig - h;
    net->SetParams(p.data());
    const double lm = loss();
    kink = kink || signature() != base;
    p[i] = orig;
    net->SetParams(p.data());
    if (kink) {
      ++skipped;
      continue;
    }
    const double numeric = (lp - lm) / (2.0 * h);
    EXPECT_NEAR(grad[i], numeric, 1e-3 + 1e-2 * std::abs(numeric)) << name << " param " << i;
    max_abs_grad = std::max(max_abs_grad, std::abs(numeric));
    ++checked;
  }
  EXPECT_LE(skipped, static_cast<int>(p.size()) / 10) << name << ": too many kinks";
  EXPECT_GT(max_abs_grad, 1e-2) << name << ": gradient is trivially zero";
  std::printf("%s: %d parameters checked, %d skipped at kinks\n", name.c_str(), checked, skipped);
}

TEST(SacGradientTest, CriticLossMatchesFiniteDifferences) {
  auto c = SmallConfig();
  Sac sac(c);
  sac.set_log_alpha(std::log(0.3f));
  std::mt19937_64 rng(3);
  Batch b = RandomBatch(sac.config(), 6, &rng);
  std::normal_distribution<float> normal;
  Eigen::MatrixXf noise(2, 6);
  for (Eigen::Index i = 0; i < noise.size(); ++i) noise.data()[i] = normal(rng);

  std::vector<float> g1(sac.critic1().NumParams()), g2(sac.critic2().NumParams());
  sac.CriticLoss(b, noise, g1.data(), g2.data(), nullptr, nullptr);
  auto loss = [&] { return sac.CriticLoss(b, noise, nullptr, nullptr, nullptr, nullptr); };
  auto sig = [&] { return CriticSignature(sac, b); };
  CheckAgainstFiniteDifferences(sac.mutable_critic1(), g1, loss, sig, "critic1");
  CheckAgainstFiniteDifferences(sac.mutable_critic2(), g2, loss, sig, "critic2");
}

TEST(SacGradientTest, ActorLossMatchesFiniteDifferences) {
  auto c = SmallConfig();
  Sac sac(c);
  sac.set_log_alpha(std::log(0.5f));
  std::mt19937_64 rng(4);
  Batch b = RandomBatch(sac.config(), 6, &rng);
  std::normal_distribution<float> normal;
  Eigen::MatrixXf noise(2, 6);
  for (Eigen::Index i = 0; i < noise.size(); ++i) noise.data()[i] = normal(rng);

  std::vector<float> g(sac.actor().NumParams());
  sac.ActorLoss(b, noise, g.data(), nullptr, nullptr);
  auto loss = [&] { return sac.ActorLoss(b, noise, nullptr, nullptr, nullptr); };
  auto sig = [&] { return ActorSignature(sac, b, noise); };
  CheckAgainstFiniteDifferences(sac.mutable_actor(), g, loss, sig, "actor");
}

TEST(SacGradientTest, ActorGradientThroughClampedLogStdIsZeroThere) {
  // Push the log-std bias of action 0 far above the clamp: its gradient must vanish.
  auto c = SmallConfig();
  Sac sac(c);
  nn::Mlp* actor = sac.mutable_actor();
  const int last = actor->num_layers() - 1;
  const size_t bias = actor->BiasOffset(last);
  actor->mutable_params()[bias + 2] = 50.0f;  // rows: mean0, mean1, logstd0, logstd1
  std::mt19937_64 rng(5);
  Batch b = RandomBatch(sac.config(), 6, &rng);
  Eigen::MatrixXf noise = Eigen::MatrixXf::Constant(2, 6, 0.7f);
  std::vector<float> g(actor->NumParams());
  sac.ActorLoss(b, noise, g.data(), nullptr, nullptr);
  EXPECT_EQ(g[bias + 2], 0.0f);
  EXPECT_NE(g[bias + 3], 0.0f);
}

TEST(SacGradientTest, AlphaLossGradientMatchesFiniteDifferences) {
  Sac sac(SmallConfig());
  Eigen::VectorXf logp(4);
  logp << -1.5f, 0.3f, -4.0f, 2.0f;
  float g = 0;
  sac.set_log_alpha(0.2f);
  sac.AlphaLoss(logp, &g);
  const float h = 1e-3f;
  sac.set_log_alpha(0.2f + h);
  double lp = sac.AlphaLoss(logp, nullptr);
  sac.set_log_alpha(0.2f - h);
  double lm = sac.AlphaLoss(logp, nullptr);
  EXPECT_NEAR(g, (lp - lm) / (2 * h), 1e-3);
  // Entropy above the target (logp + H < 0 on average) lowers alpha: grad > 0.
  EXPECT_GT(g, 0.0f);
}

TEST(SacTest, LogProbMatchesDensityOfSquashedGaussian) {
  // One action dim, known mean/log-std via a bias-only actor: compare the
  // stable log-prob with the textbook formula.
  mtc::v1::SacConfig c = SmallConfig();
  c.set_act_dim(1);
  Sac sac(c);
  nn::Mlp* actor = sac.mutable_actor();
  const int last = actor->num_layers() - 1;
  // Zero the last layer's weights so the output is its bias.
  for (size_t i = actor->WeightOffset(last); i < actor->BiasOffset(last); ++i) {
    actor->mutable_params()[i] = 0;
  }
  const float mean = 0.4f, log_std = -0.3f;
  actor->mutable_params()[actor->BiasOffset(last)] = mean;
  actor->mutable_params()[actor->BiasOffset(last) + 1] = log_std;
  std::mt19937_64 rng(2);
  Batch b = RandomBatch(sac.config(), 5, &rng);
  Eigen::MatrixXf noise(1, 5);
  noise << -2.0f, -0.5f, 0.0f, 1.0f, 3.0f;
  Eigen::VectorXf logp;
  Eigen::MatrixXf a;
  sac.ActorLoss(b, noise, nullptr, &a, &logp);
  for (int i = 0; i < 5; ++i) {
    const double sd = std::exp(log_std);
    const double u = mean + sd * noise(0, i);
    const double gauss = -0.5 * noise(0, i) * noise(0, i) - log_std - 0.5 * std::log(2 * M_PI);
    const double expected = gauss - std::log(1 - std::tanh(u) * std::tanh(u));
    EXPECT_NEAR(logp[i], expected, 1e-4) << i;
    EXPECT_NEAR(a(0, i), std::tanh(u), 1e-6);
  }
}

TEST(SacTest, TerminalTransitionsDoNotBootstrap) {
  // With gamma's bootstrap removed (done = 1) the target is the reward, so the
  // critic loss does not depend on the target networks.
  Sac sac(SmallConfig());
  std::mt19937_64 rng(8);
  Batch b = RandomBatch(sac.config(), 6, &rng);
  b.done.setOnes();
  Eigen::MatrixXf noise = Eigen::MatrixXf::Zero(2, 6);
  Eigen::VectorXf td1, td2;
  double l1 = sac.CriticLoss(b, noise, nullptr, nullptr, &td1, nullptr);
  Sac other(SmallConfig());
  mtc::v1::Checkpoint cp;
  sac.SaveState(&cp);
  for (auto& v : *cp.mutable_target1()) v += 1.0f;  // move the targets only
  for (auto& v : *cp.mutable_target2()) v += 1.0f;
  ASSERT_TRUE(other.LoadState(cp).ok());
  double l2 = other.CriticLoss(b, noise, nullptr, nullptr, &td2, nullptr);
  EXPECT_DOUBLE_EQ(l1, l2);
  b.done.setZero();  // time-limit ends bootstrap: now the targets matter
  EXPECT_NE(sac.CriticLoss(b, noise, nullptr, nullptr, nullptr, nullptr),
            other.CriticLoss(b, noise, nullptr, nullptr, nullptr, nullptr));
}

TEST(SacTest, UpdateMovesTargetsByTauAndCountsUpdates) {
  Sac sac(SmallConfig());
  std::mt19937_64 rng(9);
  Batch b = RandomBatch(sac.config(), 6, &rng);
  std::vector<float> t_before(sac.target1().params(),
                              sac.target1().params() + sac.target1().NumParams());
  Eigen::VectorXf td;
  UpdateStats st = sac.Update(b, &rng, &td);
  EXPECT_EQ(sac.updates(), 1u);
  EXPECT_EQ(td.size(), 6);
  EXPECT_TRUE(std::isfinite(st.critic_loss) && std::isfinite(st.actor_loss));
  const float tau = sac.config().tau();
  for (size_t i = 0; i < t_before.size(); ++i) {
    float expected = (1 - tau) * t_before[i] + tau * sac.critic1().params()[i];
    ASSERT_NEAR(sac.target1().params()[i], expected, 1e-6);
  }
  EXPECT_NE(sac.log_alpha(), 0.0f);
}

TEST(SacConfigTest, DefaultsArePapersAndValidationNamesFields) {
  auto c = WithSacDefaults({});
  EXPECT_EQ(c.obs_dim(), 60u);
  EXPECT_EQ(c.act_dim(), 1u);
  ASSERT_EQ(c.hidden_size(), 2);
  EXPECT_EQ(c.hidden(0), 256u);
  EXPECT_FLOAT_EQ(c.gamma(), 0.99f);
  EXPECT_FLOAT_EQ(c.tau(), 5e-3f);
  EXPECT_FLOAT_EQ(c.lr(), 3e-4f);
  EXPECT_EQ(c.batch_size(), 256u);
  EXPECT_FLOAT_EQ(c.action_scale(), 10.0f);
  EXPECT_FLOAT_EQ(c.target_entropy(), -1.0f);
  EXPECT_EQ(c.replay_capacity(), 50000u);
  EXPECT_FLOAT_EQ(c.per_alpha(), 0.5f);
  EXPECT_TRUE(ValidateSacConfig(c).ok());
  auto bad = c;
  bad.set_flood_policy("explode");
  EXPECT_NE(ValidateSacConfig(bad).message().find("flood_policy"), std::string::npos);
  bad = c;
  bad.set_replay_capacity(10);
  EXPECT_NE(ValidateSacConfig(bad).message().find("replay_capacity"), std::string::npos);
  bad = c;
  bad.set_spi_tolerance(1);
  EXPECT_NE(ValidateSacConfig(bad).message().find("spi_tolerance"), std::string::npos);
}

}  // namespace
}  // namespace mtc::learner
