// The training loop against a learner stand-in on real sockets
// (tcp://127.0.0.1:*), with real SUMO on a netconvert-built crossing.
#include "worker/train_loop.h"

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <set>
#include <thread>

#include "common/transport.h"
#include "nn/mlp.h"
#include "nn/policy.h"
#include "tests/worker/test_nets.h"
#include "worker/sumo_sim.h"

namespace mtc::worker {
namespace {

using namespace std::chrono_literals;
using transport::Millis;

mtc::v1::PolicyWeights Weights(uint64_t version, int obs_dim = 60) {
  nn::Mlp actor({obs_dim, 16, 2});
  std::mt19937_64 rng(version);
  actor.InitUniform(&rng);
  return nn::ToPolicyWeights(actor, version, 10.0f, obs_dim, 1);
}

// The learner's three sockets (ephemeral ports unless given: a learner that
// comes back binds the endpoints of the one that died).
struct FakeLearner {
  explicit FakeLearner(const std::string& pull_ep = "tcp://127.0.0.1:*",
                       const std::string& pub_ep = "tcp://127.0.0.1:*",
                       const std::string& router_ep = "tcp://127.0.0.1:*")
      : pull(ctx, transport::Receiver::Kind::kPull, pull_ep, true, "pull"),
        pub(ctx, pub_ep),
        router(ctx, router_ep, "snapshot") {}
  zmq::context_t ctx{1};
  transport::Receiver pull;
  transport::Publisher pub;
  transport::RouterServer router;
  mtc::v1::PolicyWeights current;
  int not_ready_left = 0;
  int requests = 0;
  std::vector<mtc::v1::TransitionBatch> batches;

  // Serves snapshot requests and collects batches for `d`.
  void Serve(Millis d) {
    const auto end = std::chrono::steady_clock::now() + d;
    while (std::chrono::steady_clock::now() < end) {
      if (auto req = router.Receive(Millis(2))) {
        ++requests;
        if (not_ready_left > 0 || current.version() == 0) {
          --not_ready_left;
          router.ReplyError(*req, mtc::v1::ERROR_CODE_NOT_READY, "no weights yet");
        } else {
          router.Reply(*req, current);
        }
      }
      while (auto env = pull.Receive(Millis(0))) {
        mtc::v1::TransitionBatch b;
        ASSERT_TRUE(transport::Unpack(*env, &b).ok());
        batches.push_back(std::move(b));
      }
    }
  }
};

class TrainLoopTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir();
    testing::MakeCross(dir_->path(), 400);
  }
  static void TearDownTestSuite() { delete dir_; }

  TrainConfig Config(FakeLearner& l) {
    TrainConfig c;
    auto s = LoadScenarioDir(dir_->path().string());
    EXPECT_TRUE(s.ok());
    c.scenarios = {*s};
    c.penetrations = {0.5, 1.0};
    c.transitions_endpoint = l.pull.endpoint();
    c.weights_pub_endpoint = l.pub.endpoint();
    c.weights_snapshot_endpoint = l.router.endpoint();
    c.episode_steps = 150;
    c.batch_transitions = 100;
    c.worker_id = "w-test";
    c.seed = 3;
    return c;
  }
  static testing::TempDir* dir_;
  LibsumoSimulator sim_;
};
testing::TempDir* TrainLoopTest::dir_ = nullptr;

TEST_F(TrainLoopTest, FetchesWeightsFirstThenStreamsTaggedBatches) {
  FakeLearner learner;
  learner.current = Weights(1);
  learner.not_ready_left = 2;
  TrainConfig c = Config(learner);
  c.max_episodes = 2;
  TrainLoop loop(&sim_, c);
  Status result;
  std::thread worker([&] { result = loop.Run(nullptr); });
  while (loop.stats().episodes + loop.stats().failed_episodes < 2) learner.Serve(20ms);
  worker.join();
  learner.Serve(300ms);
  ASSERT_TRUE(result.ok()) << result.ToString();
  const TrainStats s = loop.stats();
  EXPECT_EQ(s.episodes, 2u);
  EXPECT_GE(learner.requests, 3);  // two NOT_READY, then weights
  EXPECT_EQ(s.policy_version, 1u);
  ASSERT_EQ(learner.batches.size(), s.batches_sent);
  EXPECT_EQ(s.batches_dropped_queue + s.batches_dropped_socket, 0u);
  uint64_t transitions = 0;
  std::set<uint64_t> episodes;
  for (const auto& b : learner.batches) {
    EXPECT_EQ(b.worker_id(), "w-test");
    EXPECT_EQ(b.policy_version(), 1u);
    EXPECT_EQ(b.obs_dim(), 60u);
    EXPECT_EQ(b.act_dim(), 1u);
    EXPECT_LE(b.reward_size(), 100 + 60);  // flushed at >= 100 (one step may add several)
    EXPECT_EQ(b.obs_size(), 60 * b.reward_size());
    EXPECT_EQ(b.next_obs_size(), 60 * b.reward_size());
    EXPECT_EQ(b.done_size(), b.reward_size());
    EXPECT_EQ(b.truncated_size(), b.reward_size());
    for (float a : b.action()) {
      EXPECT_LE(std::abs(a), 10.0f);
    }
    transitions += b.reward_size();
    episodes.insert(b.episode_id());
  }
  EXPECT_EQ(transitions, s.transitions);
  EXPECT_GT(transitions, 200u);
  EXPECT_EQ(episodes, (std::set<uint64_t>{1, 2}));
}

