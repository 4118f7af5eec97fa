// Scheduler and API tests of mtc-server over real loopback sockets and a real
// SQLite file. Members are MemberAgents whose work functions are fakes of the
// worker and learner (the real processes are covered by the end-to-end test).
#include "server/server.h"

#include <google/protobuf/util/json_util.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <filesystem>
#include <map>
#include <memory>
#include <thread>

#include "cluster/member_agent.h"
#include "common/crc32.h"
#include "common/file_util.h"
#include "common/transport.h"
#include "mtc/v1/learner.pb.h"
#include "report/eval_report.h"
#include "server/catalog_resolver.h"
#include "tests/server/catalog_fixture.h"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

using mtc::server::test_support::WriteCatalog;

// A fake member process: a MemberAgent on its own thread.
struct FakeMember {
  std::atomic<bool> stop{false};
  std::atomic<int> tasks_run{0};
  std::atomic<int> trainings_started{0};
  // Fake learner: whether it leaves its final policy in the job's
  // directory, and whether it first plants a directory where metrics.csv
  // goes (every row the server writes there then fails).
  std::atomic<bool> writes_policy{true};
  std::atomic<bool> blocks_metrics{false};
  // Fake worker: its TL episodes on roundabouts fail.
  std::atomic<bool> fails_tl_on_roundabouts{false};
  zmq::context_t ctx;
  std::unique_ptr<mtc::cluster::MemberAgent> agent;
  std::thread thread;
  ~FakeMember() {
    stop = true;
    if (thread.joinable()) thread.join();
  }
};

// Eval: one EvalResult per task, throughput = penetration / 100, category by name.
// Train: WorkerProgress every 20 ms until cancelled.
mtc::Status FakeWorkerWork(FakeMember* self, const mtc::v1::Assignment& a,
                           mtc::cluster::WorkContext& ctx, const std::atomic<bool>* hang) {
  if (hang && *hang) {
    while (true) std::this_thread::sleep_for(10ms);  // a hung or killed process
  }
  if (a.has_eval()) {
    for (const auto& t : a.eval().tasks()) {
      std::this_thread::sleep_for(20ms);
      mtc::v1::EvalResult r;
      r.set_member_id(ctx.member_id());
      r.set_job_id(a.job_id());
      r.set_task_key(t.task_key());
      auto* m = r.mutable_metrics();
      m->set_scenario_id(t.scenario_id());
      m->set_method(t.method());
      m->set_penetration(t.penetration());
      m->set_seed(t.seed());
      m->set_category(t.scenario_id()[0] == 'i' ? mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION
                                                : mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT);
      m->set_throughput_rate(t.method() == "tl" ? 0.01 : t.penetration() / 100);
      if (t.method() == "policy" && !t.policy_path().empty()) {
        // A policy's quality is its file's version: best at 50 updates.
        auto data = mtc::ReadFile(t.policy_path());
        mtc::v1::PolicyWeights w;
        if (!data.ok() || !w.ParseFromString(*data)) return mtc::DataLoss("bad policy file");
        const double v = static_cast<double>(w.version());
        m->set_throughput_rate(0.01 - std::abs(v - 50) * 1e-4);
        // Throughput peaks at version 50, but versions below 75 collide
        // more than TL does (2 per 1000): safe selection must skip them.
        m->set_collisions_per_1000(v < 75 ? 8.0 : 1.0);
      }
      if (t.method() == "tl") m->set_collisions_per_1000(2.0);
      m->set_avg_wait_s(t.method() == "notl" ? 500 : 100);
      if (self->fails_tl_on_roundabouts && t.method() == "tl" && t.scenario_id()[0] == 'r') {
        m->set_failed(true);
        m->set_error("SUMO error (the test)");
      }
      if (ctx.cancelled()) return mtc::Cancelled("withdrawn");
      MTC_RETURN_IF_ERROR(ctx.Report(r));
      ++self->tasks_run;
    }
    return mtc::Status::Ok();
  }
  if (a.has_train()) {
    EXPECT_FALSE(a.train().learner().transitions().empty());
    EXPECT_GT(a.train().scenario_dirs_size(), 0);
    ++self->trainings_started;
    uint64_t steps = 0;
    while (!ctx.cancelled()) {
      std::this_thread::sleep_for(20ms);
      steps += 100;
      mtc::v1::WorkerProgress p;
      p.set_member_id(ctx.member_id());
      p.set_job_id(a.job_id());
      p.set_env_steps(steps);
      (void)ctx.Report(p);
    }
    ++self->tasks_run;
    return mtc::Status::Ok();
  }
  return mtc::InvalidArgument("a worker got a learner assignment");
}

