// LearnerService over real loopback TCP sockets: snapshots (NOT_READY before
// weights), PUB broadcast with increasing versions, bad transitions rejected
// and counted, flood policies, budgets, final checkpoint/policy and resume.
#include <gtest/gtest.h>

#include <atomic>
#include <filesystem>
#include <thread>

#include "common/transport.h"
#include "learner/learner_service.h"
#include "nn/policy.h"

namespace mtc::learner {
namespace {

namespace fs = std::filesystem;
using std::chrono::milliseconds;

mtc::v1::SacConfig SmallConfig() {
  mtc::v1::SacConfig c;
  c.set_obs_dim(4);
  c.set_act_dim(1);
  c.add_hidden(32);
  c.add_hidden(32);
  c.set_batch_size(32);
  c.set_replay_capacity(5000);
  c.set_min_replay(64);
  c.set_samples_per_insert(-1);
  c.set_publish_every(5);
  c.set_seed(5);
  return c;
}

mtc::v1::TransitionBatch Transitions(int n, const std::string& worker = "w1",
                                     uint64_t version = 1) {
  mtc::v1::TransitionBatch b;
  b.set_worker_id(worker);
  b.set_policy_version(version);
  b.set_obs_dim(4);
  b.set_act_dim(1);
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < 4; ++k) {
      b.add_obs(0.1f * static_cast<float>(k + i % 7));
      b.add_next_obs(0.1f * static_cast<float>(k - i % 5));
    }
    b.add_action(static_cast<float>(i % 21 - 10));
    b.add_reward(static_cast<float>(i % 3) - 1.0f);
    b.add_done(i % 50 == 49);
  }
  return b;
}

// Runs svc->Step in a thread that owns the sockets after Bind().
class ServiceThread {
 public:
  explicit ServiceThread(LearnerService* svc) : svc_(svc) {
    thread_ = std::thread([this] {
      while (!stop_.load()) svc_->Step(milliseconds(5));
    });
  }
  ~ServiceThread() { Stop(); }
  void Stop() {
    stop_.store(true);
    if (thread_.joinable()) thread_.join();
  }

 private:
  LearnerService* svc_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

std::unique_ptr<LearnerService> MakeService(zmq::context_t& ctx, LearnerServiceOptions opt) {
  opt.metrics_every_s = 0;
  auto svc = LearnerService::Create(ctx, std::move(opt));
  MTC_CHECK(svc.ok(), svc.status().ToString());
  MTC_CHECK((*svc)->Bind().ok(), "bind failed");
  return std::move(svc).value();
}

// Polls `fn` until it returns true or `timeout` passes.
template <typename Fn>
bool WaitFor(Fn fn, milliseconds timeout = milliseconds(10000)) {
  auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    if (fn()) return true;
    std::this_thread::sleep_for(milliseconds(5));
  }
  return fn();
}

TEST(LearnerServiceTest, SnapshotIsNotReadyBeforeWeightsThenServesThem) {
  zmq::context_t ctx(1);
  LearnerServiceOptions opt;
  opt.config = SmallConfig();
  opt.publish_initial = false;
  auto svc = MakeService(ctx, opt);
  const auto ep = svc->endpoints();
  EXPECT_EQ(ep.transitions().rfind("tcp://127.0.0.1:", 0), 0u) << ep.transitions();
  EXPECT_NE(ep.transitions(), ep.weights_pub());
  ServiceThread loop(svc.get());

  transport::RequestClient client(ctx, ep.weights_snapshot(), "test-worker");
  mtc::v1::WeightsRequest req;
  mtc::v1::PolicyWeights w;
  Status st = client.Call(req, &w, milliseconds(3000));
  ASSERT_EQ(st.code(), StatusCode::kNotReady) << st.ToString();
  EXPECT_NE(st.message().find("NOT_READY"), std::string::npos);

  // A request of the wrong type gets UNKNOWN_TYPE, not a crash.
  auto raw = client.CallRaw(mtc::v1::Ack(), milliseconds(3000));
  ASSERT_TRUE(raw.ok());
  EXPECT_EQ(raw->error().code(), mtc::v1::ERROR_CODE_UNKNOWN_TYPE);

  transport::Pusher push(ctx, ep.transitions(), false, transport::OverflowPolicy::kBlock);
  ASSERT_TRUE(push.Send(Transitions(100)));
  ASSERT_TRUE(WaitFor([&] { return client.Call(req, &w, milliseconds(1000)).ok(); }));
  EXPECT_GE(w.version(), 1u);
  EXPECT_GE(w.updates(), 5u);  // first publish after publish_every updates
  auto policy = nn::Policy::FromWeights(w);
  EXPECT_TRUE(policy.ok()) << policy.status().ToString();
}

