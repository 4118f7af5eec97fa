// The rule sets, the learning signal's terminal semantics, the conflict
// features and the rules a policy file records (issue 13), through the
// simulator seam (a scripted FakeSimulator) and real policy files.
#include <map>
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "nn/mlp.h"
#include "nn/policy.h"
#include "tests/worker/env_helpers.h"
#include "tests/worker/fake_simulator.h"
#include "tests/worker/test_nets.h"
#include "worker/env.h"
#include "worker/observation.h"
#include "worker/rollout.h"

namespace mtc::worker {
namespace {

using testing::FakeSimulator;
using testing::Frame;

using testing::Actions;
using testing::V;
using testing::Zone;

// Every method without signals gives every vehicle the rule set's one speed
// mode; TL keeps SUMO's default (no mode set).
TEST(RulesTest, RuleSetsApplyOneSpeedModeToEveryVehicleOfEveryMethod) {
  for (RuleSet rules : {RuleSet::kMtc, RuleSet::kPaper}) {
    EnvConfig config;
    ApplyRuleSet(rules, &config);
    const int want = rules == RuleSet::kMtc ? 7 : 39;
    for (const std::string method : {"notl", "random", "full-throttle", "policy", "tl"}) {
      FakeSimulator sim;
      // 20 vehicles depart: at 50 % RV both kinds are there.
      Frame f;
      for (int i = 0; i < 20; ++i) {
        const std::string id = "v" + std::to_string(i);
        f.events.departed.push_back(id);
        f.vehicles.push_back(V(id, 100.0 * i, 0));
      }
      sim.frames.push_back(f);
      EvalRequest req;
      req.method = method;
      req.penetration = 0.5;
      req.steps = 2;
      req.seed = 1;
      RandomActions random(1);
      ConstantActions throttle(10);
      ActionSource* src = method == "full-throttle" ? static_cast<ActionSource*>(&throttle)
                                                    : static_cast<ActionSource*>(&random);
      auto m = RunEvalEpisode(&sim, config, Zone(), req, src);
      ASSERT_FALSE(m.failed()) << method << ": " << m.error();
      EXPECT_EQ(m.rules(), RuleSetName(rules));
      if (method == "tl") {
        EXPECT_TRUE(sim.speed_modes.empty()) << "TL keeps SUMO's default driving";
        EXPECT_EQ(m.speed_mode(), 31);
        continue;
      }
      EXPECT_EQ(m.speed_mode(), want);
      ASSERT_EQ(sim.speed_modes.size(), 20u) << method;
      int rvs = 0;
      for (const auto& [id, mode] : sim.speed_modes) {
        EXPECT_EQ(mode, want) << RuleSetName(rules) << " " << method << " " << id;
        rvs += sim.types[id] == "mtc_rv";
      }
      if (method == "policy" || method == "random" || method == "full-throttle") {
        EXPECT_GT(rvs, 0);
        EXPECT_LT(rvs, 20);  // HVs too, with the same mode
      }
    }
  }
}

TEST(RulesTest, PaperRulesAddHumanNoiseOnlyToHumans) {
  EnvConfig config;
  ApplyRuleSet(RuleSet::kPaper, &config);
  FakeSimulator sim;
  Frame f;
  for (int i = 0; i < 10; ++i) {
    f.events.departed.push_back("v" + std::to_string(i));
    f.vehicles.push_back(V("v" + std::to_string(i), 100.0 * i, 0, 8));
  }
  sim.frames.push_back(f);
  Frame same;
  same.vehicles = f.vehicles;
  sim.frames.push_back(same);
  Env env(&sim, config);
  EpisodeSpec spec;
  spec.penetration = 0;  // all humans
  spec.max_steps = 3;
  ASSERT_TRUE(env.Reset(Zone(), spec).ok());
  ASSERT_TRUE(env.Step(Actions(0, 0), nullptr).ok());
  EXPECT_EQ(sim.speed_commands, 0);  // nobody in the network before the first step
  ASSERT_TRUE(env.Step(Actions(0, 0), nullptr).ok());
  EXPECT_EQ(sim.speed_commands, 10);
  int up = 0;
  for (const auto& [id, v] : sim.speeds) {
    EXPECT_TRUE(std::abs(v - 0.0) < 1e-9 || std::abs(v - 13.89) < 1e-9) << id << " " << v;
    up += v > 1;
  }
  EXPECT_GT(up, 0);
  EXPECT_LT(up, 10);
  // Rule set mtc: no noise.
  FakeSimulator quiet;
  quiet.frames = sim.frames;
  Env calm(&quiet, EnvConfig());
  ASSERT_TRUE(calm.Reset(Zone(), spec).ok());
  ASSERT_TRUE(calm.Step(Actions(0, 0), nullptr).ok());
  ASSERT_TRUE(calm.Step(Actions(0, 0), nullptr).ok());
  EXPECT_EQ(quiet.speed_commands, 0);
}

// Default (mtc, local signal): a collided RV's transition of the collision
// step is terminal with its own penalty; it emits nothing while it stands
// and nothing when SUMO removes it; leaving the network is terminal with a
// reward <= 0 (never a loss against staying).
TEST(RulesTest, CollidedRvEndsWithItsPenaltyAndArrivalIsNoLoss) {
  FakeSimulator sim;
  // t1: a, b, c depart (RVs). t2: a and b collide; c drives on.
  // t3: a, b stand (collision reported again). t4: a, b removed (listed as
  // arrived), c arrives. t5: empty.
  sim.frames.push_back(
      {{{"a", "b", "c"}, {}, {}, 0}, {V("a", 0, 0), V("b", 0, 3), V("c", 200, 0)}});
  sim.frames.push_back(
      {{{}, {}, {{"a", "b"}}, 0}, {V("a", 0, 0, 0), V("b", 0, 3, 0), V("c", 205, 0)}});
  sim.frames.push_back(
      {{{}, {}, {{"a", "b"}}, 0}, {V("a", 0, 0, 0), V("b", 0, 3, 0), V("c", 210, 0)}});
  sim.frames.push_back({{{}, {"a", "b", "c"}, {}, 0}, {}});
  EnvConfig config;  // mtc defaults
  config.learning.step_cost = 0.1;
  config.learning.halt_cost = 0.2;
  config.learning.collision_penalty = 30;
  Env env(&sim, config);
  EpisodeSpec spec;
  spec.penetration = 1;
  spec.max_steps = 5;
  ASSERT_TRUE(env.Reset(Zone(), spec).ok());
  mtc::v1::TransitionBatch b;
  ASSERT_TRUE(env.Step(Actions(0, 0), &b).ok());
  ASSERT_EQ(env.rv_count(), 3);
  ASSERT_TRUE(env.Step(Actions(3, 1), &b).ok());  // the collision step
  ASSERT_EQ(b.reward_size(), 3);
  // a and b (columns 0, 1): terminal, own penalty plus the step cost (a
  // terminal transition has no next state to halt in).
  for (int k : {0, 1}) {
    EXPECT_TRUE(b.done(k)) << k;
    EXPECT_FALSE(b.truncated(k));
    EXPECT_FLOAT_EQ(b.reward(k), -30.0f - 0.1f) << k;
  }
  EXPECT_FALSE(b.done(2));
  EXPECT_FLOAT_EQ(b.reward(2), -0.1f);
  EXPECT_EQ(env.rv_count(), 1) << "wrecks act no more";
  EXPECT_EQ(env.rv_ids()[0], "c");
  ASSERT_TRUE(env.Step(Actions(1, 1), &b).ok());  // standing wrecks: nothing from them
  ASSERT_EQ(b.reward_size(), 4);
  EXPECT_FALSE(b.done(3));
  ASSERT_TRUE(env.Step(Actions(1, 1), &b).ok());  // removal of a, b; c leaves
  ASSERT_EQ(b.reward_size(), 5);
  EXPECT_TRUE(b.done(4)) << "leaving is terminal";
  EXPECT_LE(b.reward(4), 0.0f) << "and never a loss: every step costs";
  for (int k = 0; k < b.reward_size(); ++k) EXPECT_LE(b.reward(k), 0.0f) << k;
  EXPECT_EQ(env.sums().collisions, 1u);
  EXPECT_EQ(env.sums().arrived, 1u);  // removed wrecks are not arrivals
}

// Rule set paper: the collided vehicles go on acting until SUMO removes them,
// and that removal is done (upstream's semantics), under the shared reward.
TEST(RulesTest, PaperRulesKeepUpstreamCollisionSemantics) {
  FakeSimulator sim;
  sim.frames.push_back({{{"a", "b"}, {}, {}, 0}, {V("a", 0, 0), V("b", 0, 3)}});
  sim.frames.push_back({{{}, {}, {{"a", "b"}}, 0}, {V("a", 0, 0, 0), V("b", 0, 3, 0)}});
  sim.frames.push_back({{{}, {"a", "b"}, {}, 0}, {}});
  EnvConfig config;
  ApplyRuleSet(RuleSet::kPaper, &config);
  config.human_speed_noise = false;
  Env env(&sim, config);
  EpisodeSpec spec;
  spec.penetration = 1;
  spec.max_steps = 4;
  ASSERT_TRUE(env.Reset(Zone(), spec).ok());
  mtc::v1::TransitionBatch b;
  ASSERT_TRUE(env.Step(Actions(0, 0), &b).ok());
  ASSERT_TRUE(env.Step(Actions(2, 0), &b).ok());
  ASSERT_EQ(b.reward_size(), 2);
  EXPECT_FALSE(b.done(0));
  EXPECT_EQ(env.rv_count(), 2);
  const float shared = b.reward(0);
  EXPECT_EQ(b.reward(1), shared);
  EXPECT_FLOAT_EQ(shared, static_cast<float>(env.last_reward().total));
  ASSERT_TRUE(env.Step(Actions(2, 0), &b).ok());
  ASSERT_EQ(b.reward_size(), 4);
  EXPECT_TRUE(b.done(2));
  EXPECT_TRUE(b.done(3));
}

TEST(RulesTest, TransitionFractionSubsamplesButKeepsTerminals) {
  FakeSimulator sim;
  Frame f;
  for (int i = 0; i < 100; ++i) {
    f.events.departed.push_back("v" + std::to_string(i));
    f.vehicles.push_back(V("v" + std::to_string(i), 20.0 * i, 500));
  }
  sim.frames.push_back(f);
  Frame g;
  g.vehicles = f.vehicles;
  g.vehicles.resize(90);  // v90..v99 leave
  for (int i = 90; i < 100; ++i) g.events.arrived.push_back("v" + std::to_string(i));
  sim.frames.push_back(g);
  EnvConfig config;
  config.transition_fraction = 0.25;
  Env env(&sim, config);
  EpisodeSpec spec;
  spec.penetration = 1;
  spec.max_steps = 3;
  ASSERT_TRUE(env.Reset(Zone(), spec).ok());
  mtc::v1::TransitionBatch b;
  ASSERT_TRUE(env.Step(Actions(0, 0), &b).ok());
  ASSERT_TRUE(env.Step(Actions(100, 0), &b).ok());
  int done = 0;
  for (int k = 0; k < b.reward_size(); ++k) done += b.done(k);
  EXPECT_EQ(done, 10) << "every terminal transition is kept";
  const int kept = b.reward_size() - done;
  EXPECT_GT(kept, 8);  // ~22 of 90
  EXPECT_LT(kept, 40);
}

// Two vehicles on perpendicular roads heading for the same point.
TEST(ConflictTest, CrossingVehiclesHeadingForOnePointAreAConflict) {
  std::vector<Kinematics> all = {
      {0, -30, 0, 10},   // ego: 30 m south of the origin, northbound (angle 0), 10 m/s
      {-20, 0, 90, 10},  // 20 m west, eastbound: reaches the origin in 2 s
      {0, -45, 0, 10},   // follower on the ego's lane: parallel, not a conflict
      {40, 0, 90, 10},   // east of the origin, eastbound: already past, rays meet behind it
  };
  ConflictZone zone;
  zone.radius_m = 30;
  zone.max_speed = 20;
  ConflictConfig cc;
  Eigen::MatrixXf out(cc.dim(), 1);
  std::vector<float> danger;
  BuildConflictFeatures(all, {0}, zone, cc, 0, &out, &danger);
  EXPECT_FLOAT_EQ(out(0, 0), 0.5f);    // speed / max
  EXPECT_FLOAT_EQ(out(1, 0), 1.0f);    // 30 m from the centre / 30 m
  EXPECT_NEAR(out(2, 0), 1.0f, 1e-6);  // heading at the centre
  EXPECT_FLOAT_EQ(out(3, 0), 1.0f);    // on the zone's edge counts as inside
  // Slot 0: the eastbound vehicle. s_e = 30, s_f = 20, t_e = 3, t_f = 2.
  EXPECT_FLOAT_EQ(out(4, 0), 1.0f);
  EXPECT_NEAR(out(5, 0), 30.0 / 60, 1e-6);
  EXPECT_NEAR(out(6, 0), 20.0 / 60, 1e-6);
  EXPECT_NEAR(out(7, 0), 0.5, 1e-6);
  EXPECT_NEAR(out(8, 0), (3.0 - 2.0) / 5, 1e-6);
  EXPECT_NEAR(out(9, 0), 2.0 / 10, 1e-6);
  // No second conflict: slot 1 is padding.
  EXPECT_FLOAT_EQ(out(10, 0), -1.0f);
  EXPECT_FLOAT_EQ(out(11, 0), 1.0f);
  EXPECT_FLOAT_EQ(out(13, 0), 0.0f);
  EXPECT_EQ(danger[0], 0.0f) << "t_e = 3 s is not under 3 s";
  all[0].y = -25;  // now t_e = 2.5, t_f = 2: both under 3 s, 0.5 s apart
  BuildConflictFeatures(all, {0}, zone, cc, 0, nullptr, &danger);
  EXPECT_EQ(danger[0], 1.0f);
  // Written at a row offset, as the env does after the paper's 60 floats.
  Eigen::MatrixXf wide = Eigen::MatrixXf::Zero(60 + cc.dim(), 2);
  BuildConflictFeatures(all, {0, 1}, zone, cc, 60, &wide, &danger);
  EXPECT_EQ(wide(0, 0), 0.0f);
  EXPECT_FLOAT_EQ(wide(64, 0), 1.0f);
  EXPECT_FLOAT_EQ(wide(64, 1), 1.0f);  // the eastbound vehicle sees the ego too
  EXPECT_EQ(danger[1], 1.0f);
  for (int r = 60; r < wide.rows(); ++r) {
    EXPECT_LE(std::abs(wide(r, 0)), 1.0f);
    EXPECT_LE(std::abs(wide(r, 1)), 1.0f);
  }
}

TEST(ConflictTest, EnvBuildsTheConflictObservation) {
  FakeSimulator sim;
  sim.frames.push_back(
      {{{"a", "b"}, {}, {}, 0}, {V("a", 0, -25, 10, 0, 0), V("b", -20, 0, 10, 0, 90)}});
  EnvConfig config;
  config.observation_kind = ObservationKind::kConflict;
  Env env(&sim, config);
  EpisodeSpec spec;
  spec.penetration = 1;
  ASSERT_TRUE(env.Reset(Zone(), spec).ok());
  ASSERT_TRUE(env.Step(Actions(0, 0), nullptr).ok());
  EXPECT_EQ(env.obs_dim(), 88);
  ASSERT_EQ(env.observations().rows(), 88);
  ASSERT_EQ(env.observations().cols(), 2);
  EXPECT_FLOAT_EQ(env.observations()(64, 0), 1.0f);  // a sees b's conflict
  ASSERT_EQ(env.danger().size(), 2u);
  EXPECT_EQ(env.danger()[0], 1.0f);
}

mtc::v1::PolicyWeights Weights(int obs_dim, const std::string& rules, const std::string& obs) {
  nn::Mlp actor({obs_dim, 8, 2});
  std::mt19937_64 rng(1);
  actor.InitUniform(&rng);
  auto w = nn::ToPolicyWeights(actor, 3, 10.0f, obs_dim, 1);
  w.set_rules(rules);
  w.set_observation(obs);
  return w;
}

TEST(RulesTest, PolicyFileRulesAreAdoptedAndMismatchesRefused) {
  testing::TempDir dir;
  const std::string paper = (dir.path() / "paper.pb").string();
  ASSERT_TRUE(nn::SavePolicyFile(paper, Weights(60, "paper", "paper")).ok());
  const std::string conflict = (dir.path() / "conflict.pb").string();
  ASSERT_TRUE(nn::SavePolicyFile(conflict, Weights(88, "mtc", "conflict")).ok());
  const std::string old = (dir.path() / "old.pb").string();
  ASSERT_TRUE(nn::SavePolicyFile(old, Weights(60, "", "")).ok());
  auto req = [](const std::string& path) {
    EvalRequest r;
    r.method = "policy";
    r.policy_ref = path;
    return r;
  };
  // Nothing asked: the policy's own rules and observation.
  EvalRequest r = req(paper);
  auto s = PrepareEval(&r, mtc::v1::EnvConfig(), true);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s->env.rules, RuleSet::kPaper);
  EXPECT_EQ(s->env.speed_mode, 39);
  r = req(conflict);
  s = PrepareEval(&r, mtc::v1::EnvConfig(), true);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s->env.rules, RuleSet::kMtc);
  EXPECT_EQ(s->env.observation_kind, ObservationKind::kConflict);
  // Asked for something else: refused, both named.
  mtc::v1::EnvConfig ask;
  ask.set_rules("mtc");
  r = req(paper);
  s = PrepareEval(&r, ask, true);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), StatusCode::kInvalidArgument);
  for (const char* part : {"'paper'", "'mtc'", "rules", "paper.pb"}) {
    EXPECT_NE(s.status().message().find(part), std::string::npos) << s.status().ToString();
  }
  ask.Clear();
  ask.set_observation("paper");
  r = req(conflict);
  s = PrepareEval(&r, ask, true);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.status().message().find("observation"), std::string::npos);
  EXPECT_NE(s.status().message().find("'conflict'"), std::string::npos);
  // An older file without a record: the paper's 60 floats, the asked rules.
  r = req(old);
  s = PrepareEval(&r, mtc::v1::EnvConfig(), true);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s->env.observation_kind, ObservationKind::kPaper);
  EXPECT_EQ(s->env.rules, RuleSet::kMtc);
  ask.Clear();
  ask.set_observation("conflict");
  r = req(old);
  EXPECT_FALSE(PrepareEval(&r, ask, true).ok()) << "60 inputs cannot take 88 floats";
  // Baselines take the env as given; full-throttle drives at +10.
  r.method = "full-throttle";
  s = PrepareEval(&r, mtc::v1::EnvConfig(), true);
  ASSERT_TRUE(s.ok());
  ASSERT_NE(s->actions, nullptr);
  Eigen::MatrixXf act;
  s->actions->Act(Eigen::MatrixXf::Zero(60, 3), &act);
  EXPECT_EQ(act, Eigen::MatrixXf::Constant(1, 3, 10.0f));
}