// Fake learner: ready at once, one "update" per 10 ms, policy file at the end.
mtc::Status FakeLearnerWork(FakeMember* self, const mtc::v1::Assignment& a,
                            mtc::cluster::WorkContext& ctx) {
  if (!a.has_learn()) return mtc::InvalidArgument("a learner got a worker assignment");
  if (self->blocks_metrics) {
    std::error_code ec;
    fs::create_directories(fs::path(a.learn().artifact_dir()) / "metrics.csv", ec);
  }
  mtc::v1::LearnerReady ready;
  ready.set_member_id(ctx.member_id());
  ready.set_job_id(a.job_id());
  ready.mutable_endpoints()->set_transitions("tcp://127.0.0.1:1");
  ready.mutable_endpoints()->set_weights_pub("tcp://127.0.0.1:2");
  ready.mutable_endpoints()->set_weights_snapshot("tcp://127.0.0.1:3");
  MTC_RETURN_IF_ERROR(ctx.Report(ready));
  uint64_t updates = 0;
  const uint64_t max = a.learn().spec().max_updates();
  while (!ctx.cancelled() && (max == 0 || updates < max)) {
    std::this_thread::sleep_for(10ms);
    ++updates;
    const uint64_t every = a.learn().spec().eval_every_updates();
    std::string snapshot;
    if (every > 0 && updates % every == 0) {
      // Snapshot named as the real learner names them; its version = updates.
      char name[64];
      std::snprintf(name, sizeof(name), "/snapshots/policy-%010llu.pb",
                    static_cast<unsigned long long>(updates));
      mtc::v1::PolicyWeights w;
      w.set_version(updates);
      snapshot = a.learn().artifact_dir() + name;
      MTC_RETURN_IF_ERROR(mtc::WriteFileAtomic(snapshot, w.SerializeAsString()));
    }
    if (updates % 5 == 0 || !snapshot.empty()) {
      mtc::v1::LearnerProgress p;
      p.set_member_id(ctx.member_id());
      p.set_job_id(a.job_id());
      p.mutable_metrics()->set_updates(updates);
      p.set_snapshot_path(snapshot);
      (void)ctx.Report(p);
    }
  }
  mtc::v1::PolicyWeights w;
  w.set_version(updates);
  if (self->writes_policy) {
    MTC_RETURN_IF_ERROR(
        mtc::WriteFileAtomic(a.learn().artifact_dir() + "/policy.pb", w.SerializeAsString()));
  }
  ++self->tasks_run;
  return mtc::Status::Ok();
}

class ServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() /
            ("mtc-server-" + std::to_string(getpid()) + "-" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(root_);
    WriteCatalog(root_ / "catalog");
    StartServer();
  }
  void TearDown() override {
    members_.clear();
    StopServer();
    fs::remove_all(root_);
  }

  void StartServer() {
    mtc::server::ServerOptions opt;
    opt.home = (root_ / "home").string();
    opt.client_endpoint = "tcp://127.0.0.1:*";
    opt.cluster_endpoint = "tcp://127.0.0.1:*";
    opt.heartbeat_interval = 50ms;
    opt.liveness = 4;
    server_ = std::make_unique<mtc::server::Server>(
        opt, mtc::server::MakeCatalogResolver((root_ / "catalog").string()));
    ASSERT_TRUE(server_->Init().ok());
    stop_server_ = false;
    server_thread_ = std::thread([this] { server_->Run(&stop_server_); });
    client_ =
        std::make_unique<mtc::transport::RequestClient>(ctx_, server_->client_endpoint(), "t");
  }
  void StopServer() {
    stop_server_ = true;
    if (server_thread_.joinable()) server_thread_.join();
    client_.reset();
    server_.reset();
  }

  FakeMember* AddMember(mtc::v1::MemberRole role, const std::string& id,
                        const std::atomic<bool>* hang = nullptr) {
    auto m = std::make_unique<FakeMember>();
    mtc::cluster::MemberOptions opt;
    opt.server = server_->cluster_endpoint();
    opt.role = role;
    opt.member_id = id;
    opt.request_timeout = 1000ms;
    m->agent = std::make_unique<mtc::cluster::MemberAgent>(m->ctx, opt);
    FakeMember* raw = m.get();
    m->thread = std::thread([raw, role, hang] {
      auto work = [&](const mtc::v1::Assignment& a, mtc::cluster::WorkContext& ctx) {
        return role == mtc::v1::MEMBER_ROLE_LEARNER ? FakeLearnerWork(raw, a, ctx)
                                                    : FakeWorkerWork(raw, a, ctx, hang);
      };
      (void)raw->agent->Run(work, &raw->stop);
    });
    members_.push_back(std::move(m));
    return raw;
  }

  std::string Submit(const mtc::v1::SubmitJob& s) {
    mtc::v1::SubmitJobReply reply;
    auto st = client_->Call(s, &reply, 2000ms);
    EXPECT_TRUE(st.ok()) << st.ToString();
    return reply.job_id();
  }
  mtc::v1::JobStatus Get(const std::string& id) {
    mtc::v1::GetJob q;
    q.set_job_id(id);
    mtc::v1::JobStatus s;
    EXPECT_TRUE(client_->Call(q, &s, 2000ms).ok());
    return s;
  }
  // Waits until the job ends (bounded) and returns its status.
  mtc::v1::JobStatus WaitDone(const std::string& id, std::chrono::seconds limit = 20s) {
    auto deadline = std::chrono::steady_clock::now() + limit;
    mtc::v1::JobStatus s;
    while (std::chrono::steady_clock::now() < deadline) {
      s = Get(id);
      if (s.state() >= mtc::v1::JOB_STATE_SUCCEEDED) return s;
      std::this_thread::sleep_for(20ms);
    }
    ADD_FAILURE() << "job " << id << " did not end: " << s.DebugString();
    return s;
  }
  static mtc::v1::SubmitJob EvalJob(int repeats,
                                    std::vector<std::string> methods = {"notl", "tl"}) {
    mtc::v1::SubmitJob s;
    auto* e = s.mutable_eval();
    for (auto& m : methods) e->add_methods(m);
    e->add_penetrations(0.5);
    e->add_penetrations(1.0);
    e->set_repeats(repeats);
    e->set_horizon_steps(10);
    return s;
  }

  fs::path root_;
  zmq::context_t ctx_;
  std::unique_ptr<mtc::server::Server> server_;
  std::thread server_thread_;
  std::atomic<bool> stop_server_{false};
  std::unique_ptr<mtc::transport::RequestClient> client_;
  std::vector<std::unique_ptr<FakeMember>> members_;
};

