// `mtc-learner serve` end to end: the real executable joins a stand-in for
// mtc-server's cluster API (a RouterServer speaking the cluster protocol on
// loopback), gets a LearnWork, reports LearnerReady, trains on transitions
// pushed over TCP until its update budget, writes policy and checkpoints into
// its own home and uploads them (UploadArtifact, chunks checked against their
// sha256 here) to the stand-in, which keeps them in the artifact directory,
// and releases the assignment.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>

#include <filesystem>
#include <map>
#include <fstream>
#include <thread>

#include "common/file_util.h"
#include "common/sha256.h"
#include "common/transport.h"
#include "learner/trainer.h"
#include "mtc/v1/cluster.pb.h"
#include "nn/policy.h"

extern char** environ;

namespace mtc::learner {
namespace {

namespace fs = std::filesystem;
using std::chrono::milliseconds;

mtc::v1::TransitionBatch Transitions(int n) {
  mtc::v1::TransitionBatch b;
  b.set_worker_id("w1");
  b.set_policy_version(1);
  b.set_obs_dim(4);
  b.set_act_dim(1);
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < 4; ++k) {
      b.add_obs(0.1f * static_cast<float>(k + i % 7));
      b.add_next_obs(0.1f * static_cast<float>(k - i % 5));
    }
    b.add_action(static_cast<float>(i % 21 - 10));
    b.add_reward(static_cast<float>(i % 3) - 1.0f);
    b.add_done(false);
  }
  return b;
}

// What the stand-in saw of one `mtc-learner serve` run.
struct ServeRun {
  bool registered = false, released = false, failed = true;
  std::string reason;
  mtc::v1::LearnerEndpoints endpoints;
  mtc::v1::LearnerProgress last_progress;
  int progress_reports = 0;
  int uploaded = 0;
  int policy_chunks = 0;  // chunks of policy.pb received (refused ones included)
  int wstatus = 0;
};