// "Do not block the box": standing inside the control zone costs
// zone_halt_cost on top of halt_cost; standing outside it, or moving inside
// it, does not.
TEST(RulesTest, StandingInsideTheJunctionBoxCostsMore) {
  FakeSimulator sim;
  // in: stands at the zone's centre; out: stands 100 m away; mover: drives
  // through the zone. The zone (Zone()) is the 30 m disc around (0, 0).
  sim.frames.push_back({{{"in", "out", "mover"}, {}, {}, 0},
                        {V("in", 0, 5, 0), V("out", 100, 0, 0), V("mover", 0, -10, 8)}});
  sim.frames.push_back({{{}, {}, {}, 0}, {V("in", 0, 5, 0), V("out", 100, 0, 0), V("mover", 0, -2, 8)}});
  sim.frames.push_back({{{}, {}, {}, 0}, {V("in", 0, 5, 0), V("out", 100, 0, 0), V("mover", 0, 6, 8)}});
  EnvConfig config;  // mtc defaults
  config.learning.step_cost = 0.1;
  config.learning.halt_cost = 0.2;
  config.learning.zone_halt_cost = 0.5;
  config.learning.conflict_cost = 0;
  Env env(&sim, config);
  EpisodeSpec spec;
  spec.penetration = 1;
  spec.max_steps = 3;
  ASSERT_TRUE(env.Reset(Zone(), spec).ok());
  mtc::v1::TransitionBatch b;
  ASSERT_TRUE(env.Step(Actions(0, 0), &b).ok());
  ASSERT_EQ(env.rv_count(), 3);
  std::map<std::string, int> col;
  for (int j = 0; j < env.rv_count(); ++j) col[env.rv_ids()[j]] = j;
  ASSERT_TRUE(env.Step(Actions(3, 0), &b).ok());
  ASSERT_EQ(b.reward_size(), 3);
  EXPECT_FLOAT_EQ(b.reward(col["in"]), -0.1f - 0.2f - 0.5f);
  EXPECT_FLOAT_EQ(b.reward(col["out"]), -0.1f - 0.2f);
  EXPECT_FLOAT_EQ(b.reward(col["mover"]), -0.1f);
}

}  // namespace
}  // namespace mtc::worker