TEST_F(ServerTest, EvalJobSplitsAcrossWorkersAndAggregates) {
  auto* w1 = AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");
  auto* w2 = AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w2");
  std::string id = Submit(EvalJob(3, {"notl", "tl", "random"}));
  auto s = WaitDone(id);
  ASSERT_EQ(s.state(), mtc::v1::JOB_STATE_SUCCEEDED) << s.reason();
  // notl and tl: 2 test scenarios x 3 repeats each; random: x 2 penetrations.
  EXPECT_EQ(w1->tasks_run + w2->tasks_run, 6 + 6 + 12);
  EXPECT_GT(w1->tasks_run, 0);
  EXPECT_GT(w2->tasks_run, 0);
  mtc::v1::GetResults q;
  q.set_job_id(id);
  mtc::v1::GetResultsReply r;
  ASSERT_TRUE(client_->Call(q, &r, 2000ms).ok());
  EXPECT_EQ(r.report().episodes_size(), 24);
  EXPECT_FALSE(r.report().partial()) << r.report().partial_reason();
  // Rows: notl, tl at 0 % and random at 50 / 100 %, each with 3 subsets.
  ASSERT_EQ(r.report().rows_size(), 12);
  const auto& last = r.report().rows(r.report().rows_size() - 3);
  EXPECT_EQ(last.method(), "random");
  EXPECT_DOUBLE_EQ(last.penetration(), 1.0);
  EXPECT_EQ(last.subset(), "all");
  EXPECT_NEAR(last.throughput_rate_e3(), 10.0, 1e-9);
  EXPECT_EQ(last.episodes(), 6u);
  // The report artifact is downloadable.
  mtc::v1::DownloadArtifact d;
  d.set_job_id(id);
  d.set_name("report");
  mtc::v1::DownloadArtifactReply dr;
  ASSERT_TRUE(client_->Call(d, &dr, 2000ms).ok());
  EXPECT_NE(dr.data().find("| tl |"), std::string::npos);
  EXPECT_TRUE(dr.last());
}

// An eval job with a few failed episodes succeeds saying which are
// missing, and its tables show the cell's episodes n/N.
TEST_F(ServerTest, EvalJobWithFailedEpisodesSaysWhichAndItsTablesShowNofN) {
  FakeMember* w = AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");
  w->fails_tl_on_roundabouts = true;
  std::string id = Submit(EvalJob(1, {"notl", "tl"}));
  auto s = WaitDone(id);
  ASSERT_EQ(s.state(), mtc::v1::JOB_STATE_SUCCEEDED) << s.reason();
  EXPECT_EQ(s.reason().rfind("1 of 4 episodes failed, left out of the means", 0), 0u) << s.reason();
  EXPECT_NE(s.reason().find(" tl 0% seed "), std::string::npos) << s.reason();
  mtc::v1::GetResults q;
  q.set_job_id(id);
  mtc::v1::GetResultsReply r;
  ASSERT_TRUE(client_->Call(q, &r, 2000ms).ok());
  EXPECT_FALSE(r.report().partial());
  const std::string md = mtc::FormatMarkdown(r.report(), false);
  EXPECT_NE(md.find("| tl | 0 | 1/2 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| notl | 0 | 2/2 |"), std::string::npos) << md;
}

// Results of a job not yet done are what is complete, marked partial with
// the job's state and the episodes done of those planned.
TEST_F(ServerTest, ResultsOfAJobStillRunningAreMarkedPartial) {
  std::string id = Submit(EvalJob(3, {"notl", "tl", "random"}));
  mtc::v1::GetResults q;
  q.set_job_id(id);
  mtc::v1::GetResultsReply r;
  ASSERT_TRUE(client_->Call(q, &r, 2000ms).ok());
  EXPECT_TRUE(r.report().partial());
  EXPECT_NE(r.report().partial_reason().find("is still queued: 0 episodes complete"),
            std::string::npos)
      << r.report().partial_reason();
  AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");  // 24 episodes of 20 ms, one at a time
  bool seen_running = false;
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  while (!seen_running && std::chrono::steady_clock::now() < deadline) {
    ASSERT_TRUE(client_->Call(q, &r, 2000ms).ok());
    if (r.report().episodes_size() > 0 && r.report().episodes_size() < 24) {
      seen_running = true;
      EXPECT_TRUE(r.report().partial());
      EXPECT_EQ(r.report().episodes_planned(), 24u);
      EXPECT_NE(r.report().partial_reason().find(
                    "is still running: " + std::to_string(r.report().episodes_size()) +
                    " of 24 episodes complete"),
                std::string::npos)
          << r.report().partial_reason();
    }
    std::this_thread::sleep_for(5ms);
  }
  EXPECT_TRUE(seen_running) << "never saw the job with some episodes done";
  ASSERT_EQ(WaitDone(id).state(), mtc::v1::JOB_STATE_SUCCEEDED);
  ASSERT_TRUE(client_->Call(q, &r, 2000ms).ok());
  EXPECT_FALSE(r.report().partial());
}

