// Real SUMO (libsumo) on networks the tests build with netconvert.
#include <google/protobuf/util/json_util.h>
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>

#include "nn/mlp.h"
#include "nn/policy.h"
#include "tests/worker/test_nets.h"
#include "worker/rollout.h"
#include "worker/scenario.h"
#include "worker/sumo_sim.h"

namespace mtc::worker {
namespace {

using testing::MakeCross;
using testing::MakeSignalRoad;
using testing::TempDir;
using testing::WriteText;
namespace fs = std::filesystem;

EvalRequest Req(const std::string& method, double p, uint64_t seed, int steps) {
  EvalRequest r;
  r.method = method;
  r.penetration = p;
  r.seed = seed;
  r.steps = steps;
  return r;
}

std::shared_ptr<const nn::Policy> RandomPolicy(uint64_t seed) {
  nn::Mlp actor({60, 32, 32, 2});
  std::mt19937_64 rng(seed);
  actor.InitUniform(&rng);
  auto p = nn::Policy::FromWeights(nn::ToPolicyWeights(actor, 1, 10.0f, 60, 1));
  EXPECT_TRUE(p.ok()) << p.status().ToString();
  return std::make_shared<const nn::Policy>(std::move(*p));
}

void ExpectSameMetrics(const mtc::v1::EpisodeMetrics& a, const mtc::v1::EpisodeMetrics& b) {
  mtc::v1::EpisodeMetrics x = a, y = b;
  x.clear_wall_s();
  y.clear_wall_s();
  EXPECT_EQ(x.SerializeAsString(), y.SerializeAsString()) << x.ShortDebugString() << "\nvs\n"
                                                          << y.ShortDebugString();
}

class SumoTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    cross_ = new TempDir();
    MakeCross(cross_->path(), 400);
  }
  static void TearDownTestSuite() {
    delete cross_;
    cross_ = nullptr;
  }
  static ScenarioInfo Cross() {
    auto s = LoadScenarioDir(cross_->path().string());
    EXPECT_TRUE(s.ok()) << s.status().ToString();
    return *s;
  }
  static TempDir* cross_;
  LibsumoSimulator sim_;
};
TempDir* SumoTest::cross_ = nullptr;

TEST_F(SumoTest, PlainDirScenarioHasAZoneAroundTheJunction) {
  ScenarioInfo s = Cross();
  EXPECT_EQ(s.junctions, 1);
  EXPECT_TRUE(s.has_signals);
  EXPECT_NEAR(s.max_lane_speed, 13.89, 1e-6);
  EXPECT_GE(s.zone_radius_m, 15.0);
  EXPECT_LT(s.zone_radius_m, 50.0);
}

TEST_F(SumoTest, SameSeedSameMetricsRandomAndPolicy) {
  ScenarioInfo s = Cross();
  RandomActions r1(9), r2(9);
  auto a = RunEvalEpisode(&sim_, EnvConfig(), s, Req("random", 0.5, 4, 300), &r1);
  auto b = RunEvalEpisode(&sim_, EnvConfig(), s, Req("random", 0.5, 4, 300), &r2);
  ASSERT_FALSE(a.failed()) << a.error();
  EXPECT_GT(a.departed(), 50u);
  ExpectSameMetrics(a, b);
  PolicyActions p1(RandomPolicy(1), true, 4), p2(RandomPolicy(1), true, 4);
  auto c = RunEvalEpisode(&sim_, EnvConfig(), s, Req("policy", 1.0, 4, 300), &p1);
  auto d = RunEvalEpisode(&sim_, EnvConfig(), s, Req("policy", 1.0, 4, 300), &p2);
  ASSERT_FALSE(c.failed()) << c.error();
  ExpectSameMetrics(c, d);
  // Another seed gives another episode.
  RandomActions r3(9);
  auto e = RunEvalEpisode(&sim_, EnvConfig(), s, Req("random", 0.5, 5, 300), &r3);
  mtc::v1::EpisodeMetrics x = a, y = e;
  x.clear_wall_s();
  y.clear_wall_s();
  x.clear_seed();
  y.clear_seed();
  EXPECT_NE(x.SerializeAsString(), y.SerializeAsString());
}