// Runs the learner against the stand-in; it refuses the first
// `refuse_policy` chunks of policy.pb (-1: every one), as a server whose
// disk or link fails would.
void Serve(const fs::path& artifacts, const fs::path& home, int refuse_policy, ServeRun* out) {
  const std::string exe = MTC_LEARNER_EXE;  // set by tests/learner/CMakeLists.txt
  ASSERT_TRUE(fs::exists(exe)) << exe;
  zmq::context_t ctx(1);
  transport::RouterServer cluster(ctx, "tcp://127.0.0.1:*", "fake-server");
  ASSERT_TRUE(cluster.status().ok());

  mtc::v1::Assignment assignment;
  assignment.set_job_id("job-1");
  assignment.set_assignment_id("a-1");
  auto* learn = assignment.mutable_learn();
  learn->set_artifact_dir(artifacts.string());
  auto* spec = learn->mutable_spec();
  spec->set_max_updates(40);
  spec->set_checkpoint_every(20);
  auto* sac = spec->mutable_sac();
  sac->set_obs_dim(4);
  sac->set_act_dim(1);
  sac->add_hidden(32);
  sac->add_hidden(32);
  sac->set_batch_size(32);
  sac->set_min_replay(64);
  sac->set_samples_per_insert(-1);
  sac->set_publish_every(5);

  std::vector<std::string> args = {exe,           "serve",        "--server",  cluster.endpoint(),
                                   "--member-id", "test-learner", "--log=warn",
                                   "--home",      home.string()};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = 0;
  ASSERT_EQ(posix_spawn(&pid, exe.c_str(), nullptr, nullptr, argv.data(), environ), 0);

  bool& registered = out->registered;
  bool& released = out->released;
  bool& failed = out->failed;
  std::string& reason = out->reason;
  mtc::v1::LearnerEndpoints& endpoints = out->endpoints;
  mtc::v1::LearnerProgress& last_progress = out->last_progress;
  int& progress_reports = out->progress_reports;
  std::map<std::string, std::string> uploading;  // name -> bytes so far
  int& uploaded = out->uploaded;
  std::optional<transport::Pusher> push;
  auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while (!released && std::chrono::steady_clock::now() < deadline) {
    auto req = cluster.Receive(milliseconds(20));
    if (push) push->Send(Transitions(50));  // keep the learner fed once it is ready
    if (!req) continue;
    const std::string& type = req->envelope.payload_type();
    if (type == "mtc.v1.Register") {
      mtc::v1::Register r;
      ASSERT_TRUE(transport::Unpack(req->envelope, &r).ok());
      EXPECT_EQ(r.role(), mtc::v1::MEMBER_ROLE_LEARNER);
      EXPECT_EQ(r.member_id(), "test-learner");
      mtc::v1::RegisterReply reply;
      reply.set_heartbeat_interval_ms(100);
      reply.set_liveness(5);
      cluster.Reply(*req, reply);
      registered = true;
    } else if (type == "mtc.v1.Heartbeat") {
      mtc::v1::HeartbeatReply reply;
      *reply.mutable_assignment() = assignment;
      cluster.Reply(*req, reply);
    } else if (type == "mtc.v1.LearnerReady") {
      mtc::v1::LearnerReady r;
      ASSERT_TRUE(transport::Unpack(req->envelope, &r).ok());
      EXPECT_EQ(r.job_id(), "job-1");
      endpoints = r.endpoints();
      cluster.Reply(*req, mtc::v1::Ack());
      push.emplace(ctx, endpoints.transitions(), false, transport::OverflowPolicy::kDropAndCount);
    } else if (type == "mtc.v1.LearnerProgress") {
      ASSERT_TRUE(transport::Unpack(req->envelope, &last_progress).ok());
      ++progress_reports;
      cluster.Reply(*req, mtc::v1::Ack());
    } else if (type == "mtc.v1.UploadArtifact") {
      mtc::v1::UploadArtifact u;
      ASSERT_TRUE(transport::Unpack(req->envelope, &u).ok());
      EXPECT_EQ(u.job_id(), "job-1");
      EXPECT_EQ(u.assignment_id(), "a-1");
      std::string& bytes = uploading[u.name()];
      if (u.probe()) {
        mtc::v1::UploadReply held;
        held.set_received(bytes.size());
        cluster.Reply(*req, held);
        continue;
      }
      if (u.name() == "policy.pb" && (refuse_policy < 0 || out->policy_chunks++ < refuse_policy)) {
        if (refuse_policy < 0) ++out->policy_chunks;
        cluster.ReplyError(*req, mtc::v1::ERROR_CODE_UNAVAILABLE, "policy.pb refused by the test");
        continue;
      }
      if (u.offset() == 0) bytes.clear();
      ASSERT_EQ(u.offset(), bytes.size()) << u.name();
      bytes += u.data();
      mtc::v1::UploadReply reply;
      reply.set_received(bytes.size());
      if (bytes.size() == u.total_size()) {
        ASSERT_EQ(Sha256Hex(bytes), u.sha256()) << u.name();
        ASSERT_TRUE(WriteFileAtomic((artifacts / u.name()).string(), bytes).ok());
        reply.set_complete(true);
        ++uploaded;
      }
      cluster.Reply(*req, reply);
    } else if (type == "mtc.v1.Release") {
      mtc::v1::Release r;
      ASSERT_TRUE(transport::Unpack(req->envelope, &r).ok());
      EXPECT_EQ(r.assignment_id(), "a-1");
      failed = r.failed();
      reason = r.reason();
      released = true;
      cluster.Reply(*req, mtc::v1::Ack());
    } else {
      cluster.ReplyError(*req, mtc::v1::ERROR_CODE_UNKNOWN_TYPE, type);
    }
  }
  kill(pid, SIGTERM);
  waitpid(pid, &out->wstatus, 0);
}

TEST(LearnerServeTest, RunsALearnWorkFromTheClusterApi) {
  const fs::path artifacts =
      fs::temp_directory_path() / ("mtc_serve_test_" + std::to_string(::getpid()));
  fs::remove_all(artifacts);
  const fs::path home = artifacts.string() + "-home";
  fs::remove_all(home);
  ServeRun run;
  // The policy's one chunk refused twice: retried, kept the third time.
  ASSERT_NO_FATAL_FAILURE(Serve(artifacts, home, 2, &run));
  const auto& [registered, released, failed, reason, endpoints, last_progress, progress_reports,
               uploaded, policy_chunks, wstatus] = run;
  EXPECT_EQ(policy_chunks, 3);
  ASSERT_TRUE(registered);
  ASSERT_TRUE(released) << "no Release within 30 s";
  EXPECT_FALSE(failed) << reason;
  EXPECT_EQ(endpoints.transitions().rfind("tcp://127.0.0.1:", 0), 0u);
  ASSERT_GE(progress_reports, 1);
  EXPECT_EQ(last_progress.metrics().updates(), 40u);
  // Named as the server keeps them, not by the learner's own paths.
  EXPECT_EQ(last_progress.policy_path(), "policy.pb");
  EXPECT_EQ(last_progress.checkpoint_path().rfind("checkpoints/ckpt-", 0), 0u)
      << last_progress.checkpoint_path();
  EXPECT_GE(uploaded, 3);  // the first checkpoint, at least one more, the policy
  EXPECT_TRUE(fs::exists(home / "jobs" / "job-1" / "policy.pb"));
  auto policy = nn::LoadPolicyFile((artifacts / "policy.pb").string());
  ASSERT_TRUE(policy.ok()) << policy.status().ToString();
  EXPECT_EQ(policy->updates(), 40u);
  EXPECT_EQ(policy->job_id(), "job-1");
  auto cp = LoadLatestCheckpoint((artifacts / "checkpoints").string());
  ASSERT_TRUE(cp.ok()) << cp.status().ToString();
  EXPECT_EQ(cp->updates(), 40u);
  EXPECT_TRUE(WIFEXITED(wstatus) && WEXITSTATUS(wstatus) == 0) << "exit status " << wstatus;
  fs::remove_all(artifacts);
  fs::remove_all(home);
}