TEST_F(ServerTest, MissingScenarioIsRefusedAtSubmit) {
  auto s = EvalJob(1);
  s.mutable_eval()->mutable_scenarios()->add_ids("i1-1000");
  s.mutable_eval()->mutable_scenarios()->add_ids("nowhere-3000");
  mtc::v1::SubmitJobReply reply;
  auto st = client_->Call(s, &reply, 2000ms);
  EXPECT_EQ(st.code(), mtc::StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("scenarios: "), std::string::npos) << st.ToString();
  EXPECT_NE(st.message().find("nowhere-3000"), std::string::npos) << st.ToString();
  auto bad_split = EvalJob(1);
  bad_split.mutable_eval()->mutable_scenarios()->set_split("validation");
  st = client_->Call(bad_split, &reply, 2000ms);
  EXPECT_NE(st.message().find("split"), std::string::npos) << st.ToString();
  auto bad_policy = EvalJob(1, {"notl", "job:job-77"});
  st = client_->Call(bad_policy, &reply, 2000ms);
  EXPECT_NE(st.message().find("methods[1]"), std::string::npos) << st.ToString();
}

TEST_F(ServerTest, ScenarioRemovedAfterSubmitFailsTheJobWithThatReason) {
  auto s = EvalJob(1);
  s.mutable_eval()->mutable_scenarios()->add_ids("r1-1000");
  // No worker yet: the job stays queued while the catalog changes under it.
  std::string id = Submit(s);
  fs::remove_all(root_ / "catalog" / "scenarios" / "r1-1000");
  AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");
  auto st = WaitDone(id);
  EXPECT_EQ(st.state(), mtc::v1::JOB_STATE_FAILED);
  EXPECT_NE(st.reason().find("r1-1000"), std::string::npos) << st.reason();
}

TEST_F(ServerTest, InvalidSpecsAreRefusedAtSubmit) {
  mtc::v1::SubmitJob no_budget;
  no_budget.mutable_train()->set_name("x");
  mtc::v1::SubmitJobReply reply;
  auto st = client_->Call(no_budget, &reply, 2000ms);
  EXPECT_EQ(st.code(), mtc::StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("budget"), std::string::npos) << st.ToString();
  auto bad_pen = EvalJob(1);
  bad_pen.mutable_eval()->add_penetrations(1.5);
  st = client_->Call(bad_pen, &reply, 2000ms);
  EXPECT_NE(st.message().find("penetration"), std::string::npos) << st.ToString();
  mtc::v1::SubmitJob empty;
  st = client_->Call(empty, &reply, 2000ms);
  EXPECT_NE(st.message().find("neither"), std::string::npos) << st.ToString();
  // Bounds and mixes that cannot work, each refused naming its field.
  auto train = [] {
    mtc::v1::SubmitJob s;
    s.mutable_train()->set_max_updates(10);
    s.mutable_train()->mutable_scenarios()->set_split("train");
    return s;
  };
  std::vector<std::pair<mtc::v1::SubmitJob, std::string>> bad;
  bad.push_back({train(), "penetrations"});
  bad.back().first.mutable_train()->add_penetrations(0);
  bad.push_back({train(), "sac.hidden"});
  bad.back().first.mutable_train()->mutable_sac()->add_hidden(65536);
  bad.push_back({train(), "name"});
  bad.back().first.mutable_train()->set_name(std::string(300, 'x'));
  bad.push_back({train(), "control character"});
  bad.back().first.mutable_train()->set_name("a\x1b[31mred");
  bad.push_back({train(), "max_updates"});
  bad.back().first.mutable_train()->set_max_updates(~0ull - 4);
  bad.push_back({train(), "env.rules"});
  bad.back().first.mutable_train()->mutable_env()->set_rules("fast");
  bad.push_back({train(), "env.observation"});
  bad.back().first.mutable_train()->mutable_env()->set_observation("lidar");
  // The extended observation with a network sized for the paper's 60 floats.
  bad.push_back({train(), "sac.obs_dim"});
  bad.back().first.mutable_train()->mutable_env()->set_observation("conflict");
  bad.back().first.mutable_train()->mutable_sac()->set_obs_dim(60);
  // A policy trained on the conflict observation, evaluated on the paper's.
  mtc::v1::PolicyWeights w;
  w.set_obs_dim(88);
  w.set_rules("mtc");
  w.set_observation("conflict");
  // (in MTC_HOME/policies: policy files by path come from there only)
  const std::string policy = (root_ / "home" / "policies" / "conflict.pb").string();
  ASSERT_TRUE(mtc::WriteFileAtomic(policy, w.SerializeAsString()).ok());
  bad.push_back({EvalJob(1, {policy, "notl"}), "'conflict'"});
  bad.back().first.mutable_eval()->mutable_env()->set_observation("paper");
  bad.push_back({EvalJob(1, {policy}), "rules 'mtc'"});
  bad.back().first.mutable_eval()->mutable_env()->set_rules("paper");
  for (const auto& [submit, field] : bad) {
    st = client_->Call(submit, &reply, 2000ms);
    EXPECT_EQ(st.code(), mtc::StatusCode::kInvalidArgument) << field;
    EXPECT_NE(st.message().find(field), std::string::npos) << field << ": " << st.ToString();
  }
  mtc::v1::ListJobs list;
  mtc::v1::ListJobsReply jobs;
  ASSERT_TRUE(client_->Call(list, &jobs, 2000ms).ok());
  EXPECT_EQ(jobs.jobs_size(), 0);  // nothing stored for refused specs
}