TEST_F(TrainLoopTest, AppliesNewerWeightsAndRejectsStaleAndMalformed) {
  FakeLearner learner;
  learner.current = Weights(1);
  TrainConfig c = Config(learner);
  c.episode_steps = 100;
  std::atomic<bool> stop{false};
  TrainLoop loop(&sim_, c);
  Status result;
  std::thread worker([&] { result = loop.Run(&stop); });
  const auto deadline = std::chrono::steady_clock::now() + 30s;
  auto seen_version = [&](uint64_t v) {
    for (const auto& b : learner.batches) {
      if (b.policy_version() == v) return true;
    }
    return false;
  };
  // Batches of the snapshot's v1 first; then v2 over PUB (repeated: PUB drops
  // until the subscription is up).
  while (!seen_version(1) && std::chrono::steady_clock::now() < deadline) learner.Serve(20ms);
  while (!seen_version(2) && std::chrono::steady_clock::now() < deadline) {
    learner.pub.Publish(Weights(2));
    learner.Serve(20ms);
  }
  // Stale v1, wrong obs_dim v3, bad checksum v4: all rejected, v2 kept.
  mtc::v1::PolicyWeights bad_checksum = Weights(4);
  bad_checksum.set_checksum(bad_checksum.checksum() ^ 1);
  while (std::chrono::steady_clock::now() < deadline &&
         (loop.stats().weights_rejected_stale == 0 || loop.stats().weights_rejected_invalid < 2)) {
    learner.pub.Publish(Weights(1));
    learner.pub.Publish(Weights(3, 50));
    learner.pub.Publish(bad_checksum);
    learner.Serve(20ms);
  }
  learner.Serve(300ms);
  stop = true;
  worker.join();
  ASSERT_TRUE(result.ok()) << result.ToString();
  const TrainStats s = loop.stats();
  EXPECT_GE(s.weights_rejected_stale, 1u);
  EXPECT_GE(s.weights_rejected_invalid, 2u);
  EXPECT_EQ(s.policy_version, 2u);
  EXPECT_EQ(s.weights_applied, 2u);
  EXPECT_TRUE(seen_version(1));
  EXPECT_TRUE(seen_version(2));
  // Batches of one episode never go back to an older version.
  std::map<uint64_t, uint64_t> last;
  for (const auto& b : learner.batches) {
    EXPECT_GE(b.policy_version(), last[b.episode_id()]);
    last[b.episode_id()] = b.policy_version();
    EXPECT_LE(b.policy_version(), 2u);
  }
}

TEST_F(TrainLoopTest, LearnerDisappearsWorkerKeepsPolicyAndBoundsItsQueue) {
  auto learner = std::make_unique<FakeLearner>();
  learner->current = Weights(5);
  TrainConfig c = Config(*learner);
  c.max_episodes = 3;
  c.batch_transitions = 20;
  c.push_hwm = 2;
  c.send_queue_batches = 3;
  c.episode_steps = 300;
  c.resync_after_ms = 20;
  c.snapshot_timeout_ms = 50;
  c.backoff_max_ms = 100;
  TrainLoop loop(&sim_, c);
  Status result;
  std::thread worker([&] { result = loop.Run(nullptr); });
  while (loop.stats().weights_applied == 0) learner->Serve(10ms);
  learner.reset();  // the learner dies: sockets closed
  worker.join();
  ASSERT_TRUE(result.ok()) << result.ToString();
  const TrainStats s = loop.stats();
  EXPECT_EQ(s.episodes, 3u);
  EXPECT_EQ(s.policy_version, 5u);
  EXPECT_GT(s.batches_dropped_socket + s.batches_dropped_queue, 0u);
  EXPECT_EQ(s.batches_sent + s.batches_dropped_socket + s.batches_dropped_queue, s.batches_queued);
  EXPECT_GE(s.snapshot_failures, 1u);  // tried to reconnect
}

