// Authentication with CURVE forced on, over real sockets on
// tcp://127.0.0.1:*: a real Server (SQLite store) and real clients and
// MemberAgents in-process; a real LearnerService's data sockets; and the real
// executables (mtc-server, mtc keygen, mtc) as processes. A peer without an
// allowed key can neither read nor change anything, and is told why.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <thread>

#include "common/file_util.h"
#include "cluster/member_agent.h"
#include "common/security.h"
#include "common/transport.h"
#include "learner/learner_service.h"
#include "mtc/v1/jobs.pb.h"
#include "server/server.h"

namespace {

namespace fs = std::filesystem;
using mtc::transport::AllowList;
using mtc::transport::CurveKeyPair;
using mtc::transport::SocketSecurity;
using namespace std::chrono_literals;

CurveKeyPair Keys() { return *mtc::transport::GenerateCurveKeyPair(); }

fs::path TempRoot(const std::string& what) {
  fs::path root =
      fs::temp_directory_path() / ("mtc-auth-" + std::to_string(getpid()) + "-" + what + "-" +
                                   ::testing::UnitTest::GetInstance()->current_test_info()->name());
  fs::remove_all(root);
  fs::create_directories(root);
  return root;
}

// One scenario the resolver knows, so that eval jobs can be submitted: a
// directory with a network and a route file (the server hashes them for the
// assignment; these members never read them).
mtc::server::ScenarioResolver OneScenario() {
  const fs::path dir = TempRoot("scenario") / "i1-1000";
  fs::create_directories(dir);
  std::ofstream(dir / "i1.net.xml") << "<net/>\n";
  std::ofstream(dir / "i1.rou.xml") << "<routes/>\n";
  return [dir](const mtc::v1::ScenarioSelector&)
             -> mtc::StatusOr<std::vector<mtc::server::ResolvedScenario>> {
    return std::vector<mtc::server::ResolvedScenario>{
        {"i1-1000", dir.string(), mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION}};
  };
}

mtc::v1::SubmitJob EvalJob() {
  mtc::v1::SubmitJob s;
  s.mutable_eval()->add_methods("notl");
  s.mutable_eval()->add_penetrations(1.0);
  s.mutable_eval()->set_repeats(1);
  s.mutable_eval()->set_horizon_steps(10);
  return s;
}

class AuthServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(mtc::transport::CurveAvailable());
    root_ = TempRoot("server");
    server_keys_ = Keys();
    client_keys_ = Keys();
    member_keys_ = Keys();
    mtc::server::ServerOptions opt;
    opt.home = (root_ / "home").string();
    opt.client_endpoint = "tcp://127.0.0.1:*";
    opt.cluster_endpoint = "tcp://127.0.0.1:*";
    opt.heartbeat_interval = 50ms;
    opt.liveness = 4;
    opt.curve.keys = server_keys_;
    opt.allowed_clients = {{client_keys_.public_key, "alice"}};
    opt.allowed_members = {{member_keys_.public_key, "w1"}};
    server_ = std::make_unique<mtc::server::Server>(opt, OneScenario());
    auto st = server_->Init();
    ASSERT_TRUE(st.ok()) << st.ToString();
    server_thread_ = std::thread([this] { server_->Run(&stop_); });
  }
  void TearDown() override {
    stop_ = true;
    if (server_thread_.joinable()) server_thread_.join();
    server_.reset();
    fs::remove_all(root_);
  }
  SocketSecurity As(const CurveKeyPair& keys) const {
    SocketSecurity s;
    s.keys = keys;
    s.server_key = server_keys_.public_key;
    return s;
  }
  mtc::Status Call(const SocketSecurity& sec, const google::protobuf::Message& req,
                   google::protobuf::Message* reply, std::chrono::milliseconds timeout = 1500ms) {
    zmq::context_t ctx;
    mtc::transport::RequestClient client(ctx, server_->client_endpoint(), "test", sec);
    return client.Call(req, reply, timeout);
  }
  std::vector<mtc::v1::JobStatus> Jobs() {
    mtc::v1::ListJobs q;
    mtc::v1::ListJobsReply reply;
    auto st = Call(As(client_keys_), q, &reply);
    EXPECT_TRUE(st.ok()) << st.ToString();
    return {reply.jobs().begin(), reply.jobs().end()};
  }

  fs::path root_;
  CurveKeyPair server_keys_, client_keys_, member_keys_;
  std::unique_ptr<mtc::server::Server> server_;
  std::thread server_thread_;
  std::atomic<bool> stop_{false};
};