TEST_F(ServerTest, TwoQueuedJobsRunOneAfterAnother) {
  std::string a = Submit(EvalJob(2));
  std::string b = Submit(EvalJob(2));
  AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");
  auto sa = WaitDone(a);
  auto sb = WaitDone(b);
  ASSERT_EQ(sa.state(), mtc::v1::JOB_STATE_SUCCEEDED);
  ASSERT_EQ(sb.state(), mtc::v1::JOB_STATE_SUCCEEDED);
  EXPECT_GE(sb.started_unix_ms(), sa.finished_unix_ms());
}

TEST_F(ServerTest, CancelMidRun) {
  AddMember(mtc::v1::MEMBER_ROLE_LEARNER, "l1");
  auto* w = AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");
  mtc::v1::SubmitJob s;
  s.mutable_train()->set_max_updates(1000000);
  std::string id = Submit(s);
  // Cancel once the learner made progress and the worker is training (under
  // load the worker can get its assignment well after the first updates).
  auto deadline = std::chrono::steady_clock::now() + 10s;
  while ((Get(id).progress() == 0 || w->trainings_started == 0) &&
         std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(20ms);
  }
  ASSERT_EQ(w->trainings_started, 1);
  EXPECT_EQ(Get(id).state(), mtc::v1::JOB_STATE_RUNNING);
  mtc::v1::CancelJob c;
  c.set_job_id(id);
  mtc::v1::JobStatus cs;
  ASSERT_TRUE(client_->Call(c, &cs, 2000ms).ok());
  EXPECT_EQ(cs.state(), mtc::v1::JOB_STATE_CANCELLED);
  // The worker's training loop notices the withdrawn assignment and stops.
  deadline = std::chrono::steady_clock::now() + 5s;
  while (w->tasks_run == 0 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(20ms);
  }
  EXPECT_EQ(w->tasks_run, 1);
  // Cancelling again is harmless; the state stays cancelled.
  ASSERT_TRUE(client_->Call(c, &cs, 2000ms).ok());
  EXPECT_EQ(cs.state(), mtc::v1::JOB_STATE_CANCELLED);
}

TEST_F(ServerTest, TrainJobCompletesWithPolicyArtifact) {
  AddMember(mtc::v1::MEMBER_ROLE_LEARNER, "l1");
  AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");
  AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w2");
  mtc::v1::SubmitJob s;
  s.mutable_train()->set_max_updates(40);
  s.mutable_train()->add_penetrations(1.0);
  std::string id = Submit(s);
  auto st = WaitDone(id);
  ASSERT_EQ(st.state(), mtc::v1::JOB_STATE_SUCCEEDED) << st.reason();
  mtc::v1::DownloadArtifact d;
  d.set_job_id(id);
  d.set_name("policy");
  mtc::v1::DownloadArtifactReply dr;
  ASSERT_TRUE(client_->Call(d, &dr, 2000ms).ok());
  mtc::v1::PolicyWeights w;
  ASSERT_TRUE(w.ParseFromString(dr.data()));
  EXPECT_EQ(w.version(), 40u);
  // Progress events were recorded for watch.
  mtc::v1::WatchJob q;
  q.set_job_id(id);
  mtc::v1::WatchJobReply wr;
  ASSERT_TRUE(client_->Call(q, &wr, 2000ms).ok());
  bool saw_updates = false;
  for (const auto& e : wr.events()) saw_updates |= e.updates() > 0;
  EXPECT_TRUE(saw_updates);
}

// A learner that ends its training without the final policy on the server
// (its upload refused: the real learner then fails its assignment; one that
// releases as done all the same) does not make the job succeed: it fails,
// naming the missing artifact.
TEST_F(ServerTest, TrainJobWithoutItsFinalPolicyFailsNamingIt) {
  FakeMember* l = AddMember(mtc::v1::MEMBER_ROLE_LEARNER, "l1");
  l->writes_policy = false;
  AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");
  mtc::v1::SubmitJob s;
  s.mutable_train()->set_max_updates(20);
  s.mutable_train()->add_penetrations(1.0);
  auto st = WaitDone(Submit(s));
  ASSERT_EQ(st.state(), mtc::v1::JOB_STATE_FAILED) << st.reason();
  EXPECT_NE(st.reason().find("final policy (artifact policy.pb) is not stored"), std::string::npos)
      << st.reason();
}