// The vehicle list LibsumoSimulator keeps from the step events (instead of
// getIDList) against getIDList in every step, through departures, arrivals,
// collision removals and teleports (a 3 s teleport timeout makes jams teleport).
TEST_F(SumoTest, KeptVehicleListMatchesSumoThroughCollisionsAndTeleports) {
  ScenarioInfo s = Cross();
  EnvConfig config;
  ApplyRuleSet(RuleSet::kPaper, &config);  // speed mode 39 and noise: collisions happen
  config.time_to_teleport_s = 3;
  sim_.set_verify_vehicle_list(true);
  RandomActions random(3);
  auto m = RunEvalEpisode(&sim_, config, s, Req("random", 1.0, 2, 400), &random);
  ASSERT_FALSE(m.failed()) << m.error();
  EXPECT_GT(m.arrived(), 20u);
  EXPECT_GT(m.collisions(), 0u);
  EXPECT_GT(m.teleports(), 0u);
  EXPECT_EQ(sim_.vehicle_list_resyncs(), 0);
  auto tl = RunEvalEpisode(&sim_, config, s, Req("tl", 0, 2, 400), nullptr);
  ASSERT_FALSE(tl.failed()) << tl.error();
  EXPECT_EQ(sim_.vehicle_list_resyncs(), 0);
}

TEST_F(SumoTest, SignalsPreventCollisionsThatNoRightOfWayCauses) {
  ScenarioInfo s = Cross();
  auto notl = RunEvalEpisode(&sim_, EnvConfig(), s, Req("notl", 0, 1, 400), nullptr);
  auto tl = RunEvalEpisode(&sim_, EnvConfig(), s, Req("tl", 0, 1, 400), nullptr);
  ASSERT_FALSE(notl.failed()) << notl.error();
  ASSERT_FALSE(tl.failed()) << tl.error();
  EXPECT_EQ(tl.collisions(), 0u);
  EXPECT_GT(notl.collisions(), 0u);  // crossing flows, lights all-green, no right of way
  EXPECT_GT(tl.avg_wait_s(), notl.avg_wait_s());
  EXPECT_GT(tl.arrived(), 100u);
}

TEST_F(SumoTest, KnownArrivalsAndWaitsOnASignalRoad) {
  TempDir dir;
  MakeSignalRoad(dir.path(), 40, 3);  // departures at 0, 5, 10; red until t=40
  auto s = LoadScenarioDir(dir.path().string());
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  auto tl = RunEvalEpisode(&sim_, EnvConfig(), *s, Req("tl", 0, 1, 120), nullptr);
  ASSERT_FALSE(tl.failed()) << tl.error();
  EXPECT_EQ(tl.departed(), 3u);
  EXPECT_EQ(tl.arrived(), 3u);
  EXPECT_EQ(tl.collisions(), 0u);
  EXPECT_EQ(tl.not_inserted(), 0u);
  // Each reaches the stop line (100 m at 10 m/s) and waits for green at t=40:
  // roughly 40 - 10 - 5 i - queueing, i.e. 20..32 s on average.
  EXPECT_GT(tl.mean_trip_wait_s(), 18.0);
  EXPECT_LT(tl.mean_trip_wait_s(), 32.0);
  EXPECT_NEAR(tl.arrivals_per_hour(), 3 * 3600.0 / 120, 1e-9);
  // Lights held green: nobody waits, all arrive.
  auto notl = RunEvalEpisode(&sim_, EnvConfig(), *s, Req("notl", 0, 1, 120), nullptr);
  ASSERT_FALSE(notl.failed()) << notl.error();
  EXPECT_EQ(notl.arrived(), 3u);
  EXPECT_DOUBLE_EQ(notl.mean_trip_wait_s(), 0.0);
  EXPECT_DOUBLE_EQ(notl.avg_wait_s(), 0.0);
  // Each trip takes ~21 s with one vehicle in the network at a time (5 s
  // headway): throughput rate = mean over counted steps of arrivals/in-network.
  EXPECT_GT(notl.throughput_rate(), 0.0);
}