// The allowed client submits, reads and cancels; a stranger's key and a
// plain client can do none of it, and the store shows that nothing changed.
TEST_F(AuthServerTest, ClientWithoutAnAllowedKeyCanNeitherSubmitReadNorCancel) {
  mtc::v1::SubmitJobReply submitted;
  ASSERT_TRUE(Call(As(client_keys_), EvalJob(), &submitted).ok());
  const std::string job = submitted.job_id();
  ASSERT_FALSE(job.empty());

  for (const SocketSecurity& sec : {As(Keys()), SocketSecurity{}, As(member_keys_)}) {
    SCOPED_TRACE(sec.keys.empty() ? "plain client" : "key " + sec.keys.public_key);
    mtc::v1::SubmitJobReply r1;
    mtc::Status st = Call(sec, EvalJob(), &r1);
    ASSERT_FALSE(st.ok());
    EXPECT_EQ(st.code(), mtc::StatusCode::kUnavailable);
    EXPECT_NE(st.message().find(sec.keys.empty() ? "requires CURVE" : "not on its allow-list"),
              std::string::npos)
        << st.message();
    mtc::v1::GetJob get;
    get.set_job_id(job);
    mtc::v1::JobStatus r2;
    EXPECT_FALSE(Call(sec, get, &r2, 800ms).ok());
    EXPECT_TRUE(r2.job_id().empty());  // nothing was read
    mtc::v1::ListJobs list;
    mtc::v1::ListJobsReply r3;
    EXPECT_FALSE(Call(sec, list, &r3, 800ms).ok());
    EXPECT_EQ(r3.jobs_size(), 0);
    mtc::v1::CancelJob cancel;
    cancel.set_job_id(job);
    mtc::v1::JobStatus r4;
    EXPECT_FALSE(Call(sec, cancel, &r4, 800ms).ok());
  }
  // A member key is for the cluster API only (tried above as a client).
  auto jobs = Jobs();
  ASSERT_EQ(jobs.size(), 1u);                             // no job from the refused submissions
  EXPECT_EQ(jobs[0].state(), mtc::v1::JOB_STATE_QUEUED);  // not cancelled

  mtc::v1::CancelJob cancel;
  cancel.set_job_id(job);
  mtc::v1::JobStatus cancelled;
  ASSERT_TRUE(Call(As(client_keys_), cancel, &cancelled).ok());
  EXPECT_EQ(cancelled.state(), mtc::v1::JOB_STATE_CANCELLED);
}