// Rows of metrics.csv the server cannot write are counted per job: in the
// job's status (`mtc status`) and in its events, not silenced after the
// first; the next job starts from zero.
TEST_F(ServerTest, MetricsRowsNotWrittenAreCountedPerJob) {
  FakeMember* l = AddMember(mtc::v1::MEMBER_ROLE_LEARNER, "l1");
  l->blocks_metrics = true;
  AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");
  mtc::v1::SubmitJob s;
  s.mutable_train()->set_max_updates(40);  // a learner report every 5 updates
  s.mutable_train()->add_penetrations(1.0);
  const std::string id = Submit(s);
  auto st = WaitDone(id);
  ASSERT_EQ(st.state(), mtc::v1::JOB_STATE_SUCCEEDED) << st.reason();
  EXPECT_GE(st.metrics_rows_dropped(), 5u) << st.DebugString();
  mtc::v1::WatchJob q;
  q.set_job_id(id);
  mtc::v1::WatchJobReply wr;
  ASSERT_TRUE(client_->Call(q, &wr, 2000ms).ok());
  bool first = false, final_count = false;
  for (const auto& e : wr.events()) {
    first |= e.message().rfind("metrics.csv: 1 row not written (", 0) == 0;
    final_count |= e.message().find("(metrics.csv: " + std::to_string(st.metrics_rows_dropped()) +
                                    " rows not written)") != std::string::npos;
  }
  EXPECT_TRUE(first) << "no event for the first row not written";
  EXPECT_TRUE(final_count) << "the job's last event does not give the count";
  // The next job of the same server counts its own rows.
  l->blocks_metrics = false;
  auto next = WaitDone(Submit(s));
  ASSERT_EQ(next.state(), mtc::v1::JOB_STATE_SUCCEEDED) << next.reason();
  EXPECT_EQ(next.metrics_rows_dropped(), 0u);
}

// Periodic evaluation with a single worker: it is borrowed from training for
// each evaluation episode and given back. TL runs once on the same scenarios;
// the "best" artifact is the evaluated snapshot with the highest throughput
// among those with collisions per 1000 at most TL's, and job:<id>:best resolves.
TEST_F(ServerTest, PeriodicEvaluationKeepsTheBestSnapshot) {
  AddMember(mtc::v1::MEMBER_ROLE_LEARNER, "l1");
  FakeMember* w = AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");
  mtc::v1::SubmitJob s;
  auto* t = s.mutable_train();
  t->set_max_updates(200);  // ~2 s at the fake learner's 10 ms per update
  t->add_penetrations(1.0);
  t->set_eval_every_updates(25);
  t->mutable_scenarios()->set_split("train");
  t->mutable_eval_scenarios()->set_split("test");  // i1-1000 and r1-1000
  t->set_episode_steps(10);
  std::string id = Submit(s);
  auto st = WaitDone(id);
  ASSERT_EQ(st.state(), mtc::v1::JOB_STATE_SUCCEEDED) << st.reason();

  mtc::v1::GetResults q;
  q.set_job_id(id);
  mtc::v1::GetResultsReply r;
  ASSERT_TRUE(client_->Call(q, &r, 2000ms).ok());
  std::map<std::string, double> thr;  // method -> all-subset throughput
  std::map<std::string, double> coll;
  double tl_coll = -1;
  for (const auto& row : r.report().rows()) {
    if (row.subset() != "all") continue;
    EXPECT_EQ(row.episodes(), 2u) << row.method();  // both test scenarios
    if (row.method() == "tl@periodic") {
      tl_coll = row.collisions_per_1000();
      continue;
    }
    EXPECT_EQ(row.method().rfind("policy@", 0), 0u) << row.method();
    thr[row.method()] = row.throughput_rate_e3();
    coll[row.method()] = row.collisions_per_1000();
  }
  EXPECT_DOUBLE_EQ(tl_coll, 2.0) << "TL ran once on the periodic scenarios";
  ASSERT_GE(thr.size(), 2u) << "expected at least two periodic evaluations";
  // Rows are ordered by the number of updates.
  uint64_t prev = 0;
  for (const auto& row : r.report().rows()) {
    if (row.method() == "tl@periodic") continue;
    uint64_t u = std::stoull(row.method().substr(7));
    EXPECT_GE(u, prev);
    prev = u;
  }
  std::string best_method, fastest;
  for (const auto& [m, v] : thr) {
    if (fastest.empty() || v > thr[fastest]) fastest = m;
    if (coll[m] > tl_coll) continue;
    if (best_method.empty() || v > thr[best_method]) best_method = m;
  }
  ASSERT_FALSE(best_method.empty()) << "no snapshot as safe as TL: the fake's versions >= 75 are";
  if (coll[fastest] > tl_coll) {
    EXPECT_NE(best_method, fastest) << "it collides more than TL";
  }
  mtc::v1::DownloadArtifact d;
  d.set_job_id(id);
  d.set_name("best");
  mtc::v1::DownloadArtifactReply dr;
  ASSERT_TRUE(client_->Call(d, &dr, 2000ms).ok());
  mtc::v1::PolicyWeights best;
  ASSERT_TRUE(best.ParseFromString(dr.data()));
  EXPECT_EQ("policy@" + std::to_string(best.version()), best_method);
  // The worker went back to training after each evaluation episode.
  EXPECT_GT(w->tasks_run.load(), 2);

  // job:<id>:best is a valid eval method; an unknown suffix is refused.
  auto eval = EvalJob(1, {"job:" + id + ":best"});
  EXPECT_FALSE(Submit(eval).empty());
  mtc::v1::SubmitJob bad = EvalJob(1, {"job:" + id + ":worst"});
  mtc::v1::SubmitJobReply reply;
  auto call = client_->Call(bad, &reply, 2000ms);
  ASSERT_FALSE(call.ok());
  EXPECT_NE(call.message().find("worst"), std::string::npos) << call.message();
}