// A server that never takes the final policy: the learner does not report
// success; it releases its assignment as failed, naming the artifact.
TEST(LearnerServeTest, AFinalPolicyTheServerNeverTakesFailsTheAssignment) {
  const fs::path artifacts =
      fs::temp_directory_path() / ("mtc_serve_refused_" + std::to_string(::getpid()));
  fs::remove_all(artifacts);
  const fs::path home = artifacts.string() + "-home";
  fs::remove_all(home);
  ServeRun run;
  ASSERT_NO_FATAL_FAILURE(Serve(artifacts, home, -1, &run));
  ASSERT_TRUE(run.released) << "no Release within 30 s";
  EXPECT_TRUE(run.failed) << "released as done without its final policy";
  EXPECT_NE(run.reason.find("final policy (artifact policy.pb)"), std::string::npos) << run.reason;
  EXPECT_NE(run.reason.find("policy.pb refused by the test"), std::string::npos) << run.reason;
  EXPECT_GE(run.policy_chunks, 2) << "not retried";
  EXPECT_FALSE(fs::exists(artifacts / "policy.pb"));
  fs::remove_all(artifacts);
  fs::remove_all(home);
}

// The standalone CLI: endpoints JSON on stdout and in --endpoints-file,
// initial weights served at once, SIGTERM -> checkpoint + policy, exit 0.
TEST(LearnerCliTest, StandaloneServesWeightsAndWritesEverythingOnSigterm) {
  const std::string exe = MTC_LEARNER_EXE;
  const fs::path dir = fs::temp_directory_path() / ("mtc_cli_test_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string ep_file = (dir / "endpoints.json").string();
  std::vector<std::string> args = {exe,
                                   "--bind-host",
                                   "127.0.0.1",
                                   "--endpoints-file",
                                   ep_file,
                                   "--checkpoint-dir",
                                   (dir / "ckpt").string(),
                                   "--policy-out",
                                   (dir / "policy.pb").string(),
                                   "--hidden",
                                   "16,16",
                                   "--obs-dim",
                                   "4",
                                   "--log=warn"};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, (dir / "stdout.txt").c_str(), O_WRONLY | O_CREAT, 0644);
  pid_t pid = 0;
  ASSERT_EQ(posix_spawn(&pid, exe.c_str(), &fa, nullptr, argv.data(), environ), 0);
  posix_spawn_file_actions_destroy(&fa);

  std::string json;
  for (int i = 0; i < 200 && json.empty(); ++i) {
    std::this_thread::sleep_for(milliseconds(25));
    std::ifstream in(ep_file);
    std::getline(in, json);
  }
  ASSERT_FALSE(json.empty()) << "no endpoints file";
  const auto pos = json.find("\"weights_snapshot\":\"");
  ASSERT_NE(pos, std::string::npos) << json;
  const auto start = pos + std::string("\"weights_snapshot\":\"").size();
  const std::string snapshot = json.substr(start, json.find('"', start) - start);
  zmq::context_t ctx(1);
  transport::RequestClient client(ctx, snapshot, "cli-test");
  mtc::v1::PolicyWeights w;
  Status st = client.Call(mtc::v1::WeightsRequest(), &w, milliseconds(5000));
  ASSERT_TRUE(st.ok()) << st.ToString();
  EXPECT_EQ(w.version(), 1u);
  EXPECT_EQ(w.obs_dim(), 4u);

  kill(pid, SIGTERM);
  int wstatus = 0;
  waitpid(pid, &wstatus, 0);
  EXPECT_TRUE(WIFEXITED(wstatus) && WEXITSTATUS(wstatus) == 0) << "exit status " << wstatus;
  std::ifstream out(dir / "stdout.txt");
  std::string printed;
  std::getline(out, printed);
  EXPECT_EQ(printed, json);
  EXPECT_TRUE(nn::LoadPolicyFile((dir / "policy.pb").string()).ok());
  EXPECT_TRUE(LoadLatestCheckpoint((dir / "ckpt").string()).ok());
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mtc::learner