// A member without an allowed key never registers and gets no work; the
// allowed one joins and runs the eval job to the end.
TEST_F(AuthServerTest, MemberWithoutAnAllowedKeyCannotJoin) {
  mtc::v1::SubmitJobReply submitted;
  ASSERT_TRUE(Call(As(client_keys_), EvalJob(), &submitted).ok());

  std::atomic<int> stranger_work{0}, member_work{0};
  auto run_member = [&](const SocketSecurity& sec, const std::string& id, std::atomic<int>* work,
                        std::atomic<bool>* stop) {
    zmq::context_t ctx;
    mtc::cluster::MemberOptions opt;
    opt.server = server_->cluster_endpoint();
    opt.member_id = id;
    opt.request_timeout = 500ms;
    opt.security = sec;
    mtc::cluster::MemberAgent agent(ctx, opt);
    (void)agent.Run(
        [&](const mtc::v1::Assignment& a, mtc::cluster::WorkContext& wc) -> mtc::Status {
          ++*work;
          for (const auto& t : a.eval().tasks()) {
            mtc::v1::EvalResult r;
            r.set_member_id(wc.member_id());
            r.set_job_id(a.job_id());
            r.set_task_key(t.task_key());
            r.mutable_metrics()->set_scenario_id(t.scenario_id());
            r.mutable_metrics()->set_method(t.method());
            r.mutable_metrics()->set_penetration(t.penetration());
            r.mutable_metrics()->set_seed(t.seed());
            MTC_RETURN_IF_ERROR(wc.Report(r));
          }
          return mtc::Status::Ok();
        },
        stop);
  };
  std::atomic<bool> stop_stranger{false}, stop_plain{false};
  std::thread stranger(run_member, As(Keys()), "stranger", &stranger_work, &stop_stranger);
  std::thread plain(run_member, SocketSecurity{}, "plain", &stranger_work, &stop_plain);
  // Also a client key is not a member key.
  std::atomic<bool> stop_client{false};
  std::thread client(run_member, As(client_keys_), "client-key", &stranger_work, &stop_client);
  std::this_thread::sleep_for(1500ms);
  EXPECT_EQ(server_->live_members(), 0u);
  EXPECT_EQ(stranger_work, 0);
  EXPECT_EQ(Jobs().at(0).state(), mtc::v1::JOB_STATE_QUEUED);

  std::atomic<bool> stop_member{false};
  std::thread member(run_member, As(member_keys_), "w1", &member_work, &stop_member);
  mtc::v1::JobStatus job;
  for (int i = 0; i < 200 && job.state() != mtc::v1::JOB_STATE_SUCCEEDED; ++i) {
    std::this_thread::sleep_for(50ms);
    job = Jobs().at(0);
  }
  EXPECT_EQ(job.state(), mtc::v1::JOB_STATE_SUCCEEDED) << job.DebugString();
  EXPECT_GE(member_work, 1);
  EXPECT_EQ(server_->live_members(), 1u);
  EXPECT_EQ(stranger_work, 0);
  for (auto* s : {&stop_stranger, &stop_plain, &stop_client, &stop_member}) *s = true;
  for (auto* t : {&stranger, &plain, &client, &member}) t->join();
}