TEST_F(SumoTest, VehicleTypesCarryTheConfiguredCarFollowingModel) {
  // The worker retypes every vehicle to copies of SUMO's default type; the
  // model chosen with --default.carfollowmodel must reach them.
  ScenarioInfo s = Cross();
  EnvConfig idm, krauss;
  krauss.car_follow_model = "Krauss";
  auto a = RunEvalEpisode(&sim_, idm, s, Req("tl", 0, 1, 300), nullptr);
  auto b = RunEvalEpisode(&sim_, krauss, s, Req("tl", 0, 1, 300), nullptr);
  ASSERT_FALSE(a.failed()) << a.error();
  ASSERT_FALSE(b.failed()) << b.error();
  EXPECT_NE(a.avg_wait_s(), b.avg_wait_s());
  EnvConfig bogus;
  bogus.car_follow_model = "NoSuchModel";
  auto c = RunEvalEpisode(&sim_, bogus, s, Req("tl", 0, 1, 10), nullptr);
  EXPECT_TRUE(c.failed());
}

TEST_F(SumoTest, EnvProducesBoundedObservationsAndTerminalTransitions) {
  ScenarioInfo s = Cross();
  Env env(&sim_, EnvConfig());
  EpisodeSpec spec;
  spec.penetration = 1.0;
  spec.seed = 2;
  spec.max_steps = 200;
  ASSERT_TRUE(env.Reset(s, spec).ok());
  RandomActions actions(3);
  mtc::v1::TransitionBatch batch;
  Eigen::MatrixXf act;
  int max_rvs = 0;
  while (!env.episode_over()) {
    actions.Act(env.observations(), &act);
    ASSERT_TRUE(env.Step(act, &batch).ok());
    max_rvs = std::max(max_rvs, env.rv_count());
    ASSERT_LE(env.observations().maxCoeff(), 1.0f);
    ASSERT_GE(env.observations().minCoeff(), -1.0f);
  }
  EXPECT_GT(max_rvs, 3);
  int done = 0, truncated = 0;
  for (int i = 0; i < batch.done_size(); ++i) {
    done += batch.done(i);
    truncated += batch.truncated(i);
  }
  EXPECT_GT(done, 0);
  EXPECT_GT(truncated, 0);
  EXPECT_EQ(batch.obs_size(), batch.reward_size() * 60);
  env.Close();
}

