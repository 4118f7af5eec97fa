// Trainer: validation of incoming transitions, checkpoints (round trip,
// resume determinism, corrupt/truncated refusal) and an in-process learning
// test on a small continuous-control task.
#include "learner/trainer.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>

#include "nn/policy.h"

namespace mtc::learner {
namespace {

namespace fs = std::filesystem;

class TempDir {
 public:
  TempDir() {
    path_ = fs::temp_directory_path() /
            ("mtc_trainer_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter_++));
    fs::create_directories(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  std::string str() const { return path_.string(); }

 private:
  static inline int counter_ = 0;
  fs::path path_;
};

mtc::v1::SacConfig SmallConfig() {
  mtc::v1::SacConfig c;
  c.set_obs_dim(4);
  c.set_act_dim(1);
  c.add_hidden(16);
  c.add_hidden(16);
  c.set_batch_size(32);
  c.set_replay_capacity(2000);
  c.set_min_replay(64);
  c.set_samples_per_insert(-1);  // no ratio limit unless a test sets one
  c.set_seed(21);
  return c;
}

mtc::v1::TransitionBatch RandomTransitions(const mtc::v1::SacConfig& c, int n, uint64_t seed,
                                           const std::string& worker = "w1") {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(-1, 1);
  mtc::v1::TransitionBatch b;
  b.set_worker_id(worker);
  b.set_episode_id(seed);
  b.set_policy_version(1);
  b.set_obs_dim(c.obs_dim());
  b.set_act_dim(c.act_dim());
  for (int i = 0; i < n; ++i) {
    for (uint32_t k = 0; k < c.obs_dim(); ++k) {
      b.add_obs(u(rng));
      b.add_next_obs(u(rng));
    }
    b.add_action(10.0f * u(rng));
    b.add_reward(u(rng));
    b.add_done(i % 17 == 16);
    b.add_truncated(i == n - 1);
  }
  return b;
}

TEST(TrainerTest, RejectsBadBatchesWithoutTouchingReplay) {
  auto t = Trainer::Create(SmallConfig());
  ASSERT_TRUE(t.ok()) << t.status().ToString();
  Trainer& tr = **t;
  tr.SetAllowedWorkers({"w1", "w2"});
  const auto good = RandomTransitions(tr.config(), 10, 1);
  struct Case {
    std::string name, needle;
    mtc::v1::TransitionBatch b;
  };
  std::vector<Case> cases;
  auto add = [&](std::string name, std::string needle, auto mutate) {
    Case c{std::move(name), std::move(needle), good};
    mutate(&c.b);
    cases.push_back(std::move(c));
  };
  add("nan obs", "obs has NaN", [](auto* b) { b->set_obs(3, std::nanf("")); });
  add("inf reward", "reward has NaN/Inf", [](auto* b) { b->set_reward(0, INFINITY); });
  add("nan next_obs", "next_obs has NaN", [](auto* b) { b->set_next_obs(7, -INFINITY); });
  add("nan action", "action has NaN", [](auto* b) { b->set_action(2, std::nanf("")); });
  add("action out of range", "outside", [](auto* b) { b->set_action(2, 11.0f); });
  add("wrong obs_dim", "dims", [](auto* b) { b->set_obs_dim(5); });
  add("short obs", "obs has", [](auto* b) { b->mutable_obs()->RemoveLast(); });
  add("short done", "done has", [](auto* b) { b->mutable_done()->RemoveLast(); });
  add("unknown worker", "unknown worker", [](auto* b) { b->set_worker_id("intruder"); });
  add("anonymous", "unknown worker", [](auto* b) { b->clear_worker_id(); });
  add("empty", "no transitions", [](auto* b) {
    b->clear_obs();
    b->clear_next_obs();
    b->clear_action();
    b->clear_reward();
    b->clear_done();
    b->clear_truncated();
  });
  uint64_t expected_rejected = 0;
  for (const auto& c : cases) {
    Status st = tr.Insert(c.b, 1);
    ASSERT_FALSE(st.ok()) << c.name;
    EXPECT_EQ(st.code(), StatusCode::kInvalidArgument) << c.name;
    EXPECT_NE(st.message().find(c.needle), std::string::npos) << c.name << ": " << st.message();
    expected_rejected += std::max(1, c.b.reward_size());
  }
  EXPECT_EQ(tr.replay().size(), 0u);
  EXPECT_EQ(tr.counters().rejected, expected_rejected);
  EXPECT_EQ(tr.counters().rejected_batches, cases.size());
  ASSERT_TRUE(tr.Insert(good, 3).ok());
  EXPECT_EQ(tr.replay().size(), 10u);
  EXPECT_DOUBLE_EQ(tr.counters().lag_sum / tr.counters().lag_count, 2.0);
}

TEST(TrainerTest, FloodedLimiterDropsAndCounts) {
  auto c = SmallConfig();
  c.set_samples_per_insert(2);
  c.set_spi_tolerance(64);  // >= S + batch
  auto t = Trainer::Create(c);
  ASSERT_TRUE(t.ok());
  Trainer& tr = **t;
  // min 64, then up to (2*64 + 64)/2 = 96 inserts before any sampling.
  ASSERT_TRUE(tr.Insert(RandomTransitions(c, 200, 2), 1).ok());
  EXPECT_EQ(tr.replay().size(), 96u);
  EXPECT_EQ(tr.counters().dropped, 104u);
  EXPECT_EQ(tr.InsertAllowance(), 0u);
  ASSERT_TRUE(tr.CanUpdate());
  tr.Update();
  EXPECT_EQ(tr.InsertAllowance(), 16u);  // 32 samples / 2 per insert
}

TEST(TrainerTest, BetaAnnealsToOne) {
  auto c = SmallConfig();
  c.set_per_beta0(0.4f);
  c.set_per_beta_steps(10);
  auto t = Trainer::Create(c);
  ASSERT_TRUE(t.ok());
  Trainer& tr = **t;
  EXPECT_FLOAT_EQ(tr.beta(), 0.4f);
  ASSERT_TRUE(tr.Insert(RandomTransitions(c, 100, 3), 1).ok());
  for (int i = 0; i < 5; ++i) tr.Update();
  EXPECT_NEAR(tr.beta(), 0.7f, 1e-6);
  for (int i = 0; i < 10; ++i) tr.Update();
  EXPECT_FLOAT_EQ(tr.beta(), 1.0f);
}

void ExpectSameParams(const nn::Mlp& a, const nn::Mlp& b, const char* what) {
  ASSERT_EQ(a.NumParams(), b.NumParams());
  for (size_t i = 0; i < a.NumParams(); ++i) {
    ASSERT_EQ(a.params()[i], b.params()[i]) << what << " param " << i;
  }
}

TEST(CheckpointTest, RoundTripAndResumeGiveIdenticalUpdates) {
  TempDir dir;
  auto c = SmallConfig();
  auto t = Trainer::Create(c);
  ASSERT_TRUE(t.ok());
  Trainer& a = **t;
  ASSERT_TRUE(a.Insert(RandomTransitions(c, 300, 4), 1).ok());
  for (int i = 0; i < 20; ++i) a.Update();

  auto cp = a.MakeCheckpoint();
  cp.set_policy_version(7);
  const std::string path = dir.str() + "/ckpt.pb";
  ASSERT_TRUE(SaveCheckpoint(path, cp).ok());
  auto loaded = LoadCheckpoint(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  EXPECT_EQ(loaded->updates(), 20u);
  EXPECT_EQ(loaded->policy_version(), 7u);
  EXPECT_NE(loaded->checksum(), 0u);
  auto rt = *loaded;
  rt.set_checksum(0);
  EXPECT_EQ(rt.SerializeAsString(), cp.SerializeAsString());

  // Resume: a fresh replay fed the same transitions on both sides gives the
  // same next updates, bit for bit (networks, targets, alpha, Adam, RNG).
  auto b_or = Trainer::FromCheckpoint(*loaded);
  ASSERT_TRUE(b_or.ok()) << b_or.status().ToString();
  Trainer& b = **b_or;
  auto a2_or = Trainer::FromCheckpoint(cp);
  ASSERT_TRUE(a2_or.ok());
  Trainer& a2 = **a2_or;  // the original continues with an equally fresh replay
  EXPECT_EQ(b.sac().updates(), 20u);
  EXPECT_EQ(b.counters().inserted_total, 300u);
  ExpectSameParams(a.sac().actor(), b.sac().actor(), "actor after load");
  ExpectSameParams(a.sac().target2(), b.sac().target2(), "target2 after load");
  const auto more = RandomTransitions(c, 200, 5);
  ASSERT_TRUE(a2.Insert(more, 1).ok());
  ASSERT_TRUE(b.Insert(more, 1).ok());
  for (int i = 0; i < 15; ++i) {
    UpdateStats sa = a2.Update(), sb = b.Update();
    ASSERT_EQ(sa.critic_loss, sb.critic_loss) << "update " << i;
    ASSERT_EQ(sa.actor_loss, sb.actor_loss) << "update " << i;
  }
  ExpectSameParams(a2.sac().actor(), b.sac().actor(), "actor");
  ExpectSameParams(a2.sac().critic1(), b.sac().critic1(), "critic1");
  ExpectSameParams(a2.sac().target1(), b.sac().target1(), "target1");
  EXPECT_EQ(a2.sac().log_alpha(), b.sac().log_alpha());
  // And training actually moved since the checkpoint.
  EXPECT_NE(a2.sac().actor().params()[0], loaded->actor(0));
}

TEST(CheckpointTest, CorruptOrTruncatedIsRefusedAndPreviousStaysUsable) {
  TempDir dir;
  auto c = SmallConfig();
  auto t = Trainer::Create(c);
  ASSERT_TRUE(t.ok());
  Trainer& tr = **t;
  ASSERT_TRUE(tr.Insert(RandomTransitions(c, 100, 6), 1).ok());
  tr.Update();
  auto first = SaveCheckpointInDir(dir.str(), tr.MakeCheckpoint());
  ASSERT_TRUE(first.ok());
  tr.Update();
  auto second = SaveCheckpointInDir(dir.str(), tr.MakeCheckpoint());
  ASSERT_TRUE(second.ok());
  EXPECT_EQ(*second, CheckpointPath(dir.str(), 2));

  std::string bytes;
  {
    std::ifstream in(*second, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  // Truncated newest: refused with DataLoss naming the file.
  {
    std::ofstream out(*second, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size() * 2 / 3));
  }
  auto bad = LoadCheckpoint(*second);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(bad.status().message().find(*second), std::string::npos);
  std::string used;
  auto latest = LoadLatestCheckpoint(dir.str(), &used);
  ASSERT_TRUE(latest.ok()) << latest.status().ToString();
  EXPECT_EQ(used, *first);
  EXPECT_EQ(latest->updates(), 1u);
  EXPECT_TRUE(Trainer::FromCheckpoint(*latest).ok());

  // One flipped bit in the payload (same length): checksum refuses it.
  std::string flipped = bytes;
  flipped[flipped.size() / 2] ^= 0x01;
  {
    std::ofstream out(*second, std::ios::binary | std::ios::trunc);
    out.write(flipped.data(), static_cast<std::streamsize>(flipped.size()));
  }
  bad = LoadCheckpoint(*second);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(bad.status().message().find("checksum"), std::string::npos) << bad.status().message();
  // Garbage and empty files, and a missing one.
  {
    std::ofstream out(*second, std::ios::binary | std::ios::trunc);
    out << "not a checkpoint at all";
  }
  EXPECT_EQ(LoadCheckpoint(*second).status().code(), StatusCode::kDataLoss);
  { std::ofstream out(*second, std::ios::binary | std::ios::trunc); }
  EXPECT_EQ(LoadCheckpoint(*second).status().code(), StatusCode::kDataLoss);
  EXPECT_EQ(LoadCheckpoint(dir.str() + "/missing.pb").status().code(), StatusCode::kNotFound);
  EXPECT_TRUE(LoadLatestCheckpoint(dir.str()).ok());

  // A checkpoint whose networks do not match its config is refused too.
  auto cp = tr.MakeCheckpoint();
  cp.mutable_critic1()->RemoveLast();
  auto mismatch = Trainer::FromCheckpoint(cp);
  ASSERT_FALSE(mismatch.ok());
  EXPECT_NE(mismatch.status().message().find("critic1"), std::string::npos);
}

TEST(CheckpointTest, KeepsOnlyTheNewestFew) {
  TempDir dir;
  auto t = Trainer::Create(SmallConfig());
  ASSERT_TRUE(t.ok());
  for (uint64_t u = 1; u <= 5; ++u) {
    auto cp = (*t)->MakeCheckpoint();
    cp.set_updates(u);
    ASSERT_TRUE(SaveCheckpointInDir(dir.str(), cp, 2).ok());
  }
  int n = 0;
  for (const auto& e : fs::directory_iterator(dir.str())) {
    (void)e;
    ++n;
  }
  EXPECT_EQ(n, 2);
  EXPECT_TRUE(fs::exists(CheckpointPath(dir.str(), 5)));
  EXPECT_TRUE(fs::exists(CheckpointPath(dir.str(), 4)));
}

// 1-D point reach: position x in [-1, 1], action a in [-10, 10] moves it by
// 0.02 * a (at most 0.2 per step), clipped to [-1, 1]; reward -|x'| per step;
// 20-step episodes ending on the time limit (truncated, bootstrapped).
// Observation (x, |x|, x^2, 1) keeps the nets small.
// The optimal policy moves at full speed to 0 and stays; its return from x0
// is -sum_t max(|x0| - 0.2 (t+1), 0) (computed exactly below).
struct PointReach {
  static constexpr int kSteps = 20;
  static constexpr float kGain = 0.02f;
  static void Obs(float x, float* o) {
    o[0] = x;
    o[1] = std::abs(x);
    o[2] = x * x;
    o[3] = 1.0f;
  }
  static float Step(float x, float a) { return std::clamp(x + kGain * a, -1.0f, 1.0f); }
  static double OptimalReturn(float x0) {
    double ret = 0;
    float x = x0;
    for (int t = 0; t < kSteps; ++t) {
      x = Step(x, std::clamp(-x / kGain, -10.0f, 10.0f));
      ret -= std::abs(x);
    }
    return ret;
  }
};

double EvaluateDeterministic(const nn::Policy& policy, const std::vector<float>& starts) {
  double total = 0;
  for (float x0 : starts) {
    float x = x0;
    Eigen::MatrixXf obs(4, 1), act;
    for (int t = 0; t < PointReach::kSteps; ++t) {
      PointReach::Obs(x, obs.data());
      policy.Act(obs, true, nullptr, &act);
      x = PointReach::Step(x, act(0, 0));
      total -= std::abs(x);
    }
  }
  return total / static_cast<double>(starts.size());
}

TEST(LearningTest, SolvesPointReachWithinBudget) {
  // Target: mean deterministic return over 21 fixed starts x0 = -1, -0.9,
  // ..., 1 within 0.15 of the optimum (optimal mean -0.667; standing still
  // scores -11, the untrained policy about -10 to -11), within 10000
  // updates (seeds 1-8 reach it in 2800-5300 updates, 1-2 s).
  mtc::v1::SacConfig c;
  c.set_obs_dim(4);
  c.set_act_dim(1);
  c.add_hidden(64);
  c.add_hidden(64);
  c.set_batch_size(64);
  c.set_lr(1e-3f);
  c.set_gamma(0.95f);
  c.set_replay_capacity(20000);
  c.set_min_replay(256);
  c.set_samples_per_insert(-1);
  c.set_per_beta_steps(10000);
  c.set_seed(3);
  auto t = Trainer::Create(c);
  ASSERT_TRUE(t.ok()) << t.status().ToString();
  Trainer& tr = **t;

  std::vector<float> starts;
  double optimal = 0;
  for (int i = -10; i <= 10; ++i) {
    starts.push_back(i / 10.0f);
    optimal += PointReach::OptimalReturn(i / 10.0f);
  }
  optimal /= static_cast<double>(starts.size());
  const double target = optimal - 0.15;

  std::mt19937_64 env_rng(11), act_rng(12);
  std::uniform_real_distribution<float> start(-1, 1);
  const auto t0 = std::chrono::steady_clock::now();
  uint64_t version = 1;
  double best = -1e9, initial = 0;
  bool solved = false;
  const int kMaxUpdates = 10000;
  for (uint64_t episode = 0; !solved && tr.sac().updates() < kMaxUpdates; ++episode) {
    // Collect one episode with the current stochastic policy, as a worker would.
    auto w = nn::ToPolicyWeights(tr.sac().actor(), version, tr.config().action_scale(), 4, 1);
    auto policy = nn::Policy::FromWeights(w);
    ASSERT_TRUE(policy.ok()) << policy.status().ToString();
    if (episode == 0) initial = EvaluateDeterministic(*policy, starts);
    mtc::v1::TransitionBatch b;
    b.set_worker_id("test");
    b.set_episode_id(episode);
    b.set_policy_version(version);
    b.set_obs_dim(4);
    b.set_act_dim(1);
    float x = start(env_rng);
    Eigen::MatrixXf obs(4, 1), act;
    for (int s = 0; s < PointReach::kSteps; ++s) {
      PointReach::Obs(x, obs.data());
      policy->Act(obs, false, &act_rng, &act);
      float nx = PointReach::Step(x, act(0, 0));
      float next[4];
      PointReach::Obs(nx, next);
      for (int k = 0; k < 4; ++k) {
        b.add_obs(obs(k, 0));
        b.add_next_obs(next[k]);
      }
      b.add_action(act(0, 0));
      b.add_reward(-std::abs(nx));
      b.add_done(false);
      b.add_truncated(s == PointReach::kSteps - 1);
      x = nx;
    }
    ASSERT_TRUE(tr.Insert(b, version).ok());
    // One update per environment step once the replay is warm.
    for (int s = 0; s < PointReach::kSteps && tr.CanUpdate(); ++s) tr.Update();
    ++version;
    if (tr.sac().updates() > 0 && episode % 25 == 0) {
      double ret = EvaluateDeterministic(*policy, starts);
      best = std::max(best, ret);
      solved = ret >= target;
    }
  }
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf(
      "point reach: optimal %.3f, target %.3f, initial %.3f, best %.3f after %llu "
      "updates, %.1f s\n",
      optimal, target, initial, best, static_cast<unsigned long long>(tr.sac().updates()), secs);
  EXPECT_TRUE(solved) << "best return " << best << " < target " << target;
  EXPECT_LT(secs, 60.0);
}

}  // namespace
}  // namespace mtc::learner