// The learner's data sockets under CURVE: transitions from a worker without
// an allowed key never reach the replay, and it gets no weights; the
// endpoints advertise the learner's key.
TEST(AuthLearnerTest, WorkerWithoutAnAllowedKeyCannotPushOrFetchWeights) {
  zmq::context_t ctx;
  auto zap = mtc::transport::ZapHandler::Start(ctx);
  ASSERT_TRUE(zap.ok());
  const CurveKeyPair learner_keys = Keys(), worker_keys = Keys(), stranger_keys = Keys();
  (*zap)->Allow(mtc::transport::kMembersDomain, AllowList{{worker_keys.public_key, "w1"}});
  mtc::learner::LearnerServiceOptions opt;
  opt.config.add_hidden(8);
  opt.config.set_obs_dim(4);
  opt.config.set_act_dim(1);
  opt.config.set_batch_size(8);
  opt.config.set_min_replay(10000);  // ingest only
  opt.config.set_replay_capacity(10000);
  opt.config.set_samples_per_insert(-1);
  opt.metrics_every_s = 0;
  opt.member_id = "learner";
  opt.security.keys = learner_keys;
  auto svc = mtc::learner::LearnerService::Create(ctx, opt);
  ASSERT_TRUE(svc.ok()) << svc.status().ToString();
  ASSERT_TRUE((*svc)->Bind().ok());
  const auto& ep = (*svc)->endpoints();
  EXPECT_EQ(ep.curve_public_key(), learner_keys.public_key);

  auto batch_from = [](const std::string& worker) {
    mtc::v1::TransitionBatch b;
    b.set_worker_id(worker);
    b.set_obs_dim(4);
    b.set_act_dim(1);
    b.set_policy_version(1);
    for (int i = 0; i < 4; ++i) {
      b.add_obs(0.1f);
      b.add_next_obs(0.2f);
    }
    b.add_action(0.5f);
    b.add_reward(1.0f);
    b.add_done(false);
    return b;
  };
  auto sec_of = [&](const CurveKeyPair& k) {
    SocketSecurity s;
    s.keys = k;
    s.server_key = ep.curve_public_key();
    return s;
  };
  zmq::context_t wctx;
  mtc::transport::Pusher stranger(wctx, ep.transitions(), false,
                                  mtc::transport::OverflowPolicy::kDropAndCount, 64,
                                  mtc::transport::Millis(100), sec_of(stranger_keys));
  mtc::transport::Pusher plain(wctx, ep.transitions(), false,
                               mtc::transport::OverflowPolicy::kDropAndCount);
  for (int i = 0; i < 20; ++i) {
    (void)stranger.Send(batch_from("stranger"), "stranger");
    (void)plain.Send(batch_from("plain"), "plain");
    (*svc)->Step(20ms);
  }
  EXPECT_EQ((*svc)->inserted_atomic(), 0u);
  mtc::transport::RequestClient snap(wctx, ep.weights_snapshot(), "stranger",
                                     sec_of(stranger_keys));
  mtc::v1::WeightsRequest wr;
  mtc::v1::PolicyWeights w;
  std::atomic<bool> serving{true};
  std::thread loop([&] {
    while (serving) (*svc)->Step(10ms);
  });
  mtc::Status st = snap.Call(wr, &w, 800ms);
  EXPECT_FALSE(st.ok());
  EXPECT_NE(st.message().find("not on its allow-list"), std::string::npos) << st.message();
  EXPECT_EQ(w.version(), 0u);

  mtc::transport::RequestClient good_snap(wctx, ep.weights_snapshot(), "w1", sec_of(worker_keys));
  st = good_snap.Call(wr, &w, 2000ms);
  EXPECT_TRUE(st.ok()) << st.ToString();
  EXPECT_GE(w.version(), 1u);
  mtc::transport::Pusher good(wctx, ep.transitions(), false,
                              mtc::transport::OverflowPolicy::kDropAndCount, 64,
                              mtc::transport::Millis(100), sec_of(worker_keys));
  for (int i = 0; i < 100 && (*svc)->inserted_atomic() == 0; ++i) {
    (void)good.Send(batch_from("w1"), "w1");
    std::this_thread::sleep_for(20ms);
  }
  serving = false;
  loop.join();
  EXPECT_GT((*svc)->inserted_atomic(), 0u);
  EXPECT_EQ((*svc)->malformed(), 0u);
}

// ---------------------------------------------------------------- processes

std::string Exe(const std::string& name) {
  const char* dir = std::getenv("MTC_BINARY_DIR");
  return (fs::path(dir ? dir : "build") / "bin" / name).string();
}

// Runs a command line, returns (exit code, stdout + stderr).
std::pair<int, std::string> Shell(const std::string& cmd) {
  std::string out;
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  if (p == nullptr) return {-1, ""};
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof(buf), p)) > 0) out.append(buf, n);
  int status = pclose(p);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