TEST_F(SumoTest, MissingAndCorruptScenarioFiles) {
  EXPECT_EQ(LoadScenarioDir("/nonexistent/mtc").status().code(), StatusCode::kNotFound);
  TempDir empty;
  EXPECT_EQ(LoadScenarioDir(empty.path().string()).status().code(), StatusCode::kInvalidArgument);
  // Truncated network.
  TempDir bad;
  fs::copy(cross_->path() / "cross.rou.xml", bad.path() / "cross.rou.xml");
  WriteText(bad.path() / "cross.net.xml", "<net version=\"1.9\">\n  <edge id=\"x\"");
  auto st = LoadScenarioDir(bad.path().string()).status();
  EXPECT_EQ(st.code(), StatusCode::kDataLoss);
  EXPECT_NE(st.message().find("cross.net.xml"), std::string::npos);
  // scenario.json that does not parse, or points at a missing route file.
  TempDir js;
  WriteText(js.path() / "scenario.json", "{\"id\": 12, \"net_path\": ");
  st = LoadScenarioDir(js.path().string()).status();
  EXPECT_EQ(st.code(), StatusCode::kDataLoss);
  EXPECT_NE(st.message().find("scenario.json"), std::string::npos) << st.ToString();
  WriteText(js.path() / "scenario.json",
            R"({"id": "x", "net_path": "a.net.xml", "route_path": "a.rou.xml"})");
  st = LoadScenarioDir(js.path().string()).status();
  EXPECT_EQ(st.code(), StatusCode::kNotFound);
  EXPECT_NE(st.message().find("a.rou.xml"), std::string::npos) << st.ToString();
  // The route file exists, the network does not.
  WriteText(js.path() / "a.rou.xml", "<routes/>");
  st = LoadScenarioDir(js.path().string()).status();
  EXPECT_EQ(st.code(), StatusCode::kNotFound);
  EXPECT_NE(st.message().find("a.net.xml"), std::string::npos) << st.ToString();
  // A route file that is not XML: the episode fails at start with SUMO's
  // message naming the file, and nothing else is affected.
  TempDir bad_routes;
  fs::copy(cross_->path() / "cross.net.xml", bad_routes.path() / "cross.net.xml");
  WriteText(bad_routes.path() / "cross.rou.xml", "<routes><vehicle id=\"v\" depart=");
  auto br = LoadScenarioDir(bad_routes.path().string());
  ASSERT_TRUE(br.ok()) << br.status().ToString();
  auto bm = RunEvalEpisode(&sim_, EnvConfig(), *br, Req("notl", 0, 1, 10), nullptr);
  EXPECT_TRUE(bm.failed());
  EXPECT_NE(bm.error().find("cross.rou.xml"), std::string::npos) << bm.error();
  // A network SUMO rejects although it scans: the episode fails with SUMO's message.
  TempDir broken;
  fs::copy(cross_->path() / "cross.rou.xml", broken.path() / "cross.rou.xml");
  WriteText(
      broken.path() / "cross.net.xml",
      "<net version=\"1.9\"><junction id=\"C\" type=\"priority\" x=\"0\" y=\"0\"/>"
      "<edge id=\"e\"><lane id=\"e_0\" speed=\"13\" length=\"x\" shape=\"0,0 1,1\"/></edge></net>");
  auto s = LoadScenarioDir(broken.path().string());
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  auto m = RunEvalEpisode(&sim_, EnvConfig(), *s, Req("notl", 0, 1, 10), nullptr);
  EXPECT_TRUE(m.failed());
  EXPECT_NE(m.error().find("SUMO"), std::string::npos) << m.error();
  // The worker carries on.
  auto ok = RunEvalEpisode(&sim_, EnvConfig(), Cross(), Req("notl", 0, 1, 20), nullptr);
  EXPECT_FALSE(ok.failed()) << ok.error();
}

TEST_F(SumoTest, SumoErrorMidEpisodeIsReportedAndTheNextEpisodeRuns) {
  TempDir dir;
  fs::copy(cross_->path() / "cross.net.xml", dir.path() / "cross.net.xml");
  // A vehicle far in the future with an unknown edge: SUMO reads routes
  // incrementally and fails when it gets there.
  WriteText(dir.path() / "cross.rou.xml", R"(<routes>
  <flow id="ns" begin="0" end="250" vehsPerHour="600" from="NC" to="CS"/>
  <vehicle id="late" depart="300"><route edges="SC CN"/></vehicle>
  <vehicle id="ghost" depart="450"><route edges="NC nowhere"/></vehicle>
</routes>)");
  auto s = LoadScenarioDir(dir.path().string());
  ASSERT_TRUE(s.ok());
  auto m = RunEvalEpisode(&sim_, EnvConfig(), *s, Req("notl", 0, 1, 500), nullptr);
  EXPECT_TRUE(m.failed());
  EXPECT_GT(m.steps(), 10u);
  EXPECT_LT(m.steps(), 500u);
  EXPECT_NE(m.error().find("nowhere"), std::string::npos) << m.error();
  auto next = RunEvalEpisode(&sim_, EnvConfig(), Cross(), Req("notl", 0, 1, 50), nullptr);
  EXPECT_FALSE(next.failed()) << next.error();
  EXPECT_EQ(next.steps(), 50u);
}

}  // namespace
}  // namespace mtc::worker

