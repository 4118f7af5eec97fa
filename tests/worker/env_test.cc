#include "worker/env.h"

#include <gtest/gtest.h>

#include <random>

#include "nn/mlp.h"
#include "nn/policy.h"
#include "tests/worker/env_helpers.h"
#include "tests/worker/fake_simulator.h"
#include "tests/worker/test_nets.h"
#include "worker/rollout.h"

namespace mtc::worker {
namespace {

using testing::Actions;
using testing::FakeSimulator;
using testing::Frame;
using testing::V;
using testing::Zone;

TEST(EnvTest, RvAssignmentSpeedModesAndLights) {
  for (double p : {0.0, 1.0}) {
    FakeSimulator sim;
    sim.frames.push_back({{{"a", "b"}, {}, {}, 0}, {V("a", -50, 0), V("b", 50, 0)}});
    Env env(&sim, EnvConfig());
    EpisodeSpec spec;
    spec.penetration = p;
    spec.max_steps = 5;
    ASSERT_TRUE(env.Reset(Zone(), spec).ok());
    EXPECT_TRUE(sim.lights_green);
    EXPECT_EQ(env.rv_count(), 0);
    ASSERT_TRUE(env.Step(Actions(0, 0), nullptr).ok());
    const std::string type = p > 0 ? "mtc_rv" : "mtc_hv";
    EXPECT_EQ(sim.types["a"], type);
    EXPECT_EQ(sim.speed_modes["a"], 7);  // rule set mtc: one speed mode for RVs and HVs
    EXPECT_EQ(env.rv_count(), p > 0 ? 2 : 0);
  }
  // TL: signals kept, SUMO's default speed mode.
  FakeSimulator sim;
  sim.frames.push_back({{{"a"}, {}, {}, 0}, {V("a", -50, 0)}});
  Env env(&sim, EnvConfig());
  EpisodeSpec spec;
  spec.rules = TrafficRules::kSignals;
  ASSERT_TRUE(env.Reset(Zone(), spec).ok());
  EXPECT_FALSE(sim.lights_green);
  ASSERT_TRUE(env.Step(Actions(0, 0), nullptr).ok());
  EXPECT_EQ(sim.types["a"], "mtc_hv");
  EXPECT_EQ(sim.speed_modes.count("a"), 0u);
  EXPECT_EQ(sim.last_launch.collision_action, "remove");
  EXPECT_DOUBLE_EQ(sim.last_launch.collision_stoptime_s, 10.0);
}

std::vector<std::string> AssignTypes(uint64_t seed, double p, int n) {
  FakeSimulator sim;
  Frame f;
  std::vector<std::string> ids;
  for (int i = 0; i < n; ++i) ids.push_back(std::string("v").append(std::to_string(i)));
  f.events.departed = ids;
  sim.frames.push_back(f);
  Env env(&sim, EnvConfig());
  EpisodeSpec spec;
  spec.penetration = p;
  spec.seed = seed;
  EXPECT_TRUE(env.Reset(Zone(), spec).ok());
  EXPECT_TRUE(env.Step(Actions(0, 0), nullptr).ok());
  std::vector<std::string> types;
  for (const std::string& id : ids) types.push_back(sim.types[id]);
  return types;
}

TEST(EnvTest, RvAssignmentIsSeededAndFollowsPenetration) {
  auto a = AssignTypes(7, 0.3, 2000), b = AssignTypes(7, 0.3, 2000), c = AssignTypes(8, 0.3, 2000);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  const long rvs = std::count(a.begin(), a.end(), "mtc_rv");
  EXPECT_NEAR(rvs / 2000.0, 0.3, 0.04);
}

TEST(EnvTest, ObservationsOfHandPlacedVehiclesThroughTheSeam) {
  FakeSimulator sim;
  // "e" heads east (90°) at 10 m/s; "f" 20 m ahead of it, 2 m to its right
  // (south), at 4 m/s; "r" 8 m behind it; "x" 20 m ahead but 6 m to the side
  // (outside the band). The scenario's fastest lane: 20 m/s.
  sim.frames.push_back({{{"e", "f", "r", "x"}, {}, {}, 0},
                        {V("e", 0, 0, 10, 0, 90), V("f", 20, -2, 4, 0, 90),
                         V("r", -8, 0, 10, 0, 90), V("x", 20, 6, 10, 0, 90)}});
  Env env(&sim, EnvConfig());
  EpisodeSpec spec;
  spec.penetration = 1.0;
  ASSERT_TRUE(env.Reset(Zone(), spec).ok());
  ASSERT_TRUE(env.Step(Actions(0, 0), nullptr).ok());
  ASSERT_EQ(env.rv_count(), 4);
  const int col = 0;
  ASSERT_EQ(env.rv_ids()[col], "e");
  const Eigen::MatrixXf& o = env.observations();
  ASSERT_EQ(o.rows(), 60);
  EXPECT_NEAR(o(0, col), 2.0 / 5, 1e-5);    // f: 2 m right
  EXPECT_NEAR(o(1, col), 20.0 / 50, 1e-5);  // 20 m ahead
  EXPECT_NEAR(o(2, col), 0.0, 1e-5);
  EXPECT_NEAR(o(3, col), (4.0 - 10.0) / 20, 1e-5);                  // slower by 6 m/s
  EXPECT_EQ((o.block<4, 1>(4, col)), Eigen::Vector4f(1, 1, 1, 1));  // x is outside: padded
  EXPECT_NEAR(o(40, col), 0.0, 1e-5);                               // r: behind, centred
  EXPECT_NEAR(o(41, col), -8.0 / 20, 1e-5);
  EXPECT_NEAR(o(43, col), 0.0, 1e-5);
  EXPECT_EQ((o.block<4, 1>(44, col)), Eigen::Vector4f(-1, -1, -1, -1));
}

TEST(EnvTest, SpeedCommandIsClampedAcceleration) {
  FakeSimulator sim;
  sim.allowed_speed = 13.0;
  sim.frames.push_back(
      {{{"a", "b", "c"}, {}, {}, 0}, {V("a", -50, 0, 5), V("b", 50, 0, 12), V("c", 0, 80, 3)}});
  sim.frames.push_back({{}, {V("a", -45, 0, 5), V("b", 55, 0, 12), V("c", 0, 83, 3)}});
  EnvConfig cfg;
  Env env(&sim, cfg);
  EpisodeSpec spec;
  spec.penetration = 1;
  ASSERT_TRUE(env.Reset(Zone(), spec).ok());
  ASSERT_TRUE(env.Step(Actions(0, 0), nullptr).ok());
  ASSERT_EQ(env.rv_ids(), (std::vector<std::string>{"a", "b", "c"}));
  Eigen::MatrixXf act(1, 3);
  act << 2.5f, 50.0f, -10.0f;  // 50 clamps to 10
  ASSERT_TRUE(env.Step(act, nullptr).ok());
  EXPECT_DOUBLE_EQ(sim.speeds["a"], 7.5);
  EXPECT_DOUBLE_EQ(sim.speeds["b"], 13.0);  // 12 + 10 capped at the allowed speed
  EXPECT_DOUBLE_EQ(sim.speeds["c"], 0.0);   // 3 - 10 capped at 0
}

TEST(EnvTest, UnchangedSpeedCommandsAreNotResent) {
  // SUMO holds a speed command until it changes, so an RV whose command
  // repeats (standing and braking, or at the allowed speed) is sent it once.
  FakeSimulator sim;
  sim.allowed_speed = 13.0;
  sim.frames.push_back(
      {{{"a", "b", "c"}, {}, {}, 0}, {V("a", -50, 0, 0), V("b", 50, 0, 13), V("c", 0, 80, 3)}});
  for (int i = 0; i < 3; ++i) {
    sim.frames.push_back({{}, {V("a", -50, 0, 0), V("b", 50, 0, 13), V("c", 0, 80, 4 + i)}});
  }
  Env env(&sim, EnvConfig());
  EpisodeSpec spec;
  spec.penetration = 1;
  ASSERT_TRUE(env.Reset(Zone(), spec).ok());
  ASSERT_TRUE(env.Step(Actions(0, 0), nullptr).ok());
  Eigen::MatrixXf act(1, 3);
  act << -3.0f, 5.0f, 1.0f;
  ASSERT_TRUE(env.Step(act, nullptr).ok());
  EXPECT_EQ(sim.speed_commands, 3);
  EXPECT_EQ(sim.allowed_speed_queries, 2);   // a's command is 0 whatever the allowed speed
  ASSERT_TRUE(env.Step(act, nullptr).ok());  // a: 0 again, b: 13 again, c: 4 + 1 = 5
  EXPECT_EQ(sim.speed_commands, 4);
  EXPECT_DOUBLE_EQ(sim.speeds["c"], 5.0);
  act << 2.0f, 5.0f, 1.0f;  // a accelerates: a new command
  ASSERT_TRUE(env.Step(act, nullptr).ok());
  EXPECT_EQ(sim.speed_commands, 6);
  EXPECT_DOUBLE_EQ(sim.speeds["a"], 2.0);
  EXPECT_DOUBLE_EQ(sim.speeds["b"], 13.0);
}

TEST(EnvTest, TransitionsDoneAndTruncated) {
  FakeSimulator sim;
  // step 1: a, b depart (RVs). step 2: b arrives. step 3: time limit.
  sim.frames.push_back({{{"a", "b"}, {}, {}, 0}, {V("a", -50, 0), V("b", 0, 0)}});
  sim.frames.push_back({{{}, {"b"}, {}, 0}, {V("a", -45, 0)}});
  sim.frames.push_back({{}, {V("a", -40, 0)}});
  EnvConfig config;
  config.learning.reward = LearningReward::kGlobal;  // the paper's shared R
  Env env(&sim, config);
  EpisodeSpec spec;
  spec.penetration = 1;
  spec.max_steps = 3;
  ASSERT_TRUE(env.Reset(Zone(), spec).ok());
  mtc::v1::TransitionBatch batch;
  ASSERT_TRUE(env.Step(Actions(0, 0), &batch).ok());
  EXPECT_EQ(batch.reward_size(), 0);
  const Eigen::MatrixXf obs1 = env.observations();
  ASSERT_TRUE(env.Step(Actions(2, 1.5f), &batch).ok());
  ASSERT_EQ(batch.reward_size(), 2);
  EXPECT_EQ(batch.obs_dim(), 60u);
  EXPECT_EQ(batch.obs_size(), 120);
  EXPECT_EQ(batch.next_obs_size(), 120);
  EXPECT_FALSE(batch.done(0));  // a stays
  EXPECT_TRUE(batch.done(1));   // b left
  EXPECT_FALSE(batch.truncated(0));
  EXPECT_FLOAT_EQ(batch.action(0), 1.5f);
  for (int k = 0; k < 60; ++k) {
    EXPECT_EQ(batch.obs(k), obs1(k, 0));
    EXPECT_EQ(batch.next_obs(k), env.observations()(k, 0));
  }
  // Step 2 reward: b passed (arrived from inside the zone), no collisions, W = 0.
  EXPECT_FLOAT_EQ(batch.reward(0), 1.0f * (1.0f / 3) + 2.0f * 1 + 5.0f * -1);
  EXPECT_EQ(batch.reward(0), batch.reward(1));
  ASSERT_TRUE(env.Step(Actions(1, 0), &batch).ok());
  EXPECT_TRUE(env.episode_over());
  ASSERT_EQ(batch.reward_size(), 3);
  EXPECT_FALSE(batch.done(2));
  EXPECT_TRUE(batch.truncated(2));  // time limit: bootstrap, not terminal
}

TEST(EnvTest, MetricsOfAScriptedEpisode) {
  FakeSimulator sim;
  sim.pending = 4;
  // t1: a, b, c, d depart; waits 0, 2, 4, 6.
  sim.frames.push_back(
      {{{"a", "b", "c", "d"}, {}, {}, 0},
       {V("a", 0, 0, 0, 0), V("b", 0, 10, 0, 2), V("c", 0, 20, 0, 4), V("d", 100, 0, 0, 6)}});
  // t2: a arrives; c and d collide (c|d); one teleport.
  sim.frames.push_back({{{}, {"a"}, {{"c", "d"}}, 1},
                        {V("b", 0, 10, 0, 3), V("c", 0, 20, 0, 5), V("d", 100, 0, 0, 7)}});
  // t3: the same collision reported again (standing), c and d removed.
  sim.frames.push_back({{{}, {"c", "d"}, {{"c", "d"}}, 0}, {V("b", 0, 10, 5, 0)}});
  // t4: empty network (b arrives).
  sim.frames.push_back({{{}, {"b"}, {}, 0}, {}});
  // t5: nothing at all: not counted.
  EnvConfig cfg;
  Env env(&sim, cfg);
  EpisodeSpec spec;
  spec.max_steps = 5;
  spec.seed = 3;
  ASSERT_TRUE(env.Reset(Zone(), spec).ok());
  while (!env.episode_over()) ASSERT_TRUE(env.Step(Actions(0, 0), nullptr).ok());
  mtc::v1::EpisodeMetrics m = env.Metrics();
  EXPECT_EQ(m.steps(), 5u);
  // Mean waits per counted step: t1 3, t2 5, t3 0, t4 0 (b arrived: counted, empty).
  EXPECT_NEAR(m.avg_wait_s(), (3.0 + 5.0 + 0 + 0) / 4, 1e-9);
  // arrivals / (in network + arrived): t1 0/4, t2 1/4, t3 0/(1+0) [c,d removed: not arrivals], t4
  // 1/1.
  EXPECT_NEAR(m.throughput_rate(), (0 + 0.25 + 0 + 1.0) / 4, 1e-9);
  EXPECT_EQ(m.arrived(), 2u);
  EXPECT_EQ(m.departed(), 4u);
  EXPECT_NEAR(m.arrivals_per_hour(), 2 * 3600.0 / 5, 1e-9);
  // Trip waits (seconds with waiting_s > 0): a 0, b 2 (t1, t2).
  EXPECT_NEAR(m.mean_trip_wait_s(), (0 + 2.0) / 2, 1e-9);
  EXPECT_EQ(m.collisions(), 1u);
  EXPECT_NEAR(m.collisions_per_1000(), 250.0, 1e-9);
  EXPECT_EQ(m.teleports(), 1u);
  EXPECT_EQ(m.not_inserted(), 4u);
  EXPECT_EQ(m.seed(), 3u);
}

TEST(EnvTest, RewardCountsZoneExitsAndNewCollisions) {
  FakeSimulator sim;
  sim.frames.push_back(
      {{{"a", "b", "c"}, {}, {}, 0}, {V("a", 10, 0), V("b", 0, 20), V("c", 0, -20)}});
  // a leaves the zone (r=30); b, c collide.
  sim.frames.push_back(
      {{{}, {}, {{"b", "c"}}, 0}, {V("a", 40, 0), V("b", 0, 20, 0, 25), V("c", 0, -20, 0, 25)}});
  // The same collision again: no new collided vehicles.
  sim.frames.push_back({{{}, {}, {{"b", "c"}}, 0},
                        {V("a", 50, 0, 0, 24), V("b", 0, 20, 0, 26), V("c", 0, -20, 0, 26)}});
  Env env(&sim, EnvConfig());
  EpisodeSpec spec;
  ASSERT_TRUE(env.Reset(Zone(), spec).ok());
  ASSERT_TRUE(env.Step(Actions(0, 0), nullptr).ok());
  ASSERT_TRUE(env.Step(Actions(0, 0), nullptr).ok());
  EXPECT_DOUBLE_EQ(env.last_reward().throughput, 1.0 / 3);
  EXPECT_DOUBLE_EQ(env.last_reward().collision, -1.0);
  EXPECT_DOUBLE_EQ(env.last_reward().wait, -std::abs(50.0 / 3 - 25) / 25);
  ASSERT_TRUE(env.Step(Actions(0, 0), nullptr).ok());
  EXPECT_DOUBLE_EQ(env.last_reward().throughput, 0.0);
  EXPECT_DOUBLE_EQ(env.last_reward().collision, 1.0);
  EXPECT_DOUBLE_EQ(env.last_reward().wait, 1.0);  // W = (24 + 26 + 26) / 3
}

TEST(EnvTest, SumoErrorMidEpisodeFailsTheEpisodeOnly) {
  FakeSimulator sim;
  sim.frames.push_back({{{"a"}, {}, {}, 0}, {V("a", 0, 0)}});
  sim.fail_at_step = 3;
  sim.fail_message = "Error: vehicle 'x' has no valid route";
  EvalRequest req;
  req.method = "random";
  req.penetration = 1;
  req.steps = 10;
  RandomActions actions(1);
  auto m = RunEvalEpisode(&sim, EnvConfig(), Zone(), req, &actions);
  EXPECT_TRUE(m.failed());
  EXPECT_NE(m.error().find("no valid route"), std::string::npos);
  EXPECT_EQ(m.steps(), 2u);
  EXPECT_FALSE(sim.loaded());
  sim.fail_at_step = -1;
  auto m2 = RunEvalEpisode(&sim, EnvConfig(), Zone(), req, &actions);
  EXPECT_FALSE(m2.failed());
  EXPECT_EQ(m2.steps(), 10u);
  EXPECT_EQ(sim.starts, 2);
}

TEST(RolloutTest, PolicyFilesMissingCorruptOrOfTheWrongShapeAreRejected) {
  testing::TempDir dir;
  auto request = [](const std::string& path) {
    EvalRequest r;
    r.method = "policy";
    r.policy_ref = path;
    return r;
  };
  const std::string missing = (dir.path() / "missing.pb").string();
  EvalRequest r = request(missing);
  auto a = MakeEvalActions(&r, 60, true);
  EXPECT_EQ(a.status().code(), StatusCode::kNotFound);
  EXPECT_NE(a.status().message().find(missing), std::string::npos) << a.status().ToString();

  const std::string corrupt = (dir.path() / "corrupt.pb").string();
  testing::WriteText(corrupt, "this is not a protobuf \xff\xff\xff");
  r = request(corrupt);
  a = MakeEvalActions(&r, 60, true);
  EXPECT_FALSE(a.ok());
  EXPECT_NE(a.status().message().find(corrupt), std::string::npos) << a.status().ToString();

  // A valid policy for 50 inputs: the environment's observation has 60.
  nn::Mlp actor({50, 8, 2});
  std::mt19937_64 rng(1);
  actor.InitUniform(&rng);
  const std::string wrong = (dir.path() / "wrong.pb").string();
  ASSERT_TRUE(nn::SavePolicyFile(wrong, nn::ToPolicyWeights(actor, 3, 10.0f, 50, 1)).ok());
  r = request(wrong);
  a = MakeEvalActions(&r, 60, true);
  EXPECT_EQ(a.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(a.status().message().find(wrong), std::string::npos);
  EXPECT_NE(a.status().message().find("50"), std::string::npos) << a.status().ToString();

  // The same file with a flipped parameter bit fails its checksum.
  auto w = nn::ToPolicyWeights(nn::Mlp({60, 8, 2}), 4, 10.0f, 60, 1);
  w.set_params(0, 0.5f);
  const std::string bad_sum = (dir.path() / "bad_sum.pb").string();
  std::string bytes;
  ASSERT_TRUE(w.SerializeToString(&bytes));
  testing::WriteText(bad_sum, bytes);
  r = request(bad_sum);
  a = MakeEvalActions(&r, 60, true);
  EXPECT_EQ(a.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(a.status().message().find("checksum"), std::string::npos) << a.status().ToString();
}

TEST(EnvTest, UnknownMethodIsRejected) {
  FakeSimulator sim;
  EvalRequest req;
  req.method = "greedy";
  auto m = RunEvalEpisode(&sim, EnvConfig(), Zone(), req, nullptr);
  EXPECT_TRUE(m.failed());
  EXPECT_NE(m.error().find("greedy"), std::string::npos);
}

}  // namespace
}  // namespace mtc::worker