// Without periodic evaluation there is no best policy to evaluate.
TEST_F(ServerTest, BestPolicyNeedsPeriodicEvaluation) {
  AddMember(mtc::v1::MEMBER_ROLE_LEARNER, "l1");
  AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");
  mtc::v1::SubmitJob s;
  s.mutable_train()->set_max_updates(10);
  std::string id = Submit(s);
  ASSERT_EQ(WaitDone(id).state(), mtc::v1::JOB_STATE_SUCCEEDED);
  mtc::v1::SubmitJobReply reply;
  auto call = client_->Call(EvalJob(1, {"job:" + id + ":best"}), &reply, 2000ms);
  ASSERT_FALSE(call.ok());
  EXPECT_NE(call.message().find("no best policy"), std::string::npos) << call.message();
  mtc::v1::GetResults q;
  q.set_job_id(id);
  mtc::v1::GetResultsReply r;
  auto res = client_->Call(q, &r, 2000ms);
  ASSERT_FALSE(res.ok());
  EXPECT_NE(res.message().find("eval_every_updates"), std::string::npos) << res.message();
}

TEST_F(ServerTest, EnvStepBudgetEndsTraining) {
  AddMember(mtc::v1::MEMBER_ROLE_LEARNER, "l1");
  AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");
  mtc::v1::SubmitJob s;
  s.mutable_train()->set_max_env_steps(1000);  // the fake worker does 100 per 20 ms
  auto st = WaitDone(Submit(s));
  EXPECT_EQ(st.state(), mtc::v1::JOB_STATE_SUCCEEDED) << st.reason();
}

TEST_F(ServerTest, DeadWorkerWorkIsReassigned) {
  std::atomic<bool> hang{true};
  auto* dying = AddMember(mtc::v1::MEMBER_ROLE_WORKER, "dying", &hang);
  std::string id = Submit(EvalJob(1));
  // Let the dying worker take a task, then kill its heartbeats.
  std::this_thread::sleep_for(300ms);
  dying->stop = true;
  auto* healthy = AddMember(mtc::v1::MEMBER_ROLE_WORKER, "healthy");
  auto st = WaitDone(id);
  EXPECT_EQ(st.state(), mtc::v1::JOB_STATE_SUCCEEDED) << st.reason();
  EXPECT_EQ(healthy->tasks_run, 4);  // 2 methods x 2 scenarios x 1 repeat
  EXPECT_EQ(server_->live_members(), 1u);
  // The hung thread never returns; detach it so the fixture can end.
  dying->thread.detach();
  hang = true;
}

TEST_F(ServerTest, RestartMidQueueLosesNoJob) {
  std::string a = Submit(EvalJob(1));
  std::string b = Submit(EvalJob(1));
  AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");
  auto sa = WaitDone(a);
  ASSERT_EQ(sa.state(), mtc::v1::JOB_STATE_SUCCEEDED);
  members_.clear();
  StopServer();  // job b may be queued or running
  StartServer();
  AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w2");
  auto sb = WaitDone(b);
  EXPECT_EQ(sb.state(), mtc::v1::JOB_STATE_SUCCEEDED) << sb.reason();
  EXPECT_EQ(Get(a).state(), mtc::v1::JOB_STATE_SUCCEEDED);
  mtc::v1::GetResults q;
  q.set_job_id(b);
  mtc::v1::GetResultsReply r;
  ASSERT_TRUE(client_->Call(q, &r, 2000ms).ok());
  EXPECT_EQ(r.report().episodes_size(), 4);
}

TEST_F(ServerTest, UnknownRequestsGetErrors) {
  mtc::v1::Heartbeat hb;  // a cluster message on the client API
  mtc::v1::Ack ack;
  auto st = client_->Call(hb, &ack, 2000ms);
  EXPECT_NE(st.message().find("does not serve"), std::string::npos) << st.ToString();
  mtc::v1::GetJob q;
  q.set_job_id("job-404");
  mtc::v1::JobStatus js;
  st = client_->Call(q, &js, 2000ms);
  EXPECT_EQ(st.code(), mtc::StatusCode::kNotFound);
  EXPECT_NE(st.message().find("job-404"), std::string::npos);
}

}  // namespace

// Fine-tuning (TrainSpec.init_from): the new job's learner resumes from a
// copy of the earlier job's newest checkpoint in the new job's own
// directory; the earlier job's files are left as they were.
class FineTuneTest : public ServerTest {
 protected:
  // A checkpoint as the real learner writes it (CRC-32 with checksum 0).
  static std::string Checkpoint(uint64_t updates, uint32_t obs_dim = 60) {
    mtc::v1::Checkpoint cp;
    cp.mutable_config()->set_obs_dim(obs_dim);
    cp.mutable_config()->set_act_dim(1);
    cp.mutable_config()->add_hidden(256);
    cp.mutable_config()->add_hidden(256);
    cp.mutable_config()->set_batch_size(256);
    cp.set_updates(updates);
    cp.add_actor(0.5f);
    cp.set_checksum(0);
    std::string bytes = cp.SerializeAsString();
    cp.set_checksum(mtc::Crc32(bytes.data(), bytes.size()));
    return cp.SerializeAsString();
  }
  // A finished train job of the fake learner, with `ckpt` as its checkpoint.
  std::string FinishedTrainJob(const std::string& ckpt) {
    mtc::v1::SubmitJob s;
    s.mutable_train()->set_max_updates(10);
    s.mutable_train()->add_penetrations(1.0);
    std::string id = Submit(s);
    EXPECT_EQ(WaitDone(id).state(), mtc::v1::JOB_STATE_SUCCEEDED);
    const fs::path file = root_ / "home" / "artifacts" / id / "checkpoints" / "ckpt-000000000777.pb";
    EXPECT_TRUE(mtc::WriteFileAtomic(file.string(), ckpt).ok());
    return id;
  }
  static mtc::v1::SubmitJob FineTune(const std::string& from) {
    mtc::v1::SubmitJob s;
    s.mutable_train()->set_max_updates(10);
    s.mutable_train()->add_penetrations(1.0);
    s.mutable_train()->set_init_from(from);
    return s;
  }
  std::string EventsText(const std::string& id) {
    mtc::v1::WatchJob q;
    q.set_job_id(id);
    mtc::v1::WatchJobReply wr;
    EXPECT_TRUE(client_->Call(q, &wr, 2000ms).ok());
    std::string out;
    for (const auto& e : wr.events()) out += e.message() + "\n";
    return out;
  }
};