TEST(LearnerServiceTest, PublishesInitialWeightsAndIncreasingVersions) {
  zmq::context_t ctx(1);
  LearnerServiceOptions opt;
  opt.config = SmallConfig();
  opt.job_id = "job-7";
  auto svc = MakeService(ctx, opt);
  const auto ep = svc->endpoints();
  ServiceThread loop(svc.get());

  transport::RequestClient client(ctx, ep.weights_snapshot(), "w1");
  mtc::v1::PolicyWeights w;
  ASSERT_TRUE(client.Call(mtc::v1::WeightsRequest(), &w, milliseconds(3000)).ok());
  EXPECT_EQ(w.version(), 1u);  // initial weights, before any update
  EXPECT_EQ(w.updates(), 0u);
  EXPECT_EQ(w.job_id(), "job-7");
  EXPECT_EQ(w.obs_dim(), 4u);
  EXPECT_FLOAT_EQ(w.action_scale(), 10.0f);

  transport::Receiver sub(ctx, transport::Receiver::Kind::kSubscribe, ep.weights_pub(), false,
                          "test-sub");
  std::this_thread::sleep_for(milliseconds(100));  // slow joiner
  transport::Pusher push(ctx, ep.transitions(), false, transport::OverflowPolicy::kBlock);
  uint64_t last = 0;
  int received = 0;
  auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (received < 3 && std::chrono::steady_clock::now() < deadline) {
    push.Send(Transitions(40));
    auto env = sub.Receive(milliseconds(50));
    if (!env) continue;
    mtc::v1::PolicyWeights pw;
    ASSERT_TRUE(transport::Unpack(*env, &pw).ok());
    EXPECT_GT(pw.version(), last);
    EXPECT_EQ(pw.updates() % 5, 0u);
    EXPECT_TRUE(nn::Policy::FromWeights(pw).ok());
    last = pw.version();
    ++received;
  }
  EXPECT_EQ(received, 3);
  // Transitions that claim version 1 while the learner is at version >= 4.
  const uint64_t before = svc->inserted_atomic();
  push.Send(Transitions(40));
  ASSERT_TRUE(WaitFor([&] { return svc->inserted_atomic() >= before + 40; }));
  loop.Stop();
  auto m = svc->TakeMetrics();
  EXPECT_GT(m.updates(), 0u);
  EXPECT_GT(m.inserted(), 0u);
  EXPECT_GT(m.mean_policy_lag(), 0.0);
  EXPECT_LT(m.mean_policy_lag(), static_cast<double>(svc->version()));
}

TEST(LearnerServiceTest, BadTransitionsAreRejectedAndCountedWithoutTouchingReplay) {
  zmq::context_t ctx(1);
  LearnerServiceOptions opt;
  opt.config = SmallConfig();
  opt.config.set_min_replay(1000);  // no training: the replay size is exact
  opt.allowed_workers = {"w1"};
  auto svc = MakeService(ctx, opt);
  const auto ep = svc->endpoints();
  ServiceThread loop(svc.get());

  transport::Pusher push(ctx, ep.transitions(), false, transport::OverflowPolicy::kBlock);
  auto nan = Transitions(10);
  nan.set_reward(3, std::nanf(""));
  auto inf = Transitions(11);
  inf.set_next_obs(5, INFINITY);
  auto dims = Transitions(12);
  dims.set_obs_dim(60);
  auto short_action = Transitions(13);
  short_action.mutable_action()->RemoveLast();
  ASSERT_TRUE(push.Send(nan));
  ASSERT_TRUE(push.Send(inf));
  ASSERT_TRUE(push.Send(dims));
  ASSERT_TRUE(push.Send(short_action));
  ASSERT_TRUE(push.Send(Transitions(14, "stranger")));
  ASSERT_TRUE(push.Send(mtc::v1::Ack()));  // not a TransitionBatch
  zmq::socket_t raw(ctx, zmq::socket_type::push);
  raw.set(zmq::sockopt::linger, 0);
  raw.connect(ep.transitions());
  ASSERT_TRUE(raw.send(zmq::str_buffer("garbage, not an envelope"), zmq::send_flags::none));
  ASSERT_TRUE(push.Send(Transitions(20)));

  ASSERT_TRUE(WaitFor([&] { return svc->inserted_atomic() >= 20; }));
  std::this_thread::sleep_for(milliseconds(50));
  loop.Stop();
  EXPECT_EQ(svc->trainer().replay().size(), 20u);
  EXPECT_EQ(svc->trainer().counters().rejected, 10u + 11 + 12 + 13 + 14);
  EXPECT_EQ(svc->trainer().counters().rejected_batches, 5u);
  EXPECT_EQ(svc->malformed(), 2u);
  const auto m = svc->TakeMetrics();
  EXPECT_EQ(m.rejected(), 60u);
  EXPECT_EQ(m.rejected_batches(), 5u);
  EXPECT_EQ(m.malformed(), 2u);
}