// The real mtc-server with keys and allow-lists from files made by the real
// `mtc keygen`; the real `mtc` with and without an allowed key.
TEST(AuthProcessTest, CliWithoutAnAllowedKeyIsRefusedAndToldWhy) {
  const fs::path root = TempRoot("cli");
  const std::string mtc = Exe("mtc"), keys = (root / "keys").string();
  for (const char* who : {"server", "alice", "mallory"}) {
    auto [rc, out] = Shell(mtc + " keygen --out " + keys + "/" + who);
    ASSERT_EQ(rc, 0) << out;
    ASSERT_EQ(out.size(), 41u) << out;  // the public key and a newline
  }
  {
    auto [rc, out] = Shell(mtc + " keygen --out " + keys + "/alice");
    EXPECT_EQ(rc, 4) << out;  // no silent overwrite of a key
    EXPECT_NE(out.find("exists already"), std::string::npos) << out;
  }
  ASSERT_TRUE(mtc::WriteFileAtomic(keys + "/clients.allow", "# who may use the client API\n" +
                                                                *mtc::ReadFile(keys + "/alice.pub"))
                  .ok());
  const std::string home = (root / "home").string();
  pid_t pid = fork();
  if (pid == 0) {
    std::string log = (root / "server.log").string();
    freopen(log.c_str(), "w", stdout);
    freopen(log.c_str(), "a", stderr);
    std::string exe = Exe("mtc-server"), secret = keys + "/server.key",
                allow = keys + "/clients.allow";
    execl(exe.c_str(), exe.c_str(), "--home", home.c_str(), "--client-bind", "tcp://127.0.0.1:*",
          "--cluster-bind", "tcp://127.0.0.1:*", "--curve-secret", secret.c_str(),
          "--curve-allow-clients", allow.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  ASSERT_GT(pid, 0);
  std::string endpoint;
  for (int i = 0; i < 200 && endpoint.empty(); ++i) {
    std::this_thread::sleep_for(50ms);
    auto json = mtc::ReadFile(home + "/server.json");
    if (!json.ok()) continue;
    auto pos = json->find("\"client\":\"");
    if (pos != std::string::npos)
      endpoint = json->substr(pos + 10, json->find('"', pos + 10) - pos - 10);
  }
  ASSERT_FALSE(endpoint.empty()) << *mtc::ReadFile((root / "server.log").string());
  const std::string base = "MTC_HOME=" + home + " " + mtc;
  const std::string server_pub = keys + "/server.pub";
  // Alice: her key and the server's (the .pub file, or by default from
  // $MTC_HOME/server.json).
  const std::string alice = " --server " + endpoint + " --curve-secret " + keys + "/alice.key";
  auto [rc, out] = Shell(base + " list" + alice + " --curve-server-key " + server_pub);
  EXPECT_EQ(rc, 0) << out;
  std::tie(rc, out) = Shell(base + " submit eval" + alice + " --ids nope-1000");
  EXPECT_EQ(rc, 4) << out;  // authenticated (server key from server.json), refused for the spec
  EXPECT_NE(out.find("catalog"), std::string::npos) << out;
  // Mallory's key is not allowed; a plain client has none.
  std::tie(rc, out) = Shell(base + " list --curve-secret " + keys + "/mallory.key --server " +
                            endpoint + " --curve-server-key " + server_pub);
  EXPECT_EQ(rc, 3) << out;
  EXPECT_NE(out.find("not on its allow-list"), std::string::npos) << out;
  std::tie(rc, out) = Shell(mtc + " status job-1 --server " + endpoint);
  EXPECT_EQ(rc, 3) << out;
  EXPECT_NE(out.find("requires CURVE"), std::string::npos) << out;
  std::tie(rc, out) = Shell(mtc + " list --server " + endpoint + " --curve-secret " + keys +
                            "/alice.key --curve-server-key " + keys + "/mallory.pub");
  EXPECT_EQ(rc, 3) << out;  // wrong server key
  EXPECT_NE(out.find("--curve-server-key"), std::string::npos) << out;
  kill(pid, SIGTERM);
  int status = 0;
  waitpid(pid, &status, 0);
  const std::string log = *mtc::ReadFile((root / "server.log").string());
  EXPECT_NE(log.find("CURVE: refused"), std::string::npos) << log;
  fs::remove_all(root);
}

// Keys configured on a libzmq-level wrong way are refused at start, naming
// the flag; a plain bind beyond loopback is refused with the way out.
TEST(AuthProcessTest, ServerRefusesBadKeyFlagsAndPlainRemoteBinds) {
  const fs::path root = TempRoot("flags");
  const std::string server = Exe("mtc-server") + " --home " + (root / "home").string();
  auto [rc, out] =
      Shell(server + " --client-bind tcp://0.0.0.0:* --cluster-bind tcp://127.0.0.1:*");
  EXPECT_EQ(rc, 1) << out;
  EXPECT_NE(out.find("refusing to bind tcp://0.0.0.0:*"), std::string::npos) << out;
  EXPECT_NE(out.find("--allow-plain-remote"), std::string::npos) << out;
  std::tie(rc, out) = Shell(server + " --curve-secret " + (root / "missing.key").string());
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("--curve-secret"), std::string::npos) << out;
  EXPECT_NE(out.find("missing.key"), std::string::npos) << out;
  fs::remove_all(root);
}

}  // namespace