TEST_F(FineTuneTest, StartsFromTheEarlierJobsNewestCheckpoint) {
  AddMember(mtc::v1::MEMBER_ROLE_LEARNER, "l1");
  AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");
  const std::string ckpt = Checkpoint(777);
  const std::string first = FinishedTrainJob(ckpt);
  std::string id = Submit(FineTune("job:" + first));
  ASSERT_FALSE(id.empty());
  auto st = WaitDone(id);
  ASSERT_EQ(st.state(), mtc::v1::JOB_STATE_SUCCEEDED) << st.reason();
  const fs::path copy = root_ / "home" / "artifacts" / id / "checkpoints" / "ckpt-000000000777.pb";
  auto data = mtc::ReadFile(copy.string());
  ASSERT_TRUE(data.ok()) << data.status().ToString();
  EXPECT_EQ(*data, ckpt);
  const std::string events = EventsText(id);
  EXPECT_NE(events.find("fine-tune: starts from job:" + first + " at update 777"), std::string::npos)
      << events;
  EXPECT_NE(events.find("(resuming from " + copy.string() + ")"), std::string::npos) << events;
  // The earlier job's checkpoint is untouched.
  auto original = mtc::ReadFile(
      (root_ / "home" / "artifacts" / first / "checkpoints" / "ckpt-000000000777.pb").string());
  ASSERT_TRUE(original.ok());
  EXPECT_EQ(*original, ckpt);
}

TEST_F(FineTuneTest, IncompatibleOrMissingSourcesAreRefusedNamingTheFields) {
  AddMember(mtc::v1::MEMBER_ROLE_LEARNER, "l1");
  AddMember(mtc::v1::MEMBER_ROLE_WORKER, "w1");
  const std::string first = FinishedTrainJob(Checkpoint(777));
  auto eval = EvalJob(1);
  const std::string eval_id = Submit(eval);
  WaitDone(eval_id);
  std::vector<std::pair<mtc::v1::SubmitJob, std::vector<std::string>>> bad;
  bad.push_back({FineTune("job:nope"), {"init_from job:nope", "no job 'nope'"}});
  bad.push_back({FineTune("/etc/passwd"), {"init_from '/etc/passwd'", "job:<id>"}});
  bad.push_back({FineTune("job:" + eval_id), {"is an evaluation"}});
  bad.push_back({FineTune("job:" + first), {"init_from job:" + first, "88", "env.observation 'conflict'"}});
  bad.back().first.mutable_train()->mutable_env()->set_observation("conflict");
  bad.push_back({FineTune("job:" + first), {"sac.batch_size 128", "256"}});
  bad.back().first.mutable_train()->mutable_sac()->set_batch_size(128);
  bad.push_back({FineTune("job:" + first), {"sac.hidden [64,64]", "[256,256]"}});
  bad.back().first.mutable_train()->mutable_sac()->add_hidden(64);
  bad.back().first.mutable_train()->mutable_sac()->add_hidden(64);
  for (const auto& [spec, want] : bad) {
    mtc::v1::SubmitJobReply reply;
    auto st = client_->Call(spec, &reply, 2000ms);
    EXPECT_FALSE(st.ok()) << spec.train().init_from();
    for (const auto& w : want) EXPECT_NE(st.message().find(w), std::string::npos) << st.ToString();
  }
  // Equal settings are accepted.
  auto same = FineTune("job:" + first);
  same.mutable_train()->mutable_sac()->set_batch_size(256);
  same.mutable_train()->mutable_sac()->add_hidden(256);
  same.mutable_train()->mutable_sac()->add_hidden(256);
  mtc::v1::SubmitJobReply reply;
  auto ok = client_->Call(same, &reply, 2000ms);
  EXPECT_TRUE(ok.ok()) << ok.ToString();
  WaitDone(reply.job_id());
  // A corrupt checkpoint is refused; the file is left as it is.
  const fs::path file =
      root_ / "home" / "artifacts" / first / "checkpoints" / "ckpt-000000000777.pb";
  mtc::v1::Checkpoint altered;
  ASSERT_TRUE(altered.ParseFromString(Checkpoint(777)));
  altered.set_updates(778);  // content changed, checksum kept: a corrupt file
  const std::string broken = altered.SerializeAsString();
  ASSERT_TRUE(mtc::WriteFileAtomic(file.string(), broken).ok());
  auto st = client_->Call(FineTune("job:" + first), &reply, 2000ms);
  EXPECT_EQ(st.code(), mtc::StatusCode::kDataLoss) << st.ToString();
  EXPECT_NE(st.message().find("checksum"), std::string::npos) << st.ToString();
  EXPECT_EQ(*mtc::ReadFile(file.string()), broken);
}