namespace mtc::worker {
namespace {

// Runs `mtc-worker rollout ARGS` and returns (exit code, stdout).
std::pair<int, std::string> RunCli(const std::string& args) {
  const char* bin = std::getenv("MTC_BINARY_DIR");
  const std::string exe = std::string(bin ? bin : "build") + "/bin/mtc-worker";
  const std::string cmd = exe + " rollout " + args + " 2>/dev/null";
  FILE* p = popen(cmd.c_str(), "r");
  std::string out;
  char buf[4096];
  while (size_t n = fread(buf, 1, sizeof(buf), p)) out.append(buf, n);
  const int status = pclose(p);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

TEST(CliTest, RolloutWithAPolicyFilePrintsMetricsJson) {
  if (std::getenv("MTC_BINARY_DIR") == nullptr) GTEST_SKIP() << "run through ctest";
  TempDir dir;
  MakeCross(dir.path(), 400);
  nn::Mlp actor({60, 16, 2});
  std::mt19937_64 rng(1);
  actor.InitUniform(&rng);
  const std::string policy = (dir.path() / "policy.pb").string();
  ASSERT_TRUE(nn::SavePolicyFile(policy, nn::ToPolicyWeights(actor, 7, 10.0f, 60, 1)).ok());
  const std::string common =
      " --scenario " + dir.path().string() + " --steps 200 --seed 2 --penetration 0.8";
  auto [rc, out] = RunCli("--policy " + policy + common);
  ASSERT_EQ(rc, 0) << out;
  mtc::v1::EpisodeMetrics m;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(out, &m).ok()) << out;
  EXPECT_EQ(m.method(), "policy");
  EXPECT_EQ(m.steps(), 200u);
  EXPECT_DOUBLE_EQ(m.penetration(), 0.8);
  EXPECT_NE(m.policy_ref().find("@v7"), std::string::npos);
  EXPECT_GT(m.departed(), 0u);
  auto again = RunCli("--policy " + policy + common);
  mtc::v1::EpisodeMetrics m2;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(again.second, &m2).ok());
  m.clear_wall_s();
  m2.clear_wall_s();
  EXPECT_EQ(m.SerializeAsString(), m2.SerializeAsString());
  // A policy of the wrong shape and a corrupt policy file are refused.
  nn::Mlp wrong({50, 16, 2});
  wrong.InitUniform(&rng);
  ASSERT_TRUE(nn::SavePolicyFile(policy, nn::ToPolicyWeights(wrong, 8, 10.0f, 50, 1)).ok());
  EXPECT_EQ(RunCli("--policy " + policy + common).first, 1);
  WriteText(policy, "not a protobuf at all");
  EXPECT_EQ(RunCli("--policy " + policy + common).first, 1);
  EXPECT_EQ(RunCli("--policy tl --scenario /nonexistent").first, 1);
}

TEST(CliTest, BadSpeedModeIsAUsageErrorNamingTheFlag) {
  if (std::getenv("MTC_BINARY_DIR") == nullptr) GTEST_SKIP() << "run through ctest";
  const std::string exe = std::string(std::getenv("MTC_BINARY_DIR")) + "/bin/mtc-worker";
  const std::string cmd =
      exe + " rollout --scenario /nonexistent --speed-mode 300 2>&1 >/dev/null";
  FILE* p = popen(cmd.c_str(), "r");
  std::string err;
  char buf[4096];
  while (size_t n = fread(buf, 1, sizeof(buf), p)) err.append(buf, n);
  const int status = pclose(p);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 2);
  EXPECT_NE(err.find("--speed-mode"), std::string::npos) << err;
}

}  // namespace
}  // namespace mtc::worker