TEST_F(TrainLoopTest, LearnerComesBackOnItsEndpointsAndTheWorkerResumes) {
  auto learner = std::make_unique<FakeLearner>();
  learner->current = Weights(5);
  TrainConfig c = Config(*learner);
  c.episode_steps = 100;
  c.batch_transitions = 20;
  c.resync_after_ms = 50;
  c.snapshot_timeout_ms = 50;
  c.backoff_max_ms = 100;
  const std::string pull = learner->pull.endpoint(), pub = learner->pub.endpoint(),
                    router = learner->router.endpoint();
  std::atomic<bool> stop{false};
  TrainLoop loop(&sim_, c);
  Status result;
  std::thread worker([&] { result = loop.Run(&stop); });
  const auto deadline = std::chrono::steady_clock::now() + 40s;
  auto before = [&] { return std::chrono::steady_clock::now() < deadline; };
  while (loop.stats().weights_applied == 0 && before()) learner->Serve(10ms);
  learner.reset();  // the learner dies
  const uint64_t steps_at_death = loop.stats().env_steps;
  // The worker keeps simulating with its last policy and retries the snapshot.
  while ((loop.stats().snapshot_failures == 0 || loop.stats().env_steps < steps_at_death + 100) &&
         before()) {
    std::this_thread::sleep_for(10ms);
  }
  EXPECT_EQ(loop.stats().policy_version, 5u);
  // A new learner (newer weights) binds the same endpoints.
  FakeLearner back(pull, pub, router);
  back.current = Weights(6);
  auto got_v6 = [&] {
    for (const auto& b : back.batches) {
      if (b.policy_version() == 6) return true;
    }
    return false;
  };
  while (!got_v6() && before()) back.Serve(20ms);
  stop = true;
  back.Serve(200ms);
  worker.join();
  ASSERT_TRUE(result.ok()) << result.ToString();
  const TrainStats s = loop.stats();
  EXPECT_GT(s.env_steps, steps_at_death + 100);
  EXPECT_GE(s.snapshot_failures, 1u);
  EXPECT_EQ(s.policy_version, 6u);
  EXPECT_EQ(s.weights_applied, 2u);
  ASSERT_TRUE(got_v6());
  EXPECT_GE(back.requests, 1);
  for (const auto& b : back.batches) {
    EXPECT_EQ(b.worker_id(), "w-test");
    EXPECT_GE(b.policy_version(), 5u);
  }
}

TEST_F(TrainLoopTest, SumoErrorsMidEpisodeAreCountedUntilTooManyInARow) {
  // Routes naming an unknown edge for a vehicle that SUMO reads only after
  // the start (routes are read incrementally): every episode fails mid-way.
  testing::TempDir broken;
  std::filesystem::copy(dir_->path() / "cross.net.xml", broken.path() / "cross.net.xml");
  testing::WriteText(broken.path() / "cross.rou.xml", R"(<routes>
  <flow id="ns" begin="0" end="400" vehsPerHour="600" from="NC" to="CS"/>
  <vehicle id="late" depart="250"><route edges="SC CN"/></vehicle>
  <vehicle id="ghost" depart="300"><route edges="NC nowhere"/></vehicle>
</routes>)");
  auto bad = LoadScenarioDir(broken.path().string());
  ASSERT_TRUE(bad.ok()) << bad.status().ToString();
  FakeLearner learner;
  learner.current = Weights(1);
  TrainConfig c = Config(learner);
  c.scenarios = {*bad};
  c.episode_steps = 400;
  for (const int64_t episodes : {3, 8}) {
    c.max_episodes = episodes;
    TrainLoop loop(&sim_, c);
    Status result;
    std::atomic<bool> done{false};
    std::thread worker([&] {
      result = loop.Run(nullptr);
      done = true;
    });
    const auto deadline = std::chrono::steady_clock::now() + 60s;
    while (!done && std::chrono::steady_clock::now() < deadline) learner.Serve(20ms);
    ASSERT_TRUE(done) << "TrainLoop::Run did not return";
    worker.join();
    const TrainStats s = loop.stats();
    EXPECT_EQ(s.episodes, 0u);
    EXPECT_NE(s.last_error.find("nowhere"), std::string::npos) << s.last_error;
    EXPECT_GT(s.env_steps, 10 * s.failed_episodes);  // mid-episode, not at the start
    if (episodes == 3) {
      // Failures are counted and the next episode runs.
      EXPECT_TRUE(result.ok()) << result.ToString();
      EXPECT_EQ(s.failed_episodes, 3u);
    } else {
      // Five in a row end the loop with the last error (and no deadlock).
      EXPECT_EQ(s.failed_episodes, 5u);
      EXPECT_NE(result.message().find("5 episodes failed in a row"), std::string::npos)
          << result.ToString();
    }
  }
  // Transitions up to each error were sent, one episode id per attempt.
  learner.Serve(200ms);
  std::set<uint64_t> ids;
  for (const auto& b : learner.batches) ids.insert(b.episode_id());
  EXPECT_EQ(ids, (std::set<uint64_t>{1, 2, 3, 4, 5}));
}

TEST_F(TrainLoopTest, NoLearnerNoWeightsNoEpisodes) {
  FakeLearner learner;  // never has weights
  TrainConfig c = Config(learner);
  c.max_wall_s = 0.5;
  TrainLoop loop(&sim_, c);
  std::thread serve([&] { learner.Serve(700ms); });
  Status st = loop.Run(nullptr);
  serve.join();
  EXPECT_EQ(st.code(), StatusCode::kUnavailable);
  EXPECT_EQ(loop.stats().episodes, 0u);
  EXPECT_GE(learner.requests, 1);
}

}  // namespace
}  // namespace mtc::worker
