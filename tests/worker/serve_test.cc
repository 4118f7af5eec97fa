// `mtc-worker serve` logic against a stand-in for mtc-server's cluster API on
// a real socket, with real SUMO.
#include "worker/serve.h"

#include "common/observation_layout.h"

#include <gtest/gtest.h>

#include <thread>

#include "common/transport.h"
#include "mtc/v1/cluster.pb.h"
#include "tests/worker/test_nets.h"

namespace mtc::worker {
namespace {

using namespace std::chrono_literals;

TEST(ServeTest, RunsEvalTasksAndReportsEachResult) {
  testing::TempDir dir;
  testing::MakeCross(dir.path(), 400);
  zmq::context_t zctx;
  transport::RouterServer server(zctx, "tcp://127.0.0.1:*", "cluster");
  ASSERT_TRUE(server.status().ok());

  mtc::v1::Assignment a;
  a.set_job_id("job-1");
  a.set_assignment_id("as-1");
  auto* ew = a.mutable_eval();
  ew->set_catalog_dir(dir.path().parent_path().string());
  auto add_task = [&](const std::string& method, const std::string& sdir, const std::string& key) {
    auto* t = ew->add_tasks();
    t->set_scenario_id("cross");
    t->set_method(method);
    t->set_seed(3);
    t->set_horizon_steps(100);
    t->set_scenario_dir(sdir);
    t->set_task_key(key);
  };
  add_task("notl", dir.path().filename().string(), "k-notl");  // relative to the catalog dir
  add_task("tl", dir.path().string(), "k-tl");
  add_task("tl", "/nonexistent/scenario", "k-missing");
  add_task("policy", dir.path().string(), "k-nopolicy");  // no policy file

  std::atomic<bool> stop{false};
  Status served;
  std::thread worker([&] { served = Serve(server.endpoint(), "w-serve", &stop); });
  std::map<std::string, mtc::v1::EpisodeMetrics> results;
  bool released = false, registered = false;
  mtc::v1::Release release;
  const auto deadline = std::chrono::steady_clock::now() + 30s;
  while (!released && std::chrono::steady_clock::now() < deadline) {
    auto req = server.Receive(transport::Millis(20));
    if (!req) continue;
    const std::string& type = req->envelope.payload_type();
    if (type == "mtc.v1.Register") {
      registered = true;
      mtc::v1::RegisterReply r;
      r.set_heartbeat_interval_ms(50);
      server.Reply(*req, r);
    } else if (type == "mtc.v1.Heartbeat") {
      mtc::v1::HeartbeatReply r;
      *r.mutable_assignment() = a;
      server.Reply(*req, r);
    } else if (type == "mtc.v1.EvalResult") {
      mtc::v1::EvalResult r;
      ASSERT_TRUE(transport::Unpack(req->envelope, &r).ok());
      EXPECT_EQ(r.member_id(), "w-serve");
      EXPECT_EQ(r.job_id(), "job-1");
      results[r.task_key()] = r.metrics();
      server.Reply(*req, mtc::v1::Ack());
    } else if (type == "mtc.v1.Release") {
      ASSERT_TRUE(transport::Unpack(req->envelope, &release).ok());
      released = true;
      server.Reply(*req, mtc::v1::Ack());
    } else {
      server.Reply(*req, mtc::v1::Ack());
    }
  }
  stop = true;
  // Keep answering heartbeats (empty) while the worker shuts down.
  for (int i = 0; i < 20; ++i) {
    if (auto req = server.Receive(transport::Millis(20)))
      server.Reply(*req, mtc::v1::HeartbeatReply());
  }
  worker.join();
  ASSERT_TRUE(served.ok()) << served.ToString();
  EXPECT_TRUE(registered);
  ASSERT_TRUE(released);
  EXPECT_EQ(release.assignment_id(), "as-1");
  EXPECT_FALSE(release.failed()) << release.reason();
  ASSERT_EQ(results.size(), 4u);
  EXPECT_FALSE(results["k-notl"].failed()) << results["k-notl"].error();
  EXPECT_EQ(results["k-notl"].steps(), 100u);
  EXPECT_EQ(results["k-notl"].method(), "notl");
  EXPECT_FALSE(results["k-tl"].failed()) << results["k-tl"].error();
  EXPECT_GT(results["k-tl"].departed(), 0u);
  EXPECT_TRUE(results["k-missing"].failed());
  EXPECT_NE(results["k-missing"].error().find("/nonexistent/scenario"), std::string::npos);
  EXPECT_TRUE(results["k-nopolicy"].failed());
}

TEST(ServeTest, EnvConfigFromProtoKeepsDefaultsAndRejectsNoise) {
  mtc::v1::EnvConfig p;
  auto c = EnvConfigFromProto(p);
  ASSERT_TRUE(c.ok());
  EXPECT_DOUBLE_EQ(c->reward.gamma, 5.0);
  EXPECT_DOUBLE_EQ(c->collision_stoptime_s, 10.0);
  p.set_reward_beta(3);
  p.set_collision_stoptime_s(4);
  c = EnvConfigFromProto(p);
  ASSERT_TRUE(c.ok());
  EXPECT_DOUBLE_EQ(c->reward.beta, 3.0);
  EXPECT_DOUBLE_EQ(c->collision_stoptime_s, 4.0);
  EXPECT_DOUBLE_EQ(c->reward.wait_low_s, 20.0);  // absent: the paper's W_l, W_h
  EXPECT_DOUBLE_EQ(c->reward.wait_high_s, 30.0);
  // W_l = 0 is expressible (explicit presence), W_h must stay above it.
  p.set_wait_low_s(0);
  p.set_wait_high_s(4);
  c = EnvConfigFromProto(p);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_DOUBLE_EQ(c->reward.wait_low_s, 0.0);
  EXPECT_DOUBLE_EQ(c->reward.wait_high_s, 4.0);
  p.set_wait_high_s(0);
  auto bad = EnvConfigFromProto(p);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("wait_high_s"), std::string::npos);
  p.set_wait_high_s(4);
  p.set_human_speed_noise(true);  // upstream's noise, on its own
  c = EnvConfigFromProto(p);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_TRUE(c->human_speed_noise);
  EXPECT_EQ(c->rules, RuleSet::kMtc);
  EXPECT_EQ(c->speed_mode, 7);
}

TEST(ServeTest, EnvConfigFromProtoAppliesRuleSetsAndNamesBadFields) {
  mtc::v1::EnvConfig p;
  auto c = EnvConfigFromProto(p);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->rules, RuleSet::kMtc);
  EXPECT_EQ(c->speed_mode, 7);
  EXPECT_FALSE(c->human_speed_noise);
  EXPECT_EQ(c->learning.reward, LearningReward::kLocal);
  EXPECT_TRUE(c->learning.collision_terminal);
  EXPECT_EQ(c->observation_kind, ObservationKind::kPaper);
  p.set_rules("paper");
  c = EnvConfigFromProto(p);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->speed_mode, 39);
  EXPECT_TRUE(c->human_speed_noise);
  EXPECT_EQ(c->learning.reward, LearningReward::kGlobal);
  EXPECT_FALSE(c->learning.collision_terminal);
  EXPECT_DOUBLE_EQ(c->learning.collision_penalty, 0.0);
  p.set_speed_mode(7);  // a single knob overridden on top of the rule set
  p.set_observation("conflict");
  p.set_collision_penalty(80);
  c = EnvConfigFromProto(p);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->speed_mode, 7);
  EXPECT_EQ(c->observation_kind, ObservationKind::kConflict);
  EXPECT_EQ(ObservationDim(c->observation_kind), 88);
  EXPECT_DOUBLE_EQ(c->learning.collision_penalty, 80.0);
  struct Bad {
    const char* field;
    mtc::v1::EnvConfig env;
  };
  std::vector<Bad> bad(6);
  bad[0] = {"env.rules", {}};
  bad[0].env.set_rules("fast");
  bad[1] = {"env.observation", {}};
  bad[1].env.set_observation("lidar");
  bad[2] = {"env.learning_reward", {}};
  bad[2].env.set_learning_reward("selfish");
  bad[3] = {"env.speed_mode", {}};
  bad[3].env.set_speed_mode(128);
  bad[4] = {"env.collision_penalty", {}};
  bad[4].env.set_collision_penalty(-1);
  bad[5] = {"env.transition_fraction", {}};
  bad[5].env.set_transition_fraction(1.5);
  for (const Bad& b : bad) {
    auto r = EnvConfigFromProto(b.env);
    ASSERT_FALSE(r.ok()) << b.field;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find(b.field), std::string::npos) << r.status().ToString();
  }
}

TEST(ServeTest, ObservationSizesAgreeWithTheSharedLayout) {
  EXPECT_EQ(ObservationDim(ObservationKind::kPaper), ObservationDimOf("paper"));
  EXPECT_EQ(ObservationDim(ObservationKind::kConflict), ObservationDimOf("conflict"));
  EXPECT_EQ(ObservationDimOf(""), 60);
  EXPECT_EQ(ObservationDimOf("lidar"), -1);
}

}  // namespace
}  // namespace mtc::worker