TEST(LearnerServiceTest, LeasesRefuseAndCountStaleBatches) {
  zmq::context_t ctx(1);
  LearnerServiceOptions opt;
  opt.config = SmallConfig();
  opt.config.set_min_replay(1000);  // no training: the replay size is exact
  opt.leases_enforced = true;
  opt.leases = {{"w1", "a1"}};
  auto svc = MakeService(ctx, opt);
  const auto ep = svc->endpoints();
  auto batch = [](int n, const std::string& worker, const std::string& assignment,
                  uint64_t before) {
    auto b = Transitions(n, worker);
    b.set_assignment_id(assignment);
    b.set_transitions_before(before);
    b.set_batch_seq(before / 10 + 1);
    return b;
  };
  transport::Pusher push(ctx, ep.transitions(), false, transport::OverflowPolicy::kBlock);
  {
    ServiceThread loop(svc.get());
    ASSERT_TRUE(push.Send(batch(7, "w1", "a0", 0)));  // an earlier assignment
    ASSERT_TRUE(push.Send(batch(8, "w2", "a1", 0)));  // another worker's lease id
    ASSERT_TRUE(push.Send(batch(10, "w1", "a1", 0)));
    ASSERT_TRUE(WaitFor([&] { return svc->inserted_atomic() >= 10; }));
    std::this_thread::sleep_for(milliseconds(50));
  }
  EXPECT_EQ(svc->stale_batches(), 2u);
  EXPECT_EQ(svc->trainer().replay().size(), 10u);
  // The server moves w1 to a new assignment: the old lease ends.
  svc->SetLeases({{"w1", "a2"}});
  {
    ServiceThread loop(svc.get());
    ASSERT_TRUE(push.Send(batch(9, "w1", "a1", 10)));
    ASSERT_TRUE(push.Send(batch(5, "w1", "a2", 20)));  // batches before #3 never arrived
    ASSERT_TRUE(WaitFor([&] { return svc->inserted_atomic() >= 15; }));
    std::this_thread::sleep_for(milliseconds(50));
  }
  EXPECT_EQ(svc->stale_batches(), 3u);
  EXPECT_EQ(svc->trainer().replay().size(), 15u);
  EXPECT_EQ(svc->TakeMetrics().stale_batches(), 3u);
  const auto& stats = svc->lease_stats();
  ASSERT_EQ(stats.count({"w1", "a2"}), 1u);
  const LeaseStats& s = stats.at({"w1", "a2"});
  EXPECT_EQ(s.transitions, 5u);
  EXPECT_EQ(s.max_seq, 3u);
  EXPECT_EQ(s.max_end, 25u);
  EXPECT_EQ(s.gap(), 20u);
  EXPECT_EQ(stats.count({"w1", "a0"}), 0u);  // refused batches are not counted as received
}

TEST(LearnerServiceTest, FloodPolicyDropCountsAndBlockKeepsRatio) {
  // Each inserted transition must be sampled S = 256 times (8 updates of 32):
  // training can not keep up with the pusher below, so the limiter is flooded.
  constexpr double kSpi = 256, kTol = 256 + 32, kMin = 64;
  constexpr int kBatches = 200, kPerBatch = 50;
  for (const std::string policy : {"drop", "block"}) {
    zmq::context_t ctx(1);
    LearnerServiceOptions opt;
    opt.config = SmallConfig();
    opt.config.set_samples_per_insert(static_cast<float>(kSpi));
    opt.config.set_spi_tolerance(static_cast<float>(kTol));
    opt.config.set_flood_policy(policy);
    auto svc = MakeService(ctx, opt);
    ServiceThread loop(svc.get());
    transport::Pusher push(ctx, svc->endpoints().transitions(), false,
                           transport::OverflowPolicy::kBlock);
    for (int i = 0; i < kBatches; ++i) push.Send(Transitions(kPerBatch));
    std::this_thread::sleep_for(milliseconds(300));
    loop.Stop();
    const auto& lim = svc->trainer().limiter();
    const auto& c = svc->trainer().counters();
    const double diff = static_cast<double>(lim.inserted()) * kSpi - lim.sampled();
    const uint64_t seen = c.inserted_total + c.dropped;
    if (policy == "drop") {
      EXPECT_GT(c.dropped, 0u);
      EXPECT_EQ(seen, static_cast<uint64_t>(kBatches * kPerBatch)) << "drop reads everything";
      EXPECT_LE(diff, kSpi * kMin + kTol);
    } else {
      EXPECT_EQ(c.dropped, 0u);
      EXPECT_LT(seen, static_cast<uint64_t>(kBatches * kPerBatch)) << "block stops reading";
      EXPECT_LE(diff, kSpi * kMin + kTol + kSpi * kPerBatch);  // at most one batch over
    }
    EXPECT_GT(svc->trainer().sac().updates(), 0u) << policy;
    EXPECT_GE(diff, kSpi * kMin - kTol) << policy << ": never trains past its data";
  }
}

TEST(LearnerServiceTest, RunStopsAtBudgetWritesPolicyAndCheckpointAndResumes) {
  const fs::path dir =
      fs::temp_directory_path() / ("mtc_service_test_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  zmq::context_t ctx(1);
  LearnerServiceOptions opt;
  opt.config = SmallConfig();
  opt.config.set_checkpoint_every(20);
  opt.max_updates = 50;
  opt.checkpoint_dir = (dir / "ckpt").string();
  opt.policy_out = (dir / "policy.pb").string();
  opt.snapshot_every = 25;
  opt.snapshot_dir = (dir / "snapshots").string();
  auto svc = MakeService(ctx, opt);
  const auto ep = svc->endpoints();
  std::atomic<bool> done{false};
  Status run_status;
  std::thread runner([&] {
    run_status = svc->Run(nullptr);
    done.store(true);
  });
  transport::Pusher push(ctx, ep.transitions(), false, transport::OverflowPolicy::kBlock);
  push.Send(Transitions(200));
  ASSERT_TRUE(WaitFor([&] { return done.load(); }));
  runner.join();
  ASSERT_TRUE(run_status.ok()) << run_status.ToString();
  EXPECT_EQ(svc->trainer().sac().updates(), 50u);

  auto pw = nn::LoadPolicyFile(opt.policy_out);
  ASSERT_TRUE(pw.ok()) << pw.status().ToString();
  EXPECT_EQ(pw->updates(), 50u);
  EXPECT_EQ(pw->version(), svc->version());
  std::string path;
  auto cp = LoadLatestCheckpoint(opt.checkpoint_dir, &path);
  ASSERT_TRUE(cp.ok()) << cp.status().ToString();
  EXPECT_EQ(cp->updates(), 50u);
  EXPECT_EQ(cp->policy_version(), pw->version());
  EXPECT_TRUE(fs::exists(CheckpointPath(opt.checkpoint_dir, 40)));  // periodic one
  EXPECT_EQ(cp->last_published().SerializeAsString(), pw->SerializeAsString());
  // Policy snapshots for periodic evaluation, at 25 and 50 updates; the
  // newest is the final actor.
  auto s25 = nn::LoadPolicyFile((dir / "snapshots" / "policy-0000000025.pb").string());
  ASSERT_TRUE(s25.ok()) << s25.status().ToString();
  EXPECT_EQ(s25->updates(), 25u);
  EXPECT_EQ(svc->last_snapshot_path(), (dir / "snapshots" / "policy-0000000050.pb").string());
  auto s50 = nn::LoadPolicyFile(svc->last_snapshot_path());
  ASSERT_TRUE(s50.ok()) << s50.status().ToString();
  EXPECT_EQ(s50->updates(), 50u);
  ASSERT_EQ(s50->params_size(), pw->params_size());
  for (int i = 0; i < pw->params_size(); ++i) ASSERT_EQ(s50->params(i), pw->params(i));

  // Resume: same networks, versions continue strictly above the old ones.
  LearnerServiceOptions again;
  again.resume = *cp;
  auto svc2 = MakeService(ctx, again);
  EXPECT_EQ(svc2->trainer().sac().updates(), 50u);
  EXPECT_EQ(svc2->version(), pw->version() + 1);
  const auto& a = svc2->current_weights();
  ASSERT_EQ(a.params_size(), pw->params_size());
  for (int i = 0; i < a.params_size(); ++i) ASSERT_EQ(a.params(i), pw->params(i));
  fs::remove_all(dir);
}

TEST(LearnerServiceTest, EndpointsJsonHasTheThreeKeys) {
  mtc::v1::LearnerEndpoints e;
  e.set_transitions("tcp://127.0.0.1:1");
  e.set_weights_pub("tcp://127.0.0.1:2");
  e.set_weights_snapshot("tcp://127.0.0.1:3");
  EXPECT_EQ(EndpointsJson(e),
            "{\"transitions\":\"tcp://127.0.0.1:1\",\"weights_pub\":\"tcp://127.0.0.1:2\","
            "\"weights_snapshot\":\"tcp://127.0.0.1:3\"}");
}

}  // namespace
}  // namespace mtc::learner
