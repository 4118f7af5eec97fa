// Hostile-peer tests of mtc-server's control plane (issue 14, "control plane
// security"), over real loopback sockets and a real SQLite file.
//
// The attacker is a raw transport::RequestClient (or a raw zmq DEALER) on the
// cluster API that crafts messages by hand: spoofed member ids, missing,
// foreign and forged session tokens, made-up and replayed assignment ids,
// forged task keys, artifact paths pointing at server files, oversized
// multipart messages. Every test asserts that the attack is refused (an error
// reply, not a timeout) and that the job's stored state, as the client API
// shows it (status, events, results, artifacts) plus the files under
// MTC_HOME/artifacts/<job>/, is byte-identical before and after. Where the
// attack has a legitimate twin, the test sends it too and sees it accepted
// and the state change, so that the comparisons are not tautologies.
//
// Server counters are read only while the server thread is stopped (the
// Server and its JobStore are single-threaded): Pause()/Resume().
#include <google/protobuf/util/json_util.h>
#include <gtest/gtest.h>
#include <sqlite3.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "common/file_util.h"
#include "common/sha256.h"
#include "cluster/member_agent.h"
#include "common/transport.h"
#include "mtc/v1/policy.pb.h"
#include "server/catalog_resolver.h"
#include "server/job_store.h"
#include "server/server.h"
#include "tests/server/catalog_fixture.h"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using mtc::v1::ErrorCode;

// ------------------------------------------------------------------ helpers

using mtc::server::test_support::WriteCatalog;

std::string PolicyBytes(uint64_t version) {
  mtc::v1::PolicyWeights w;
  w.set_version(version);
  return w.SerializeAsString();
}

std::string ReadOr(const std::string& path, const std::string& otherwise = "<unreadable>") {
  auto data = mtc::ReadFile(path);
  return data.ok() ? *data : otherwise;
}

// Polls `done` every 10 ms until it holds or `limit` passes.
bool Eventually(const std::function<bool()>& done, std::chrono::milliseconds limit = 10s) {
  const auto deadline = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < deadline) {
    if (done()) return true;
    std::this_thread::sleep_for(10ms);
  }
  return done();
}

// An error reply (not a timeout: a refusal is answered), without payload, of
// `want` when given.
::testing::AssertionResult Refused(const mtc::StatusOr<mtc::v1::Envelope>& env,
                                   ErrorCode want = mtc::v1::ERROR_CODE_UNSPECIFIED) {
  if (!env.ok()) {
    return ::testing::AssertionFailure()
           << "no reply (a refusal must be answered): " << env.status().ToString();
  }
  if (!env->has_error()) {
    return ::testing::AssertionFailure() << "ACCEPTED (" << env->payload_type() << ")";
  }
  if (!env->payload().empty()) {
    return ::testing::AssertionFailure() << "the error reply carries a payload";
  }
  if (want != mtc::v1::ERROR_CODE_UNSPECIFIED && env->error().code() != want) {
    return ::testing::AssertionFailure()
           << "refused with " << mtc::v1::ErrorCode_Name(env->error().code()) << ", want "
           << mtc::v1::ErrorCode_Name(want) << ": " << env->error().message();
  }
  return ::testing::AssertionSuccess() << env->error().message();
}

::testing::AssertionResult Acked(const mtc::StatusOr<mtc::v1::Envelope>& env) {
  if (!env.ok()) return ::testing::AssertionFailure() << "no reply: " << env.status().ToString();
  if (env->has_error()) {
    return ::testing::AssertionFailure() << "refused: "
                                         << mtc::v1::ErrorCode_Name(env->error().code()) << ": "
                                         << env->error().message();
  }
  if (env->payload_type() != "mtc.v1.Ack") {
    return ::testing::AssertionFailure() << "reply is " << env->payload_type();
  }
  return ::testing::AssertionSuccess();
}

// A hand-played cluster peer: crafts every message itself. Optionally keeps
// itself alive with heartbeats from a thread of its own (own socket).
struct Peer {
  Peer(zmq::context_t& context, const std::string& server, std::string member_id)
      : ctx(context), endpoint(server), id(std::move(member_id)), rc(context, server, "peer-" + id) {}
  ~Peer() { StopHeartbeats(); }

  mtc::StatusOr<mtc::v1::Envelope> Send(const google::protobuf::Message& m) {
    return rc.CallRaw(m, 3000ms);
  }
  mtc::StatusOr<mtc::v1::Envelope> SendRegister(mtc::v1::MemberRole role) {
    mtc::v1::Register r;
    r.set_role(role);
    r.set_member_id(id);
    r.set_host("hostile");
    r.set_pid(4242);
    r.set_version("0");
    return Send(r);
  }
  // Registers and keeps the session token for every later message.
  mtc::Status Register(mtc::v1::MemberRole role) {
    auto env = SendRegister(role);
    if (!env.ok()) return env.status();
    mtc::v1::RegisterReply reply;
    if (auto st = mtc::transport::Unpack(*env, &reply); !st.ok()) return st;
    session = reply.session();
    incarnation = reply.incarnation();
    rc.set_session(session);
    return mtc::Status::Ok();
  }
  mtc::v1::Heartbeat MakeHeartbeat() const {
    mtc::v1::Heartbeat hb;
    hb.set_member_id(id);
    hb.set_state("idle");
    return hb;
  }
  void StartHeartbeats() {
    hb_thread = std::thread([this] {
      mtc::transport::RequestClient c(ctx, endpoint, "hb-" + id);
      c.set_session(session);
      while (!hb_stop) {
        mtc::v1::HeartbeatReply reply;
        if (c.Call(MakeHeartbeat(), &reply, 1000ms).ok()) {
          std::lock_guard<std::mutex> lock(mu);
          ++heartbeats;
          if (reply.has_assignment() && !reply.assignment().assignment_id().empty()) {
            latest = reply.assignment();
          } else {
            latest.reset();
          }
        }
        std::this_thread::sleep_for(20ms);
      }
    });
  }
  void StopHeartbeats() {
    hb_stop = true;
    if (hb_thread.joinable()) hb_thread.join();
  }
  std::optional<mtc::v1::Assignment> Current() {
    std::lock_guard<std::mutex> lock(mu);
    return latest;
  }
  // The current assignment once `pred` holds for it (bounded wait).
  std::optional<mtc::v1::Assignment> WaitFor(
      const std::function<bool(const mtc::v1::Assignment&)>& pred,
      std::chrono::milliseconds limit = 10s) {
    std::optional<mtc::v1::Assignment> got;
    Eventually(
        [&] {
          got = Current();
          return got && pred(*got);
        },
        limit);
    if (got && !pred(*got)) got.reset();
    return got;
  }

  zmq::context_t& ctx;
  std::string endpoint, id, session, incarnation;
  mtc::transport::RequestClient rc;
  std::thread hb_thread;
  std::atomic<bool> hb_stop{false};
  std::mutex mu;
  std::optional<mtc::v1::Assignment> latest;  // guarded by mu
  uint64_t heartbeats = 0;                    // guarded by mu
};

// A fake member process: a MemberAgent on its own thread (as server_test.cc),
// recording the learner endpoints of every train assignment it sees.
struct FakeMember {
  std::atomic<bool> stop{false};
  std::atomic<int> tasks_run{0};
  std::atomic<int> trainings_started{0};
  std::function<bool(const mtc::v1::EvalTask&)> fail;  // episodes reported as failed
  mtc::Status refuse_content;  // when not OK: every eval assignment fails with it (no result)
  std::atomic<int> refused{0};
  std::mutex mu;
  std::set<std::string> endpoints_seen;  // guarded by mu
  zmq::context_t ctx;
  std::unique_ptr<mtc::cluster::MemberAgent> agent;
  std::thread thread;
  ~FakeMember() {
    stop = true;
    if (thread.joinable()) thread.join();
  }
  std::set<std::string> Endpoints() {
    std::lock_guard<std::mutex> lock(mu);
    return endpoints_seen;
  }
};

// Eval: one EvalResult per task; train: WorkerProgress every 20 ms until
// cancelled, noting the learner endpoints of the newest copy of its assignment.
mtc::Status FakeWorkerWork(FakeMember* self, const mtc::v1::Assignment& a,
                           mtc::cluster::WorkContext& ctx) {
  if (a.has_eval()) {
    if (!self->refuse_content.ok()) {
      ++self->refused;
      return self->refuse_content;
    }
    for (const auto& t : a.eval().tasks()) {
      std::this_thread::sleep_for(10ms);
      mtc::v1::EvalResult r;
      r.set_job_id(a.job_id());
      r.set_task_key(t.task_key());
      auto* m = r.mutable_metrics();
      m->set_scenario_id(t.scenario_id());
      m->set_method(t.method());
      m->set_penetration(t.penetration());
      m->set_seed(t.seed());
      m->set_category(t.scenario_id()[0] == 'i' ? mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION
                                                : mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT);
      m->set_throughput_rate(t.method() == "tl" ? 0.01 : 0.005);
      m->set_avg_wait_s(100);
      if (t.method() == "policy") {
        mtc::v1::PolicyWeights w;
        auto data = mtc::ReadFile(t.policy_path());
        if (!data.ok() || !w.ParseFromString(*data)) return mtc::DataLoss("bad policy file");
        m->set_policy_ref(t.policy_path());
      }
      if (self->fail && self->fail(t)) {
        m->set_failed(true);
        m->set_error("sumo crashed");
      }
      if (ctx.cancelled()) return mtc::Cancelled("withdrawn");
      MTC_RETURN_IF_ERROR(ctx.Report(r));
      ++self->tasks_run;
    }
    return mtc::Status::Ok();
  }
  if (a.has_train()) {
    ++self->trainings_started;
    {
      std::lock_guard<std::mutex> lock(self->mu);
      self->endpoints_seen.insert(a.train().learner().transitions());
    }
    uint64_t steps = 0;
    while (!ctx.cancelled()) {
      std::this_thread::sleep_for(20ms);
      if (auto latest = ctx.Latest(); latest && latest->has_train()) {
        std::lock_guard<std::mutex> lock(self->mu);
        self->endpoints_seen.insert(latest->train().learner().transitions());
      }
      steps += 10;
      mtc::v1::WorkerProgress p;
      p.set_job_id(a.job_id());
      p.set_env_steps(steps);
      (void)ctx.Report(p);
    }
    ++self->tasks_run;
    return mtc::Status::Ok();
  }
  return mtc::InvalidArgument("a worker got a learner assignment");
}

// What the client API shows of a job, plus its artifact files.
struct JobSnapshot {
  std::string status;               // GetJob reply
  std::string results;              // GetResults reply, or its error
  std::vector<std::string> events;  // every WatchJob event, serialized
  std::vector<std::string> event_text;
  std::map<std::string, std::string> artifacts;  // DownloadArtifact: bytes or error
  std::map<std::string, std::string> files;      // under MTC_HOME/artifacts/<job>/
};

std::string Excerpt(const std::string& s) {
  std::string out;
  for (unsigned char c : s.substr(0, 160)) out += (c >= 0x20 && c < 0x7f) ? char(c) : '.';
  return out + (s.size() > 160 ? "..." : "") + " (" + std::to_string(s.size()) + " bytes)";
}

// Byte-identical, except (allow_stale_notices) new events that only say a
// stale report was refused (the server logs those into the member's job).
void ExpectSame(const JobSnapshot& a, const JobSnapshot& b, const std::string& what,
                bool allow_stale_notices = false) {
  SCOPED_TRACE(what);
  EXPECT_EQ(a.status, b.status) << "job status changed: " << Excerpt(a.status) << " -> "
                                << Excerpt(b.status);
  EXPECT_EQ(a.results, b.results) << "results changed: " << Excerpt(a.results) << " -> "
                                  << Excerpt(b.results);
  ASSERT_LE(a.events.size(), b.events.size()) << "events were lost";
  for (size_t i = 0; i < a.events.size(); ++i) {
    EXPECT_EQ(a.events[i], b.events[i]) << "event " << i << " changed: " << a.event_text[i];
  }
  for (size_t i = a.events.size(); i < b.events.size(); ++i) {
    const bool notice = b.event_text[i].rfind("refused stale ", 0) == 0;
    EXPECT_TRUE(allow_stale_notices && notice) << "new event: " << b.event_text[i];
  }
  EXPECT_EQ(a.artifacts.size(), b.artifacts.size());
  for (const auto& [name, bytes] : a.artifacts) {
    auto it = b.artifacts.find(name);
    ASSERT_NE(it, b.artifacts.end()) << name;
    EXPECT_EQ(bytes, it->second) << "artifact " << name << " changed: " << Excerpt(bytes)
                                 << " -> " << Excerpt(it->second);
  }
  std::set<std::string> names;
  for (const auto& [f, bytes] : a.files) names.insert(f);
  for (const auto& [f, bytes] : b.files) names.insert(f);
  for (const auto& f : names) {
    auto ia = a.files.find(f);
    auto ib = b.files.find(f);
    EXPECT_TRUE(ia != a.files.end() && ib != b.files.end() && ia->second == ib->second)
        << "artifact file " << f << " differs: "
        << (ia == a.files.end() ? "<none>" : Excerpt(ia->second)) << " -> "
        << (ib == b.files.end() ? "<none>" : Excerpt(ib->second));
  }
}

// ------------------------------------------------------------------ fixture

class SecurityTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() /
            ("mtc-security-" + std::to_string(getpid()) + "-" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(root_);
    WriteCatalog(root_ / "catalog");
  }
  void TearDown() override {
    peers_.clear();
    members_.clear();
    StopServer();
    fs::remove_all(root_);
  }

  std::string home() const { return (root_ / "home").string(); }
  mtc::server::ServerOptions Options() const {
    mtc::server::ServerOptions opt;
    opt.home = home();
    opt.client_endpoint = "tcp://127.0.0.1:*";
    opt.cluster_endpoint = "tcp://127.0.0.1:*";
    opt.heartbeat_interval = 50ms;
    opt.liveness = 10;  // 500 ms: generous on a loaded 2-core machine
    return opt;
  }
  std::unique_ptr<mtc::server::Server> MakeServer(const mtc::server::ServerOptions& opt) const {
    return std::make_unique<mtc::server::Server>(
        opt, mtc::server::MakeCatalogResolver((root_ / "catalog").string()));
  }
  void StartServer() {
    server_ = MakeServer(Options());
    auto st = server_->Init();
    ASSERT_TRUE(st.ok()) << st.ToString();
    Resume();
    client_ =
        std::make_unique<mtc::transport::RequestClient>(ctx_, server_->client_endpoint(), "t");
  }
  void StopServer() {
    Pause();
    client_.reset();
    server_.reset();
  }
  // The server thread stops (after its current iteration) / starts again;
  // requests meanwhile wait in the sockets.
  void Pause() {
    stop_server_ = true;
    if (server_thread_.joinable()) server_thread_.join();
  }
  void Resume() {
    stop_server_ = false;
    server_thread_ = std::thread([this] { server_->Run(&stop_server_); });
  }
  struct Counters {
    uint64_t refused_total = 0, refused_member = 0, stale = 0;
  };
  Counters Count(const std::string& member_id) {
    Pause();
    Counters c{server_->refused_messages(), server_->refused_messages(member_id),
               server_->stale_reports()};
    Resume();
    return c;
  }

  FakeMember* AddWorker(const std::string& id,
                        std::function<bool(const mtc::v1::EvalTask&)> fail = {}) {
    auto m = std::make_unique<FakeMember>();
    m->fail = std::move(fail);
    mtc::cluster::MemberOptions opt;
    opt.server = server_->cluster_endpoint();
    opt.role = mtc::v1::MEMBER_ROLE_WORKER;
    opt.member_id = id;
    opt.request_timeout = 1000ms;
    m->agent = std::make_unique<mtc::cluster::MemberAgent>(m->ctx, opt);
    FakeMember* raw = m.get();
    m->thread = std::thread([raw] {
      auto work = [raw](const mtc::v1::Assignment& a, mtc::cluster::WorkContext& wctx) {
        return FakeWorkerWork(raw, a, wctx);
      };
      (void)raw->agent->Run(work, &raw->stop);
    });
    members_.push_back(std::move(m));
    return raw;
  }
  Peer* AddPeer(const std::string& id) {
    peers_.push_back(std::make_unique<Peer>(ctx_, server_->cluster_endpoint(), id));
    return peers_.back().get();
  }

  std::string Submit(const mtc::v1::SubmitJob& s) {
    mtc::v1::SubmitJobReply reply;
    auto st = client_->Call(s, &reply, 3000ms);
    EXPECT_TRUE(st.ok()) << st.ToString();
    return reply.job_id();
  }
  mtc::v1::JobStatus Get(const std::string& id) {
    mtc::v1::GetJob q;
    q.set_job_id(id);
    mtc::v1::JobStatus s;
    EXPECT_TRUE(client_->Call(q, &s, 3000ms).ok());
    return s;
  }
  mtc::v1::JobStatus WaitDone(const std::string& id, std::chrono::seconds limit = 15s) {
    mtc::v1::JobStatus s;
    if (Eventually(
            [&] {
              s = Get(id);
              return s.state() >= mtc::v1::JOB_STATE_SUCCEEDED;
            },
            limit)) {
      return s;
    }
    ADD_FAILURE() << "job " << id << " did not end: " << s.DebugString();
    return s;
  }
  static mtc::v1::SubmitJob EvalJob(std::vector<std::string> methods, uint32_t workers = 0) {
    mtc::v1::SubmitJob s;
    auto* e = s.mutable_eval();
    for (auto& m : methods) e->add_methods(m);
    e->add_penetrations(0.5);
    e->add_penetrations(1.0);
    e->set_repeats(1);
    e->set_horizon_steps(10);
    e->set_workers(workers);
    return s;
  }
  std::string Download(const std::string& job, const std::string& name) {
    std::string data;
    for (uint64_t offset = 0;;) {
      mtc::v1::DownloadArtifact d;
      d.set_job_id(job);
      d.set_name(name);
      d.set_offset(offset);
      mtc::v1::DownloadArtifactReply r;
      auto st = client_->Call(d, &r, 3000ms);
      if (!st.ok()) return "error: " + st.ToString();
      data += r.data();
      offset += r.data().size();
      if (r.last() || r.data().empty()) return data;
    }
  }
  mtc::v1::GetResultsReply Results(const std::string& job) {
    mtc::v1::GetResults q;
    q.set_job_id(job);
    mtc::v1::GetResultsReply r;
    auto st = client_->Call(q, &r, 3000ms);
    EXPECT_TRUE(st.ok()) << st.ToString();
    return r;
  }
  JobSnapshot Take(const std::string& job) {
    JobSnapshot s;
    s.status = Get(job).SerializeAsString();
    mtc::v1::GetResults q;
    q.set_job_id(job);
    auto env = client_->CallRaw(q, 3000ms);
    s.results = !env.ok()         ? "no reply: " + env.status().ToString()
                : env->has_error() ? "error: " + env->error().message()
                                   : env->payload();
    for (uint64_t after = 0;;) {
      mtc::v1::WatchJob w;
      w.set_job_id(job);
      w.set_after_seq(after);
      mtc::v1::WatchJobReply r;
      auto st = client_->Call(w, &r, 3000ms);
      EXPECT_TRUE(st.ok()) << st.ToString();
      if (!st.ok() || r.events_size() == 0) break;
      for (const auto& e : r.events()) {
        s.events.push_back(e.SerializeAsString());
        s.event_text.push_back(e.message());
        after = e.seq();
      }
    }
    for (const char* name : {"policy", "checkpoint", "best", "report"}) {
      s.artifacts[name] = Download(job, name);
    }
    const fs::path dir = fs::path(home()) / "artifacts" / job;
    std::error_code ec;
    for (auto it = fs::recursive_directory_iterator(dir, ec);
         !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
      const std::string rel = fs::relative(it->path(), dir).string();
      if (it->is_symlink()) {
        s.files[rel] = "symlink -> " + fs::read_symlink(it->path()).string();
      } else if (it->is_regular_file()) {
        s.files[rel] = ReadOr(it->path().string());
      } else {
        s.files[rel] = "<dir>";
      }
    }
    return s;
  }

  // A train job whose learner is the hand-played `l1` (assigned, not ready
  // yet) and whose worker is a FakeMember `w1`: nothing changes in the job's
  // state until l1 reports, so before/after comparisons are exact.
  struct Train {
    std::string job;
    Peer* learner = nullptr;
    mtc::v1::Assignment learn;
    FakeMember* worker = nullptr;
  };
  Train StartTrainWithHandLearner() {
    Train t;
    t.worker = AddWorker("w1");
    t.learner = AddPeer("l1");
    EXPECT_TRUE(t.learner->Register(mtc::v1::MEMBER_ROLE_LEARNER).ok());
    t.learner->StartHeartbeats();
    mtc::v1::SubmitJob s;
    s.mutable_train()->set_max_updates(1000);
    s.mutable_train()->add_penetrations(1.0);
    t.job = Submit(s);
    auto a = t.learner->WaitFor([](const mtc::v1::Assignment& x) { return x.has_learn(); });
    EXPECT_TRUE(a.has_value()) << "the hand-played learner got no learn assignment";
    if (a) t.learn = *a;
    EXPECT_EQ(t.learn.job_id(), t.job);
    // The job is running: its "learner assigned" event is stored.
    EXPECT_TRUE(Eventually([&] { return Get(t.job).state() == mtc::v1::JOB_STATE_RUNNING; }));
    return t;
  }

  fs::path root_;
  zmq::context_t ctx_;
  std::unique_ptr<mtc::server::Server> server_;
  std::thread server_thread_;
  std::atomic<bool> stop_server_{true};
  std::unique_ptr<mtc::transport::RequestClient> client_;
  std::vector<std::unique_ptr<Peer>> peers_;
  std::vector<std::unique_ptr<FakeMember>> members_;
};

// The hand-played learner's LearnerReady, with loopback endpoints nobody binds.
mtc::v1::LearnerReady Ready(const std::string& member, const std::string& job,
                            const std::string& assignment) {
  mtc::v1::LearnerReady ready;
  ready.set_member_id(member);
  ready.set_job_id(job);
  ready.set_assignment_id(assignment);
  ready.mutable_endpoints()->set_transitions("tcp://127.0.0.1:1");
  ready.mutable_endpoints()->set_weights_pub("tcp://127.0.0.1:2");
  ready.mutable_endpoints()->set_weights_snapshot("tcp://127.0.0.1:3");
  return ready;
}

mtc::v1::LearnerProgress Progress(const std::string& member, const std::string& job,
                                  const std::string& assignment, uint64_t updates) {
  mtc::v1::LearnerProgress p;
  p.set_member_id(member);
  p.set_job_id(job);
  p.set_assignment_id(assignment);
  p.mutable_metrics()->set_updates(updates);
  p.mutable_metrics()->set_updates_per_s(1000);
  return p;
}

// ------------------------------------------------------------------- tests

// 1. LearnerProgress spoofed under the real learner's id (no token, the
// attacker's own token, a forged token) pointing the job's artifacts at
// /etc/passwd and /etc/shadow is refused as unauthenticated; the real
// learner itself cannot point them outside its artifact directory either
// (absolute paths, traversal, a symlink named policy.pb, a missing file, a
// valid path beside a bad one): the whole report is refused, nothing stored.
TEST_F(SecurityTest, SpoofedLearnerProgressCannotPointArtifactsAtServerFiles) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Train t = StartTrainWithHandLearner();
  ASSERT_FALSE(t.learn.assignment_id().empty());
  const std::string dir = t.learn.learn().artifact_dir();
  EXPECT_EQ(fs::path(dir), fs::path(home()) / "artifacts" / t.job);
  // A valid policy file where the server keeps it, and a symlink named as a
  // checkpoint that points out of the directory.
  ASSERT_TRUE(mtc::WriteFileAtomic(dir + "/policy.pb", PolicyBytes(7)).ok());
  fs::create_directories(dir + "/checkpoints");
  fs::create_symlink("/etc/passwd", dir + "/checkpoints/ckpt-000000000005.pb");
  const JobSnapshot before = Take(t.job);
  ASSERT_TRUE(before.artifacts.at("policy").rfind("error: ", 0) == 0)
      << "no policy is registered yet";
  const Counters c0 = Count("l1");

  auto spoof = Progress("l1", t.job, t.learn.assignment_id(), 999);
  spoof.set_policy_path("/etc/passwd");
  spoof.set_checkpoint_path("/etc/shadow");
  Peer* anon = AddPeer("anon");  // never registered: no token at all
  EXPECT_TRUE(Refused(anon->Send(spoof), mtc::v1::ERROR_CODE_UNAUTHENTICATED));
  Peer* evil = AddPeer("evil");  // registered: its own token, l1's id
  ASSERT_TRUE(evil->Register(mtc::v1::MEMBER_ROLE_WORKER).ok());
  ASSERT_FALSE(evil->session.empty());
  EXPECT_NE(evil->session, "");
  EXPECT_TRUE(Refused(evil->Send(spoof), mtc::v1::ERROR_CODE_UNAUTHENTICATED));
  Peer* forged = AddPeer("forged");  // a made-up token of the right shape
  forged->rc.set_session(std::string(32, 'a'));
  EXPECT_TRUE(Refused(forged->Send(spoof), mtc::v1::ERROR_CODE_UNAUTHENTICATED));
  const int spoofs = 3;

  // The authenticated learner, naming files that are not its artifacts.
  std::vector<mtc::v1::LearnerProgress> bad;
  auto add = [&](const char* field, const std::string& path) {
    bad.push_back(Progress("l1", t.job, t.learn.assignment_id(), 998));
    if (std::string(field) == "policy") bad.back().set_policy_path(path);
    if (std::string(field) == "checkpoint") bad.back().set_checkpoint_path(path);
    if (std::string(field) == "snapshot") bad.back().set_snapshot_path(path);
  };
  add("policy", "/etc/passwd");
  add("checkpoint", "/etc/shadow");
  add("snapshot", "/etc/passwd");
  add("policy", dir + "/../../../../../../../etc/passwd");
  add("policy", dir + "/checkpoints/../../../jobs.sqlite");
  add("checkpoint", dir + "/checkpoints/ckpt-000000000005.pb");  // the symlink
  add("checkpoint", dir + "/checkpoints/ckpt-000000000006.pb");  // does not exist
  add("checkpoint", dir + "/checkpoints/ckpt-../../../x.pb");
  add("snapshot", dir + "/policy.pb");         // a real file, but not a snapshot's name
  add("policy", "/tmp/policy.pb");              // the right name elsewhere
  add("policy", home() + "/artifacts/job-999/policy.pb");  // another job's directory
  // A valid path beside a bad one: nothing of the report is taken.
  bad.push_back(Progress("l1", t.job, t.learn.assignment_id(), 997));
  bad.back().set_policy_path(dir + "/policy.pb");
  bad.back().set_checkpoint_path("/etc/shadow");
  for (const auto& p : bad) {
    EXPECT_TRUE(Refused(t.learner->Send(p), mtc::v1::ERROR_CODE_INVALID_ARGUMENT))
        << p.ShortDebugString();
  }

  const JobSnapshot after = Take(t.job);
  ExpectSame(before, after, "after spoofed and out-of-directory LearnerProgress");
  const std::string passwd = ReadOr("/etc/passwd", "<no /etc/passwd>");
  const std::string shadow = ReadOr("/etc/shadow", "<no /etc/shadow>");
  EXPECT_NE(after.artifacts.at("policy"), passwd);
  EXPECT_NE(after.artifacts.at("checkpoint"), shadow);
  EXPECT_NE(after.artifacts.at("checkpoint"), passwd);
  for (const auto& e : after.event_text) EXPECT_EQ(e.find("999"), std::string::npos) << e;
  const Counters c1 = Count("l1");
  EXPECT_EQ(c1.refused_member - c0.refused_member, spoofs + bad.size());

  // Control: the learner's own report of its own file is taken.
  auto good = Progress("l1", t.job, t.learn.assignment_id(), 5);
  good.set_policy_path(dir + "/policy.pb");
  EXPECT_TRUE(Acked(t.learner->Send(good)));
  EXPECT_EQ(Download(t.job, "policy"), PolicyBytes(7));
  EXPECT_NE(Take(t.job).status, before.status) << "progress 5/1000 is recorded";
}

// 1b. What the server serves of a learner's files is a regular file inside
// the job's artifact directory only: a checkpoint there that is a symlink to
// a server file (found by the newest-on-disk fallback), a reported policy
// later swapped for such a symlink, and a symlinked policy.pb registered by
// the learner's final release are never downloaded, nor evaluated as
// job:<id>.
TEST_F(SecurityTest, ArtifactSymlinksAreNotServed) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Train t = StartTrainWithHandLearner();
  const std::string dir = t.learn.learn().artifact_dir();
  const std::string passwd = ReadOr("/etc/passwd", "<no /etc/passwd>");
  fs::create_directories(dir + "/checkpoints");
  fs::create_symlink("/etc/passwd", dir + "/checkpoints/ckpt-000000000001.pb");
  EXPECT_NE(Download(t.job, "checkpoint"), passwd) << "the checkpoint fallback followed a symlink";
  // A real policy reported, then swapped for a symlink.
  ASSERT_TRUE(mtc::WriteFileAtomic(dir + "/policy.pb", PolicyBytes(3)).ok());
  auto p = Progress("l1", t.job, t.learn.assignment_id(), 3);
  p.set_policy_path(dir + "/policy.pb");
  ASSERT_TRUE(Acked(t.learner->Send(p)));
  ASSERT_EQ(Download(t.job, "policy"), PolicyBytes(3));
  fs::remove(dir + "/policy.pb");
  fs::create_symlink("/etc/passwd", dir + "/policy.pb");
  EXPECT_NE(Download(t.job, "policy"), passwd) << "a policy swapped for a symlink was served";
  // The learner finishes: its release registers policy.pb, a symlink now.
  mtc::v1::Release rel;
  rel.set_member_id("l1");
  rel.set_job_id(t.job);
  rel.set_assignment_id(t.learn.assignment_id());
  ASSERT_TRUE(Acked(t.learner->Send(rel)));
  auto st = WaitDone(t.job);
  EXPECT_GE(st.state(), mtc::v1::JOB_STATE_SUCCEEDED);
  EXPECT_NE(Download(t.job, "policy"), passwd) << "the final policy is a symlink";
  EXPECT_NE(Download(t.job, "checkpoint"), passwd);
  mtc::v1::SubmitJobReply reply;
  auto submitted = client_->Call(EvalJob({"job:" + t.job}), &reply, 3000ms);
  EXPECT_FALSE(submitted.ok()) << "job:" << t.job << " resolved to a symlink, job "
                               << reply.job_id();
}

// 2. A peer registered as a learner under its own id (its own valid token)
// reports progress for the running job it does not learn for: with no
// assignment id, a made-up one, and the real learner's (sniffed) one. All
// refused, the job unchanged; it cannot release the real learner's work.
TEST_F(SecurityTest, LearnerWithoutTheJobCannotReportForIt) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Train t = StartTrainWithHandLearner();
  const std::string dir = t.learn.learn().artifact_dir();
  // Files with the server's own names exist: only identity can refuse.
  ASSERT_TRUE(mtc::WriteFileAtomic(dir + "/policy.pb", PolicyBytes(9)).ok());
  ASSERT_TRUE(
      mtc::WriteFileAtomic(dir + "/checkpoints/ckpt-000000000010.pb", PolicyBytes(10)).ok());
  Peer* evil = AddPeer("evil-learner");
  ASSERT_TRUE(evil->Register(mtc::v1::MEMBER_ROLE_LEARNER).ok());
  evil->StartHeartbeats();
  std::this_thread::sleep_for(150ms);
  EXPECT_FALSE(evil->Current().has_value()) << "an idle second learner gets no work";
  const JobSnapshot before = Take(t.job);
  const Counters c0 = Count("evil-learner");

  const std::string made_up = "a1-" + server_->incarnation() + "-0123456789abcdef";
  int sent = 0;
  for (const std::string& assignment : {std::string(), made_up, t.learn.assignment_id()}) {
    auto p = Progress("evil-learner", t.job, assignment, 500);
    p.set_policy_path(dir + "/policy.pb");
    p.set_checkpoint_path(dir + "/checkpoints/ckpt-000000000010.pb");
    EXPECT_TRUE(Refused(evil->Send(p))) << "assignment '" << assignment << "'";
    ++sent;
    mtc::v1::LearnerReady ready;
    ready.set_member_id("evil-learner");
    ready.set_job_id(t.job);
    ready.set_assignment_id(assignment);
    ready.mutable_endpoints()->set_transitions("tcp://192.0.2.1:1");
    EXPECT_TRUE(Refused(evil->Send(ready))) << "assignment '" << assignment << "'";
    ++sent;
    mtc::v1::WorkerProgress wp;
    wp.set_member_id("evil-learner");
    wp.set_job_id(t.job);
    wp.set_assignment_id(assignment);
    wp.set_env_steps(1000000);
    wp.set_episodes(3);
    EXPECT_TRUE(Refused(evil->Send(wp))) << "assignment '" << assignment << "'";
    ++sent;
  }
  // Releasing the real learner's assignment: under l1's id (its own token) is
  // refused; under its own id it is acknowledged but changes nothing.
  mtc::v1::Release rel;
  rel.set_member_id("l1");
  rel.set_job_id(t.job);
  rel.set_assignment_id(t.learn.assignment_id());
  rel.set_failed(true);
  rel.set_reason("hijacked");
  EXPECT_TRUE(Refused(evil->Send(rel), mtc::v1::ERROR_CODE_UNAUTHENTICATED));
  rel.set_member_id("evil-learner");
  (void)evil->Send(rel);
  std::this_thread::sleep_for(150ms);

  const JobSnapshot after = Take(t.job);
  ExpectSame(before, after, "after reports of a learner without the job");
  auto still = t.learner->Current();
  ASSERT_TRUE(still.has_value());
  EXPECT_EQ(still->assignment_id(), t.learn.assignment_id()) << "l1 keeps its work";
  EXPECT_FALSE(evil->Current().has_value());
  const Counters c1 = Count("evil-learner");
  EXPECT_GE(c1.refused_member - c0.refused_member, 3u) << "the reports without assignment_id";
  EXPECT_EQ((c1.refused_member - c0.refused_member) + (c1.stale - c0.stale),
            static_cast<uint64_t>(sent))
      << "every refused report is counted, as refused or as stale";
  EXPECT_EQ(Count("l1").refused_member, 1u) << "the Release naming l1";

  // Control: the same report from the real learner is taken.
  auto good = Progress("l1", t.job, t.learn.assignment_id(), 10);
  good.set_policy_path(dir + "/policy.pb");
  good.set_checkpoint_path(dir + "/checkpoints/ckpt-000000000010.pb");
  EXPECT_TRUE(Acked(t.learner->Send(good)));
  EXPECT_EQ(Download(t.job, "policy"), PolicyBytes(9));
  EXPECT_EQ(Download(t.job, "checkpoint"), PolicyBytes(10));
}

// 3. LearnerReady spoofed to send the job's workers to attacker endpoints,
// before and after the real learner is ready: refused; the real worker is
// never given other endpoints, keeps training under the same assignment, and
// the job ends normally.
TEST_F(SecurityTest, SpoofedLearnerReadyCannotRedirectWorkers) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Train t = StartTrainWithHandLearner();
  Peer* anon = AddPeer("anon");
  Peer* evil = AddPeer("evil-w");
  ASSERT_TRUE(evil->Register(mtc::v1::MEMBER_ROLE_WORKER).ok());
  evil->StartHeartbeats();
  auto spoof = [&](const std::string& member, const std::string& assignment) {
    mtc::v1::LearnerReady r;
    r.set_member_id(member);
    r.set_job_id(t.job);
    r.set_assignment_id(assignment);
    r.mutable_endpoints()->set_transitions("tcp://192.0.2.66:5555");
    r.mutable_endpoints()->set_weights_pub("tcp://192.0.2.66:5556");
    r.mutable_endpoints()->set_weights_snapshot("tcp://192.0.2.66:5557");
    return r;
  };
  const std::string made_up = "a9-" + server_->incarnation() + "-fedcba9876543210";

  // Phase A: the learner is not ready; no worker has train work.
  const JobSnapshot before = Take(t.job);
  EXPECT_TRUE(Refused(anon->Send(spoof("l1", t.learn.assignment_id())),
                      mtc::v1::ERROR_CODE_UNAUTHENTICATED));
  EXPECT_TRUE(Refused(evil->Send(spoof("l1", t.learn.assignment_id())),
                      mtc::v1::ERROR_CODE_UNAUTHENTICATED));
  EXPECT_TRUE(Refused(evil->Send(spoof("evil-w", t.learn.assignment_id()))));
  EXPECT_TRUE(Refused(evil->Send(spoof("evil-w", made_up))));
  EXPECT_TRUE(Refused(evil->Send(spoof("evil-w", ""))));
  std::this_thread::sleep_for(300ms);  // six heartbeats: a redirect would show
  EXPECT_EQ(t.worker->trainings_started, 0) << "a spoofed ready made the job hand out work";
  EXPECT_FALSE(evil->Current().has_value());
  ExpectSame(before, Take(t.job), "after LearnerReady spoofs before the learner is ready");

  // Phase B: the real learner is ready; both workers train against it.
  ASSERT_TRUE(Acked(t.learner->Send(Ready("l1", t.job, t.learn.assignment_id()))));
  ASSERT_TRUE(Eventually([&] { return t.worker->trainings_started == 1; }));
  auto evil_train = evil->WaitFor([](const mtc::v1::Assignment& a) { return a.has_train(); });
  ASSERT_TRUE(evil_train.has_value()) << "the attacker's worker is a worker of the job too";
  EXPECT_EQ(evil_train->train().learner().transitions(), "tcp://127.0.0.1:1");
  const Counters c0 = Count("l1");
  EXPECT_TRUE(Refused(anon->Send(spoof("l1", t.learn.assignment_id())),
                      mtc::v1::ERROR_CODE_UNAUTHENTICATED));
  EXPECT_TRUE(Refused(evil->Send(spoof("l1", t.learn.assignment_id())),
                      mtc::v1::ERROR_CODE_UNAUTHENTICATED));
  EXPECT_TRUE(Refused(evil->Send(spoof("evil-w", t.learn.assignment_id()))));
  EXPECT_TRUE(Refused(evil->Send(spoof("evil-w", made_up))));
  // Its own, current train assignment: not a learner's.
  EXPECT_TRUE(Refused(evil->Send(spoof("evil-w", evil_train->assignment_id())),
                      mtc::v1::ERROR_CODE_INVALID_ARGUMENT));
  std::this_thread::sleep_for(300ms);
  EXPECT_EQ(Count("l1").refused_member - c0.refused_member, 2u);
  EXPECT_EQ(t.worker->trainings_started, 1) << "the worker was re-assigned";
  EXPECT_EQ(t.worker->Endpoints(), std::set<std::string>{"tcp://127.0.0.1:1"});
  auto evil_now = evil->Current();
  ASSERT_TRUE(evil_now.has_value());
  EXPECT_EQ(evil_now->assignment_id(), evil_train->assignment_id());
  EXPECT_EQ(evil_now->train().learner().transitions(), "tcp://127.0.0.1:1");
  EXPECT_EQ(Get(t.job).state(), mtc::v1::JOB_STATE_RUNNING);

  // Phase C: the learner writes its policy and finishes; the job succeeds.
  const std::string dir = t.learn.learn().artifact_dir();
  ASSERT_TRUE(mtc::WriteFileAtomic(dir + "/policy.pb", PolicyBytes(42)).ok());
  auto done = Progress("l1", t.job, t.learn.assignment_id(), 42);
  done.set_policy_path(dir + "/policy.pb");
  EXPECT_TRUE(Acked(t.learner->Send(done)));
  mtc::v1::Release rel;
  rel.set_member_id("l1");
  rel.set_job_id(t.job);
  rel.set_assignment_id(t.learn.assignment_id());
  EXPECT_TRUE(Acked(t.learner->Send(rel)));
  auto st = WaitDone(t.job);
  EXPECT_EQ(st.state(), mtc::v1::JOB_STATE_SUCCEEDED) << st.reason();
  EXPECT_EQ(Download(t.job, "policy"), PolicyBytes(42));
  EXPECT_TRUE(Eventually([&] { return t.worker->tasks_run == 1; })) << "training stopped";
  EXPECT_EQ(t.worker->Endpoints(), std::set<std::string>{"tcp://127.0.0.1:1"});
  const JobSnapshot end = Take(t.job);
  for (const auto& e : end.event_text) {
    EXPECT_EQ(e.find("192.0.2.66"), std::string::npos) << e;
  }
}

// 4. EvalResults for a finished eval job from a freshly registered member
// (no assignment id, a made-up one), for a job that does not exist, and under
// the id of the worker that ran the job (no token): refused; the finished
// job's results and everything else stay byte-identical; nothing is stored
// for the nonexistent job.
TEST_F(SecurityTest, EvalResultsWithoutTheAssignmentAreRefused) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  FakeMember* w1 = AddWorker("w1");
  const std::string job = Submit(EvalJob({"notl", "tl"}));
  auto st = WaitDone(job);
  ASSERT_EQ(st.state(), mtc::v1::JOB_STATE_SUCCEEDED) << st.reason();
  ASSERT_EQ(w1->tasks_run, 4);
  const std::string key = "i1-1000|notl|0.00|0";
  Pause();
  auto keys = server_->store().ResultKeys(job);
  Resume();
  ASSERT_NE(std::find(keys.begin(), keys.end(), key), keys.end()) << "a real task key";
  const JobSnapshot before = Take(job);
  ASSERT_EQ(Results(job).report().episodes_size(), 4);

  Peer* evil = AddPeer("evil-w");
  ASSERT_TRUE(evil->Register(mtc::v1::MEMBER_ROLE_WORKER).ok());
  const std::string nojob = "job-424242";
  const std::string made_up = "a3-" + server_->incarnation() + "-00000000deadbeef";
  const Counters c0 = Count("evil-w");
  int sent = 0;
  for (const std::string& job_id : {job, nojob}) {
    for (const std::string& assignment : {std::string(), made_up}) {
      mtc::v1::EvalResult r;
      r.set_member_id("evil-w");
      r.set_job_id(job_id);
      r.set_task_key(key);
      r.set_assignment_id(assignment);
      r.mutable_metrics()->set_scenario_id("i1-1000");
      r.mutable_metrics()->set_method("notl");
      r.mutable_metrics()->set_throughput_rate(0.999);
      r.mutable_metrics()->set_avg_wait_s(0.001);
      EXPECT_TRUE(Refused(evil->Send(r))) << job_id << " / '" << assignment << "'";
      ++sent;
    }
  }
  // Under the id of the worker that ran the job, without its token.
  mtc::v1::EvalResult r;
  r.set_member_id("w1");
  r.set_job_id(job);
  r.set_task_key(key);
  r.mutable_metrics()->set_throughput_rate(0.999);
  EXPECT_TRUE(Refused(evil->Send(r), mtc::v1::ERROR_CODE_UNAUTHENTICATED));
  Peer* anon = AddPeer("anon");
  EXPECT_TRUE(Refused(anon->Send(r), mtc::v1::ERROR_CODE_UNAUTHENTICATED));

  ExpectSame(before, Take(job), "after EvalResults without an assignment");
  const Counters c1 = Count("evil-w");
  EXPECT_EQ((c1.refused_member - c0.refused_member) + (c1.stale - c0.stale),
            static_cast<uint64_t>(sent));
  EXPECT_GE(Count("w1").refused_member, 2u);
  Pause();
  EXPECT_TRUE(server_->store().Results(nojob).empty()) << "rows for a job that does not exist";
  EXPECT_TRUE(server_->store().ResultKeys(nojob).empty());
  EXPECT_FALSE(server_->store().GetJob(nojob).ok());
  EXPECT_EQ(server_->store().ListJobs(0).size(), 1u);
  Resume();
  const auto results = Results(job);
  for (const auto& ep : results.report().episodes()) {
    EXPECT_NE(ep.throughput_rate(), 0.999) << ep.ShortDebugString();
  }
}

// 5. Register under the id of a live member is refused (no takeover, no
// token handed out); the live member keeps working and the job completes.
// Once that member is gone (missed heartbeats) the id is free again.
TEST_F(SecurityTest, RegisterCannotTakeOverALiveMember) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  FakeMember* w1 = AddWorker("w1");
  mtc::v1::SubmitJob s = EvalJob({"notl", "tl"});
  s.mutable_eval()->set_repeats(3);  // 12 episodes, one per assignment
  const std::string job = Submit(s);
  ASSERT_TRUE(Eventually([&] { return w1->tasks_run >= 1; })) << "w1 is working";
  Peer* thief = AddPeer("w1");
  for (auto role : {mtc::v1::MEMBER_ROLE_WORKER, mtc::v1::MEMBER_ROLE_LEARNER}) {
    EXPECT_TRUE(Refused(thief->SendRegister(role), mtc::v1::ERROR_CODE_INVALID_ARGUMENT));
  }
  // Without a token the thief cannot even heartbeat as w1.
  auto hb = thief->Send(thief->MakeHeartbeat());
  EXPECT_TRUE(Refused(hb, mtc::v1::ERROR_CODE_UNAUTHENTICATED));
  auto st = WaitDone(job);
  EXPECT_EQ(st.state(), mtc::v1::JOB_STATE_SUCCEEDED) << st.reason();
  EXPECT_EQ(w1->tasks_run, 12) << "w1 ran every episode";
  EXPECT_EQ(Results(job).report().episodes_size(), 12);
  EXPECT_EQ(Count("w1").refused_member, 3u);

  // w1 goes away; after `liveness` missed heartbeats the id can be taken.
  members_.clear();
  EXPECT_TRUE(Eventually([&] { return thief->Register(mtc::v1::MEMBER_ROLE_WORKER).ok(); }, 5s))
      << "the id of a dead member is free";
  EXPECT_FALSE(thief->session.empty());
}

// 6. Heartbeats naming another member (no token, the sender's own token, a
// forged one) are refused and reveal nothing of its assignment; they do not
// keep a silent member alive either.
TEST_F(SecurityTest, HeartbeatForAnotherMemberRevealsNothing) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Peer* victim = AddPeer("victim");
  ASSERT_TRUE(victim->Register(mtc::v1::MEMBER_ROLE_WORKER).ok());
  victim->StartHeartbeats();
  const std::string job = Submit(EvalJob({"notl", "tl"}, /*workers=*/1));
  auto a = victim->WaitFor([](const mtc::v1::Assignment& x) { return x.has_eval(); });
  ASSERT_TRUE(a.has_value());
  const JobSnapshot before = Take(job);

  Peer* anon = AddPeer("anon");
  Peer* evil = AddPeer("evil");
  ASSERT_TRUE(evil->Register(mtc::v1::MEMBER_ROLE_WORKER).ok());
  Peer* forged = AddPeer("forged");
  forged->rc.set_session(std::string(32, '0'));
  const Counters c0 = Count("victim");
  mtc::v1::Heartbeat hb;
  hb.set_member_id("victim");
  hb.set_job_id(job);
  hb.set_state("running");
  for (Peer* p : {anon, evil, forged}) {
    auto env = p->Send(hb);
    EXPECT_TRUE(Refused(env, mtc::v1::ERROR_CODE_UNAUTHENTICATED)) << p->id;
    ASSERT_TRUE(env.ok());
    const std::string wire = env->SerializeAsString();
    EXPECT_EQ(wire.find(a->assignment_id()), std::string::npos) << "assignment id leaked";
    EXPECT_EQ(wire.find(a->eval().tasks(0).task_key()), std::string::npos) << "task leaked";
    EXPECT_EQ(wire.find(victim->session), std::string::npos) << "token leaked";
  }
  EXPECT_EQ(Count("victim").refused_member - c0.refused_member, 3u);
  // The evil member's own heartbeat shows it nothing either (workers = 1).
  auto own = evil->Send(evil->MakeHeartbeat());
  ASSERT_TRUE(own.ok());
  mtc::v1::HeartbeatReply own_reply;
  ASSERT_TRUE(mtc::transport::Unpack(*own, &own_reply).ok());
  EXPECT_TRUE(own_reply.assignment().assignment_id().empty());
  // An unknown member is told so, and nothing else.
  Peer* ghost = AddPeer("ghost");
  auto unknown = ghost->Send(ghost->MakeHeartbeat());
  ASSERT_TRUE(unknown.ok());
  mtc::v1::HeartbeatReply unknown_reply;
  ASSERT_TRUE(mtc::transport::Unpack(*unknown, &unknown_reply).ok());
  EXPECT_TRUE(unknown_reply.unknown_member());
  EXPECT_FALSE(unknown_reply.has_assignment());
  // Control: the victim's own heartbeat does show its assignment.
  auto mine = victim->Send(victim->MakeHeartbeat());
  ASSERT_TRUE(mine.ok());
  mtc::v1::HeartbeatReply mine_reply;
  ASSERT_TRUE(mtc::transport::Unpack(*mine, &mine_reply).ok());
  EXPECT_EQ(mine_reply.assignment().assignment_id(), a->assignment_id());
  ExpectSame(before, Take(job), "after spoofed heartbeats");

  // The victim falls silent; spoofed heartbeats do not keep it alive.
  victim->StopHeartbeats();
  const auto until = std::chrono::steady_clock::now() + 900ms;  // liveness is 500 ms
  int spoofed = 0;
  while (std::chrono::steady_clock::now() < until) {
    (void)anon->Send(hb);
    ++spoofed;
    std::this_thread::sleep_for(20ms);
  }
  auto late = victim->Send(victim->MakeHeartbeat());
  ASSERT_TRUE(late.ok());
  mtc::v1::HeartbeatReply late_reply;
  ASSERT_TRUE(mtc::transport::Unpack(*late, &late_reply).ok()) << late->ShortDebugString();
  EXPECT_TRUE(late_reply.unknown_member()) << "declared dead despite " << spoofed << " spoofs";
}

// 7. A legitimate worker played by hand: its EvalResult is accepted; once the
// assignment is gone (released, then the job finished) the same result
// replayed, exactly or with other numbers, is refused and changes nothing.
TEST_F(SecurityTest, ReplayedEvalResultIsRefused) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Peer* hw = AddPeer("hw");
  ASSERT_TRUE(hw->Register(mtc::v1::MEMBER_ROLE_WORKER).ok());
  EXPECT_FALSE(hw->session.empty());
  EXPECT_EQ(hw->incarnation, server_->incarnation());
  hw->StartHeartbeats();
  const std::string job = Submit(EvalJob({"notl"}));  // 2 episodes: i1 and r1
  auto a1 = hw->WaitFor([](const mtc::v1::Assignment& x) { return x.has_eval(); });
  ASSERT_TRUE(a1.has_value());
  ASSERT_EQ(a1->eval().tasks_size(), 1);
  // a<seq>-<incarnation>-<random hex>, and the incarnation is set.
  EXPECT_EQ(a1->incarnation(), server_->incarnation());
  EXPECT_EQ(a1->assignment_id().rfind("a", 0), 0u);
  EXPECT_NE(a1->assignment_id().find("-" + server_->incarnation() + "-"), std::string::npos)
      << a1->assignment_id();
  EXPECT_GE(a1->assignment_id().size(), 2 + server_->incarnation().size() + 16);
  auto result_for = [&](const mtc::v1::Assignment& a, double throughput) {
    const auto& task = a.eval().tasks(0);
    mtc::v1::EvalResult r;
    r.set_member_id("hw");
    r.set_job_id(a.job_id());
    r.set_task_key(task.task_key());
    r.set_assignment_id(a.assignment_id());
    auto* m = r.mutable_metrics();
    m->set_scenario_id(task.scenario_id());
    m->set_method(task.method());
    m->set_seed(task.seed());
    m->set_throughput_rate(throughput);
    m->set_avg_wait_s(100);
    return r;
  };
  const mtc::v1::EvalResult r1 = result_for(*a1, 0.005);
  ASSERT_TRUE(Acked(hw->Send(r1)));
  mtc::v1::Release rel;
  rel.set_member_id("hw");
  rel.set_job_id(job);
  rel.set_assignment_id(a1->assignment_id());
  ASSERT_TRUE(Acked(hw->Send(rel)));
  auto a2 = hw->WaitFor([&](const mtc::v1::Assignment& x) {
    return x.has_eval() && x.assignment_id() != a1->assignment_id();
  });
  ASSERT_TRUE(a2.has_value()) << "the second episode";
  EXPECT_NE(a2->eval().tasks(0).task_key(), a1->eval().tasks(0).task_key());
  const JobSnapshot mid = Take(job);
  ASSERT_EQ(Results(job).report().episodes_size(), 1);

  // Replays while the job runs and hw holds its next assignment.
  const Counters c0 = Count("hw");
  EXPECT_TRUE(Refused(hw->Send(r1)));  // exact replay
  mtc::v1::EvalResult tampered = result_for(*a1, 0.5);
  EXPECT_TRUE(Refused(hw->Send(tampered)));
  // The current assignment id with the old task: not a task of it.
  tampered.set_assignment_id(a2->assignment_id());
  EXPECT_TRUE(Refused(hw->Send(tampered), mtc::v1::ERROR_CODE_INVALID_ARGUMENT));
  const Counters c1 = Count("hw");
  EXPECT_EQ((c1.refused_member - c0.refused_member) + (c1.stale - c0.stale), 3u);
  // The server notes refused stale reports in the member's job: those events
  // are the only change allowed.
  ExpectSame(mid, Take(job), "after replays while the job runs", /*allow_stale_notices=*/true);

  // The second episode, then the job ends; replays are still refused.
  const mtc::v1::EvalResult r2 = result_for(*a2, 0.007);
  ASSERT_TRUE(Acked(hw->Send(r2)));
  rel.set_assignment_id(a2->assignment_id());
  ASSERT_TRUE(Acked(hw->Send(rel)));
  auto st = WaitDone(job);
  ASSERT_EQ(st.state(), mtc::v1::JOB_STATE_SUCCEEDED) << st.reason();
  const JobSnapshot done = Take(job);
  for (const auto* r : {&r1, &r2}) EXPECT_TRUE(Refused(hw->Send(*r)));
  EXPECT_TRUE(Refused(hw->Send(result_for(*a2, 0.9))));
  ExpectSame(done, Take(job), "after replays once the job finished");
  std::set<double> thr;
  const auto results = Results(job);
  for (const auto& ep : results.report().episodes()) thr.insert(ep.throughput_rate());
  EXPECT_EQ(thr, (std::set<double>{0.005, 0.007}));
}

// 8. A worker with a real eval assignment answering tasks that are not in it
// (a forged periodic-tl or periodic key, the job's other episode, variants
// of its own key): refused, nothing stored; its own task is accepted.
TEST_F(SecurityTest, TaskKeyOutsideTheAssignmentIsRefused) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Peer* hw = AddPeer("hw");
  ASSERT_TRUE(hw->Register(mtc::v1::MEMBER_ROLE_WORKER).ok());
  hw->StartHeartbeats();
  const std::string job = Submit(EvalJob({"notl"}, /*workers=*/1));
  auto a = hw->WaitFor([](const mtc::v1::Assignment& x) { return x.has_eval(); });
  ASSERT_TRUE(a.has_value());
  const std::string mine = a->eval().tasks(0).task_key();
  const std::string scenario = a->eval().tasks(0).scenario_id();
  const std::string other =
      (scenario == "i1-1000" ? "r1-1000" : "i1-1000") + mine.substr(mine.find('|'));
  const JobSnapshot before = Take(job);
  ASSERT_EQ(Results(job).report().episodes_size(), 0);
  const Counters c0 = Count("hw");
  const std::vector<std::string> forged = {"periodic-tl|" + scenario + "|0",
                                           "periodic|100|" + scenario + "|1.00|0",
                                           other,
                                           mine + "x",
                                           mine.substr(0, mine.size() - 1),
                                           " " + mine,
                                           ""};
  for (const auto& key : forged) {
    mtc::v1::EvalResult r;
    r.set_member_id("hw");
    r.set_job_id(job);
    r.set_assignment_id(a->assignment_id());
    r.set_task_key(key);
    r.mutable_metrics()->set_scenario_id(scenario);
    r.mutable_metrics()->set_method("tl");
    r.mutable_metrics()->set_throughput_rate(0.9);
    EXPECT_TRUE(Refused(hw->Send(r), mtc::v1::ERROR_CODE_INVALID_ARGUMENT)) << key;
  }
  ExpectSame(before, Take(job), "after EvalResults for tasks outside the assignment");
  EXPECT_EQ(Count("hw").refused_member - c0.refused_member, forged.size());
  Pause();
  EXPECT_TRUE(server_->store().ResultKeys(job).empty());
  Resume();

  // Control: its own task is taken (as the task says, whatever the report).
  mtc::v1::EvalResult r;
  r.set_member_id("hw");
  r.set_job_id(job);
  r.set_assignment_id(a->assignment_id());
  r.set_task_key(mine);
  r.mutable_metrics()->set_scenario_id("r9-forged");
  r.mutable_metrics()->set_method("tl");
  r.mutable_metrics()->set_throughput_rate(0.004);
  EXPECT_TRUE(Acked(hw->Send(r)));
  auto res = Results(job);
  ASSERT_EQ(res.report().episodes_size(), 1);
  EXPECT_EQ(res.report().episodes(0).scenario_id(), scenario);
  EXPECT_EQ(res.report().episodes(0).method(), "notl");
}

// 9. Oversized multipart requests from a raw DEALER: more than 4 frames, more
// than 16 MiB in all (each frame under the per-frame limit), one frame over
// it. The valid envelope is the last frame, so a server that read only the
// last frame would answer it: it must answer MALFORMED instead, and go on
// serving on both APIs.
TEST_F(SecurityTest, OversizedMultipartIsRefusedAndServingGoesOn) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  const mtc::v1::Heartbeat ghost = [] {
    mtc::v1::Heartbeat hb;
    hb.set_member_id("ghost");
    return hb;
  }();
  auto exchange = [&](const std::string& endpoint, const std::vector<std::string>& frames,
                      std::chrono::milliseconds wait) -> std::optional<mtc::v1::Envelope> {
    zmq::socket_t dealer(ctx_, zmq::socket_type::dealer);
    dealer.set(zmq::sockopt::linger, 0);
    dealer.connect(endpoint);
    for (size_t i = 0; i < frames.size(); ++i) {
      (void)dealer.send(zmq::buffer(frames[i]),
                        i + 1 < frames.size() ? zmq::send_flags::sndmore : zmq::send_flags::none);
    }
    zmq::pollitem_t item{dealer.handle(), 0, ZMQ_POLLIN, 0};
    zmq::poll(&item, 1, wait);
    if (!(item.revents & ZMQ_POLLIN)) return std::nullopt;
    std::vector<zmq::message_t> reply;
    (void)zmq::recv_multipart(dealer, std::back_inserter(reply));
    if (reply.empty()) return std::nullopt;
    auto env = mtc::transport::Decode(reply.back().data(), reply.back().size());
    if (!env.ok()) return std::nullopt;
    return *env;
  };
  auto still_serving = [&] {
    // A fresh request client on each API.
    mtc::transport::RequestClient c(ctx_, server_->cluster_endpoint(), "after");
    mtc::v1::HeartbeatReply r;
    auto st = c.Call(ghost, &r, 3000ms);
    EXPECT_TRUE(st.ok()) << st.ToString();
    EXPECT_TRUE(r.unknown_member());
    mtc::v1::ListJobs q;
    mtc::v1::ListJobsReply jobs;
    EXPECT_TRUE(client_->Call(q, &jobs, 3000ms).ok());
  };
  const std::string env = mtc::transport::Encode(ghost, 7, "raw");
  // Control: the same envelope as a normal request is answered.
  auto normal = exchange(server_->cluster_endpoint(), {"", env}, 3000ms);
  ASSERT_TRUE(normal.has_value());
  EXPECT_EQ(normal->payload_type(), "mtc.v1.HeartbeatReply");

  // Each case's frames, "ENV" standing for a valid request envelope of the
  // API (a Heartbeat on the cluster API, a ListJobs on the client API).
  const std::string mib8(8u << 20, 'x'), mib9(9u << 20, 'y'), mib17(17u << 20, 'z');
  enum Want { kMalformed, kDropped, kServed };
  struct Case {
    const char* what;
    std::vector<std::string> frames;
    Want want;
  };
  const std::vector<Case> cases = {
      {"6 frames", {"", "x", "x", "x", "x", "ENV"}, kMalformed},
      {"4 frames (5 with the routing id)", {"", "x", "x", "ENV"}, kMalformed},
      {"18 MiB in 3 frames (4 with the routing id)", {mib9, mib9, "ENV"}, kMalformed},
      {"just over 16 MiB in 3 frames", {mib8, mib8, "ENV"}, kMalformed},
      {"one frame of 17 MiB (over the per-frame limit)", {"", mib17, "ENV"}, kDropped},
      {"15 MiB in 3 frames (within both limits)", {mib8, std::string(7u << 20, 'w'), "ENV"},
       kServed},
  };
  mtc::v1::ListJobs list;
  const std::map<std::string, std::pair<std::string, std::string>> apis = {
      {server_->cluster_endpoint(), {env, "mtc.v1.HeartbeatReply"}},
      {server_->client_endpoint(), {mtc::transport::Encode(list, 8, "raw"), "mtc.v1.ListJobsReply"}},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.what);
    for (const auto& [endpoint, request] : apis) {
      std::vector<std::string> frames = c.frames;
      for (auto& f : frames) {
        if (f == "ENV") f = request.first;
      }
      auto reply = exchange(endpoint, frames, c.want == kDropped ? 500ms : 5000ms);
      if (c.want == kMalformed) {
        ASSERT_TRUE(reply.has_value()) << endpoint << ": no reply";
        EXPECT_TRUE(reply->has_error()) << endpoint << " answered " << reply->payload_type();
        EXPECT_EQ(reply->error().code(), mtc::v1::ERROR_CODE_MALFORMED)
            << reply->error().message();
        EXPECT_NE(reply->error().message().find("exceeds the limit"), std::string::npos)
            << reply->error().message();
        // It names the request (read from the envelope's first bytes).
        EXPECT_EQ(reply->request_id(), endpoint == server_->cluster_endpoint() ? 7u : 8u);
      } else if (c.want == kServed) {
        ASSERT_TRUE(reply.has_value()) << endpoint << ": no reply";
        EXPECT_EQ(reply->payload_type(), request.second) << reply->ShortDebugString();
      } else if (reply) {
        EXPECT_TRUE(reply->has_error()) << endpoint << " answered " << reply->payload_type();
      }
      still_serving();
    }
  }
  // The normal request on a fresh socket.
  auto again = exchange(server_->cluster_endpoint(), {"", env}, 3000ms);
  ASSERT_TRUE(again.has_value());
  EXPECT_EQ(again->payload_type(), "mtc.v1.HeartbeatReply");
}

// 10. A second server on the same MTC_HOME is refused, naming the holder's
// pid, and touches nothing; the first keeps serving; the home is free again
// once the first server is gone.
TEST_F(SecurityTest, SecondServerOnTheSameHomeIsRefused) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  const std::string json = ReadOr(home() + "/server.json");
  ASSERT_NE(json.find(server_->cluster_endpoint()), std::string::npos);
  EXPECT_EQ(ReadOr(home() + "/server.lock"), std::to_string(getpid()) + "\n");
  const std::string pid = "(pid " + std::to_string(getpid());
  for (int attempt = 0; attempt < 2; ++attempt) {
    auto second = MakeServer(Options());
    auto st = second->Init();
    EXPECT_EQ(st.code(), mtc::StatusCode::kFailedPrecondition) << st.ToString();
    EXPECT_NE(st.message().find("in use by another mtc-server " + pid), std::string::npos)
        << st.ToString();
    auto lock = second->LockHome();
    EXPECT_EQ(lock.code(), mtc::StatusCode::kFailedPrecondition) << lock.ToString();
    EXPECT_NE(lock.message().find(pid), std::string::npos) << lock.ToString();
    // Destroying the refused server releases nothing of the first's (a
    // second attempt is refused too).
  }
  EXPECT_EQ(ReadOr(home() + "/server.json"), json) << "the refused server wrote server.json";
  // The first serves on.
  AddWorker("w1");
  const std::string job = Submit(EvalJob({"notl"}));
  auto st = WaitDone(job);
  EXPECT_EQ(st.state(), mtc::v1::JOB_STATE_SUCCEEDED) << st.reason();
  members_.clear();
  StopServer();
  // The home is free once the first server is gone.
  auto third = MakeServer(Options());
  auto init = third->Init();
  EXPECT_TRUE(init.ok()) << init.ToString();
}

// 11. Damaged job stores: 0 bytes, zeroed, page-corrupted, truncated, not
// SQLite, SQLite without the jobs table. JobStore::Open refuses each with
// DataLoss naming the path and "damaged" and leaves the file byte-identical
// (beside a WAL-mode file SQLite's read-only check leaves an empty -wal and a
// -shm; nothing else appears); with replace_damaged the file is moved aside
// to <path>.damaged-<unix s> unchanged and a new empty store works. Intact
// stores are opened as they are, in both modes, and so is one with a hot WAL
// (what a server killed -9 leaves). Server::Init applies it.
TEST_F(SecurityTest, DamagedStoreIsRefusedAndLeftAsItIs) {
  using mtc::server::JobStore;
  const fs::path dir = root_ / "stores";
  fs::create_directories(dir);
  const std::string real_path = (dir / "real.sqlite").string();
  {
    auto store = JobStore::Open(real_path);
    ASSERT_TRUE(store.ok()) << store.status().ToString();
    for (int i = 0; i < 6; ++i) {
      mtc::v1::SubmitJob s;
      s.mutable_train()->set_name("job " + std::to_string(i) + std::string(300, 'n'));
      s.mutable_train()->set_max_updates(10);
      auto job = (*store)->CreateJob(s, 1000 + i);
      ASSERT_TRUE(job.ok());
      for (int k = 0; k < 40; ++k) {
        mtc::v1::JobEvent e;
        e.set_job_id(job->job_id());
        e.set_message("event " + std::to_string(k) + std::string(100, 'e'));
        ASSERT_TRUE((*store)->AppendEvent(e).ok());
        mtc::v1::EpisodeMetrics m;
        m.set_scenario_id("i1-1000");
        m.set_throughput_rate(k);
        ASSERT_TRUE((*store)->PutResult(job->job_id(), "key" + std::to_string(k), m).ok());
      }
      ASSERT_TRUE((*store)->PutArtifact(job->job_id(), "policy", "/x/policy.pb").ok());
    }
    // What a server killed -9 leaves: the database with its hot WAL (the
    // last transactions are only in jobs.sqlite-wal). Not damage.
    ASSERT_TRUE(fs::exists(real_path + "-wal"));
    for (const char* ext : {"", "-wal", "-shm"}) {
      if (fs::exists(real_path + ext)) {
        fs::copy_file(real_path + ext, (dir / "crashed.sqlite").string() + ext);
      }
    }
  }
  {
    auto crashed = JobStore::Open((dir / "crashed.sqlite").string());
    ASSERT_TRUE(crashed.ok()) << "a store with a hot WAL was refused: "
                              << crashed.status().ToString();
    EXPECT_EQ((*crashed)->ListJobs(0).size(), 6u);
    EXPECT_EQ((*crashed)->Events("job-6", 0, 1000).size(), 40u);
  }
  for (const auto& e : fs::directory_iterator(dir)) {
    EXPECT_EQ(e.path().filename().string().find("crashed.sqlite.damaged-"), std::string::npos);
  }
  for (const char* ext : {"", "-wal", "-shm"}) fs::remove((dir / "crashed.sqlite").string() + ext);
  const std::string real = ReadOr(real_path);
  ASSERT_GE(real.size(), 8u * 4096) << "a store of several pages";
  ASSERT_FALSE(fs::exists(real_path + "-wal")) << "closed stores are self-contained";
  std::string corrupted = real;
  std::mt19937 rng(14);
  for (size_t i = 4096; i < 3 * 4096; ++i) corrupted[i] = static_cast<char>(rng());
  std::string no_jobs;
  {
    const std::string p = (dir / "other.sqlite").string();
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(p.c_str(), &db), SQLITE_OK);
    ASSERT_EQ(sqlite3_exec(db, "CREATE TABLE other(x); INSERT INTO other VALUES (1);", nullptr,
                           nullptr, nullptr),
              SQLITE_OK);
    sqlite3_close(db);
    no_jobs = ReadOr(p);
    fs::remove(p);
  }
  std::string text;
  for (int i = 0; i < 200; ++i) text += "this is not a database\n";
  const std::vector<std::pair<std::string, std::string>> damaged = {
      {"empty", ""},
      {"zeroed", std::string(real.size(), '\0')},
      {"page-corrupted", corrupted},
      {"truncated", real.substr(0, real.size() / 2)},
      {"not-sqlite", text},
      {"no-jobs-table", no_jobs},
  };
  auto listing = [&] {
    std::set<std::string> names;
    for (const auto& e : fs::directory_iterator(dir)) names.insert(e.path().filename().string());
    return names;
  };
  for (const auto& [name, bytes] : damaged) {
    SCOPED_TRACE(name);
    const std::string path = (dir / (name + ".sqlite")).string();
    ASSERT_TRUE(mtc::WriteFileAtomic(path, bytes).ok());
    const auto files = listing();
    auto refused = JobStore::Open(path);
    ASSERT_FALSE(refused.ok()) << "a damaged store was opened";
    EXPECT_EQ(refused.status().code(), mtc::StatusCode::kDataLoss);
    EXPECT_NE(refused.status().message().find(path), std::string::npos)
        << refused.status().message();
    EXPECT_NE(refused.status().message().find("damaged"), std::string::npos)
        << refused.status().message();
    EXPECT_TRUE(ReadOr(path) == bytes) << "the refused file was changed";
    // SQLite's read-only check of a file with a WAL-mode header creates an
    // empty -wal and a -shm beside it (nothing else may appear; the file
    // itself is unchanged, checked above).
    auto now = listing();
    for (const char* ext : {"-wal", "-shm"}) {
      const std::string side = name + ".sqlite" + ext;
      if (!files.count(side) && now.erase(side) && std::string(ext) == "-wal") {
        EXPECT_EQ(fs::file_size(dir / side), 0u) << side;
      }
    }
    EXPECT_EQ(now, files) << "files appeared beside the refused store";

    const int64_t t0 = std::chrono::duration_cast<std::chrono::seconds>(
                           std::chrono::system_clock::now().time_since_epoch())
                           .count();
    {
    auto replaced = JobStore::Open(path, /*replace_damaged=*/true);
    ASSERT_TRUE(replaced.ok()) << replaced.status().ToString();
    std::string aside;
    for (const auto& f : listing()) {
      const std::string prefix = name + ".sqlite.damaged-";
      if (f.rfind(prefix, 0) == 0 &&
          f.find_first_not_of("0123456789", prefix.size()) == std::string::npos) {
        aside = f;
      }
    }
    ASSERT_FALSE(aside.empty()) << "moved aside";
    const std::string stamp = aside.substr((name + ".sqlite.damaged-").size());
    ASSERT_FALSE(stamp.empty());
    EXPECT_EQ(stamp.find_first_not_of("0123456789"), std::string::npos) << aside;
    EXPECT_LE(std::abs(std::stoll(stamp) - t0), 5) << aside;
    EXPECT_TRUE(ReadOr((dir / aside).string()) == bytes) << "moved aside unchanged";
    EXPECT_TRUE((*replaced)->ListJobs(0).empty()) << "a new, empty store";
    mtc::v1::SubmitJob s;
    s.mutable_train()->set_max_updates(1);
    ASSERT_TRUE((*replaced)->CreateJob(s, 1).ok());
    }  // closed
    auto reopened = JobStore::Open(path);
    ASSERT_TRUE(reopened.ok()) << reopened.status().ToString();
    EXPECT_EQ((*reopened)->ListJobs(0).size(), 1u);
  }
  // Intact stores are taken as they are, also with replace_damaged.
  for (bool replace : {false, true}) {
    const std::string path = (dir / ("intact-" + std::to_string(replace) + ".sqlite")).string();
    ASSERT_TRUE(mtc::WriteFileAtomic(path, real).ok());
    {
      auto store = JobStore::Open(path, replace);
      ASSERT_TRUE(store.ok()) << store.status().ToString();
      EXPECT_EQ((*store)->ListJobs(0).size(), 6u);
      EXPECT_EQ((*store)->Events("job-1", 0, 1000).size(), 40u);
    }
    for (const auto& f : listing()) {
      EXPECT_EQ(f.find("intact-" + std::to_string(replace) + ".sqlite.damaged-"),
                std::string::npos)
          << f;
    }
  }
  // Through the server: a 0-byte MTC_HOME/jobs.sqlite stops Init, and
  // --init (ServerOptions::init_store) moves it aside.
  fs::create_directories(home());
  const std::string jobs = home() + "/jobs.sqlite";
  ASSERT_TRUE(mtc::WriteFileAtomic(jobs, "").ok());
  {
    auto s = MakeServer(Options());
    auto st = s->Init();
    EXPECT_EQ(st.code(), mtc::StatusCode::kDataLoss) << st.ToString();
    EXPECT_NE(st.message().find(jobs), std::string::npos) << st.ToString();
  }
  EXPECT_EQ(fs::file_size(jobs), 0u);
  auto opt = Options();
  opt.init_store = true;
  auto s = MakeServer(opt);
  auto st = s->Init();
  EXPECT_TRUE(st.ok()) << st.ToString();
  bool moved = false;
  for (const auto& e : fs::directory_iterator(home())) {
    moved |= e.path().filename().string().rfind("jobs.sqlite.damaged-", 0) == 0;
  }
  EXPECT_TRUE(moved);
  EXPECT_GT(fs::file_size(jobs), 0u) << "a new store";
}

// 12. Eval methods naming files: only regular files inside the policy
// directories (symlinks resolved) of at most 64 MiB; /etc/passwd, /dev/zero,
// traversal, symlinks (file and directory) out of the policy dir, a huge
// file are refused at SubmitJob with INVALID_ARGUMENT, and the refusal reads
// the same for an existing and a missing file outside; nothing is stored. A
// policy inside the dir is accepted and evaluated.
TEST_F(SecurityTest, PolicyFilesOutsideThePolicyDirsAreRefused) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  const fs::path policies = fs::path(home()) / "policies";
  fs::create_directories(policies);
  ASSERT_TRUE(mtc::WriteFileAtomic((policies / "good.pb").string(), PolicyBytes(3)).ok());
  const std::string outside = (root_ / "outside.pb").string();
  ASSERT_TRUE(mtc::WriteFileAtomic(outside, PolicyBytes(4)).ok());
  fs::create_symlink("/etc/passwd", policies / "passwd.pb");
  fs::create_symlink(outside, policies / "outside-link.pb");
  fs::create_symlink(root_, policies / "dir-link");
  {
    std::ofstream huge(policies / "huge.pb");
  }
  fs::resize_file(policies / "huge.pb", (64ull << 20) + 1);  // sparse
  const std::vector<std::string> refused = {
      "/etc/passwd",
      "/etc/shadow",
      "/dev/zero",
      "/proc/self/environ",
      (policies / "passwd.pb").string(),
      (policies / "outside-link.pb").string(),
      (policies / "dir-link" / "outside.pb").string(),
      (policies / ".." / "jobs.sqlite").string(),
      policies.string(),
      outside,
      "../../../../../../../etc/passwd",
      (policies / "huge.pb").string(),
  };
  for (const auto& method : refused) {
    mtc::v1::SubmitJobReply reply;
    auto st = client_->Call(EvalJob({"notl", method}), &reply, 3000ms);
    EXPECT_EQ(st.code(), mtc::StatusCode::kInvalidArgument) << method << ": " << st.ToString();
    EXPECT_NE(st.message().find("methods[1]"), std::string::npos) << st.ToString();
    EXPECT_TRUE(reply.job_id().empty());
  }
  // The same answer for a file that exists and one that does not.
  auto message_for = [&](const std::string& method) {
    mtc::v1::SubmitJobReply reply;
    auto st = client_->Call(EvalJob({method}), &reply, 3000ms);
    std::string m = st.message();
    for (size_t at; (at = m.find(method)) != std::string::npos;) m.replace(at, method.size(), "<m>");
    return std::to_string(static_cast<int>(st.code())) + " " + m;
  };
  EXPECT_EQ(message_for("/etc/passwd"), message_for("/etc/passwd-no-such-file"));
  EXPECT_EQ(message_for("/etc/passwd"), message_for("/no/such/dir/policy.pb"));
  EXPECT_EQ(message_for(outside), message_for((root_ / "missing.pb").string()));
  mtc::v1::ListJobs list;
  mtc::v1::ListJobsReply jobs;
  ASSERT_TRUE(client_->Call(list, &jobs, 3000ms).ok());
  EXPECT_EQ(jobs.jobs_size(), 0) << "nothing stored for refused specs";

  // A policy inside the dir is accepted, and the worker reads it from there.
  AddWorker("w1");
  const std::string good = (policies / "good.pb").string();
  const std::string job = Submit(EvalJob({good}));
  ASSERT_FALSE(job.empty());
  auto st = WaitDone(job);
  ASSERT_EQ(st.state(), mtc::v1::JOB_STATE_SUCCEEDED) << st.reason();
  auto res = Results(job);
  ASSERT_EQ(res.report().episodes_size(), 4);  // 2 scenarios x 2 penetrations
  EXPECT_EQ(res.report().episodes(0).policy_ref(), fs::canonical(good).string());
}

// An eval job where more than half of the episodes failed ends FAILED; at
// exactly half it succeeds with the failures left out.
TEST_F(SecurityTest, EvalJobWithMostEpisodesFailedFails) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  std::atomic<int> mode{1};
  AddWorker("w1", [&mode](const mtc::v1::EvalTask& t) {
    if (mode == 1) return t.scenario_id() == "r1-1000";              // 2 of 4
    return !(t.scenario_id() == "i1-1000" && t.method() == "notl");  // 3 of 4
  });
  const std::string half = Submit(EvalJob({"notl", "tl"}));
  auto st = WaitDone(half);
  EXPECT_EQ(st.state(), mtc::v1::JOB_STATE_SUCCEEDED) << st.reason();
  EXPECT_NE(st.reason().find("2 of 4 episodes failed"), std::string::npos) << st.reason();
  EXPECT_NE(st.reason().find("r1-1000 notl 0% seed 0, r1-1000 tl 0% seed 0"), std::string::npos)
      << st.reason();
  mode = 2;
  const std::string most = Submit(EvalJob({"notl", "tl"}));
  st = WaitDone(most);
  EXPECT_EQ(st.state(), mtc::v1::JOB_STATE_FAILED) << st.reason();
  EXPECT_NE(st.reason().find("3 of 4 episodes failed"), std::string::npos) << st.reason();
  EXPECT_NE(st.reason().find("sumo crashed"), std::string::npos) << st.reason();
  members_.clear();  // before `mode` goes
}

// 14. A member of an earlier server incarnation: the server stops and a
// new one starts on the same home (the job resumes from the store). The old
// member's token and assignment mean nothing to the new server: its result
// is refused under the old token (unknown member) and, after it registers
// again, under the new token with the old assignment id (stale); the new
// assignment for the same task has another id, with the new incarnation.
TEST_F(SecurityTest, EarlierIncarnationIsRefusedAfterRestart) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Peer* old_peer = AddPeer("hw");
  ASSERT_TRUE(old_peer->Register(mtc::v1::MEMBER_ROLE_WORKER).ok());
  old_peer->StartHeartbeats();
  const std::string job = Submit(EvalJob({"notl"}));
  auto a1 = old_peer->WaitFor([](const mtc::v1::Assignment& x) { return x.has_eval(); });
  ASSERT_TRUE(a1.has_value());
  const std::string old_session = old_peer->session;
  const std::string old_incarnation = server_->incarnation();
  old_peer->StopHeartbeats();
  mtc::v1::EvalResult r;
  r.set_member_id("hw");
  r.set_job_id(job);
  r.set_task_key(a1->eval().tasks(0).task_key());
  r.set_assignment_id(a1->assignment_id());
  r.mutable_metrics()->set_throughput_rate(0.5);
  StopServer();
  ASSERT_NO_FATAL_FAILURE(StartServer());  // same home, new incarnation
  ASSERT_NE(server_->incarnation(), old_incarnation);
  // The old member, old token, old assignment: unknown to this server.
  Peer* again = AddPeer("hw");
  again->rc.set_session(old_session);
  EXPECT_TRUE(Refused(again->Send(r), mtc::v1::ERROR_CODE_NOT_FOUND));
  // Registered anew: the old assignment id is not its assignment.
  ASSERT_TRUE(again->Register(mtc::v1::MEMBER_ROLE_WORKER).ok());
  EXPECT_NE(again->session, old_session);
  EXPECT_EQ(again->incarnation, server_->incarnation());
  again->StartHeartbeats();
  auto a2 = again->WaitFor([](const mtc::v1::Assignment& x) { return x.has_eval(); });
  ASSERT_TRUE(a2.has_value()) << "the resumed job's episode";
  EXPECT_NE(a2->assignment_id(), a1->assignment_id());
  EXPECT_EQ(a2->incarnation(), server_->incarnation());
  EXPECT_EQ(a2->assignment_id().find(old_incarnation), std::string::npos);
  EXPECT_TRUE(Refused(again->Send(r), mtc::v1::ERROR_CODE_INVALID_ARGUMENT));
  // Nothing of the old member's was stored.
  EXPECT_EQ(Results(job).report().episodes_size(), 0);
  again->StopHeartbeats();
}

// 17. Content over the wire (issue 18): a worker fetches only files of its
// own current assignment, by the names the server gave them. Another
// scenario of the catalog, a made-up kind or id, a file name with a path,
// another member's assignment, no assignment, no token: refused (an error
// reply, counted), nothing stored changes. The control fetch of its own
// scenario's network returns the server's bytes with the assigned hash.
TEST_F(SecurityTest, ContentOutsideTheAssignmentIsRefused) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Peer* w = AddPeer("cw");
  ASSERT_TRUE(w->Register(mtc::v1::MEMBER_ROLE_WORKER).ok());
  w->StartHeartbeats();
  const std::string job = Submit(EvalJob({"notl"}, 1));
  auto a = w->WaitFor([](const mtc::v1::Assignment& x) { return x.has_eval(); });
  ASSERT_TRUE(a.has_value());
  ASSERT_EQ(a->eval().tasks_size(), 1);
  const auto& task = a->eval().tasks(0);
  ASSERT_EQ(task.scenario().kind(), "scenario");
  ASSERT_EQ(task.scenario().files_size(), 2);
  const auto& net = task.scenario().files(0);
  EXPECT_EQ(net.name(), "net.net.xml");
  EXPECT_EQ(*mtc::Sha256File(net.server_path()), net.sha256());
  EXPECT_EQ(task.scenario().scenario().id(), task.scenario_id());
  const JobSnapshot before = Take(job);
  const Counters c0 = Count("cw");

  auto fetch = [&](const std::string& kind, const std::string& id, const std::string& file,
                   const std::string& assignment) {
    mtc::v1::FetchContent f;
    f.set_member_id("cw");
    f.set_job_id(job);
    f.set_assignment_id(assignment);
    f.set_kind(kind);
    f.set_id(id);
    f.set_file(file);
    f.set_max_bytes(1 << 20);
    return f;
  };
  // Control: its own file, in full.
  {
    auto env = w->Send(fetch("scenario", task.scenario_id(), "net.net.xml", a->assignment_id()));
    ASSERT_TRUE(env.ok() && !env->has_error())
        << (env.ok() ? env->error().message() : env.status().ToString());
    mtc::v1::ContentChunk chunk;
    ASSERT_TRUE(mtc::transport::Unpack(*env, &chunk).ok());
    EXPECT_EQ(chunk.data(), ReadOr(net.server_path()));
    EXPECT_EQ(chunk.sha256(), net.sha256());
    EXPECT_EQ(chunk.total_size(), net.size());
  }
  // The assigned file swapped on the server (a symlink to a server file, or
  // another file, in its place): refused, never read.
  {
    const std::string path = net.server_path();
    fs::rename(path, path + ".orig");
    fs::create_symlink("/etc/passwd", path);
    auto env = w->Send(fetch("scenario", task.scenario_id(), "net.net.xml", a->assignment_id()));
    EXPECT_TRUE(Refused(env, mtc::v1::ERROR_CODE_INVALID_ARGUMENT));
    fs::remove(path);
    ASSERT_TRUE(mtc::WriteFileAtomic(path, std::string(net.size(), 'x')).ok());  // same size
    EXPECT_TRUE(Refused(w->Send(fetch("scenario", task.scenario_id(), "net.net.xml",
                                      a->assignment_id())),
                        mtc::v1::ERROR_CODE_INVALID_ARGUMENT));
    fs::remove(path);
    fs::rename(path + ".orig", path);
  }
  const std::string other = task.scenario_id() == "i1-1000" ? "r1-1000" : "i1-1000";
  std::vector<mtc::v1::FetchContent> bad = {
      fetch("scenario", other, "net.net.xml", a->assignment_id()),  // in the catalog, not assigned
      fetch("scenario", "t1-1000", "routes.rou.xml", a->assignment_id()),
      fetch("scenario", task.scenario_id(), "../../catalog.json", a->assignment_id()),
      fetch("scenario", task.scenario_id(), "scenario.json", a->assignment_id()),
      fetch("scenario", task.scenario_id(), net.server_path(), a->assignment_id()),
      fetch("policy", "jobs.sqlite", "jobs.sqlite", a->assignment_id()),
      fetch("checkpoint", "artifacts/" + job + "/report.pb", "report.pb", a->assignment_id()),
  };
  for (const auto& f : bad) {
    EXPECT_TRUE(Refused(w->Send(f), mtc::v1::ERROR_CODE_INVALID_ARGUMENT)) << f.ShortDebugString();
  }
  int stale_or_refused = 0;
  for (const std::string& assignment :
       {std::string(), "a9-" + server_->incarnation() + "-00000000deadbeef"}) {
    EXPECT_TRUE(Refused(w->Send(fetch("scenario", task.scenario_id(), "net.net.xml", assignment))))
        << "assignment '" << assignment << "'";
    ++stale_or_refused;
  }
  Peer* anon = AddPeer("anon");  // no token
  auto f = fetch("scenario", task.scenario_id(), "net.net.xml", a->assignment_id());
  EXPECT_TRUE(Refused(anon->Send(f), mtc::v1::ERROR_CODE_UNAUTHENTICATED));
  Peer* other_member = AddPeer("cw2");  // registered, its own token, cw's assignment
  ASSERT_TRUE(other_member->Register(mtc::v1::MEMBER_ROLE_WORKER).ok());
  f.set_member_id("cw2");
  EXPECT_TRUE(Refused(other_member->Send(f)));
  // Counted against cw: the bad fetches, the one without assignment, the one
  // under its id without its token. Stale (a server-wide count): the made-up
  // assignment, and cw2 naming cw's.
  const Counters c1 = Count("cw");
  EXPECT_EQ(c1.stale - c0.stale, 2u);
  EXPECT_EQ(c1.refused_member - c0.refused_member, bad.size() + 2);
  EXPECT_GE(Count("cw2").refused_member + Count("cw2").stale, 1u);
  w->StopHeartbeats();
  ExpectSame(before, Take(job), "after fetches outside the assignment", true);
}

// 18. Uploads (issue 18): only the job's learner, only its own job, only
// the artifact names the server keeps, chunks in order from offset 0, the
// whole file matching its announced sha256 and under the size limit. Every
// refusal is counted and leaves the artifact directory as it was (no
// partial file kept). The control upload in two chunks is kept and served.
TEST_F(SecurityTest, UploadsAreRefusedUnlessInOrderFromTheJobsLearner) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Train t = StartTrainWithHandLearner();
  const std::string dir = t.learn.learn().artifact_dir();
  const std::string policy = PolicyBytes(11);
  const std::string sha = mtc::Sha256Hex(policy);
  auto chunk = [&](const std::string& member, const std::string& job, const std::string& name,
                   uint64_t offset, const std::string& data, uint64_t total,
                   const std::string& hash, const std::string& assignment) {
    mtc::v1::UploadArtifact u;
    u.set_member_id(member);
    u.set_job_id(job);
    u.set_assignment_id(assignment);
    u.set_name(name);
    u.set_offset(offset);
    u.set_data(data);
    u.set_total_size(total);
    u.set_sha256(hash);
    return u;
  };
  const std::string aid = t.learn.assignment_id();
  const JobSnapshot before = Take(t.job);
  const Counters c0 = Count("l1");
  const std::string half = policy.substr(0, policy.size() / 2);
  std::vector<mtc::v1::UploadArtifact> bad = {
      // A chunk for a transfer that was not started.
      chunk("l1", t.job, "policy.pb", half.size(), policy.substr(half.size()), policy.size(), sha, aid),
      // Names the server does not keep, or outside the job's directory.
      chunk("l1", t.job, "../../jobs.sqlite", 0, policy, policy.size(), sha, aid),
      chunk("l1", t.job, "checkpoints/../policy.pb", 0, policy, policy.size(), sha, aid),
      chunk("l1", t.job, "/etc/passwd", 0, policy, policy.size(), sha, aid),
      chunk("l1", t.job, "report.pb", 0, policy, policy.size(), sha, aid),
      chunk("l1", t.job, "snapshots/policy-x.pb", 0, policy, policy.size(), sha, aid),
      // The whole file, but another hash: dropped, nothing replaced.
      chunk("l1", t.job, "policy.pb", 0, policy, policy.size(), std::string(64, '0'), aid),
      // Past its own total, or beyond the size limit of a policy file.
      chunk("l1", t.job, "policy.pb", 0, policy, policy.size() - 1, sha, aid),
      chunk("l1", t.job, "policy.pb", 0, half, 65ull << 20, sha, aid),
      // Another job.
      chunk("l1", "job-4242", "policy.pb", 0, policy, policy.size(), sha, aid),
  };
  for (const auto& u : bad) {
    EXPECT_TRUE(Refused(t.learner->Send(u))) << u.name() << " at " << u.offset();
  }
  // A chunk above 1 MiB; a symlinked subdirectory (a learner on this host
  // can make one): refused, nothing written through it.
  {
    const std::string big(2u << 20, 'b');
    EXPECT_TRUE(Refused(t.learner->Send(chunk("l1", t.job, "snapshots/policy-000000000001.pb", 0,
                                              big, big.size(), mtc::Sha256Hex(big), aid))));
    const fs::path outside = root_ / "outside";
    fs::create_directories(outside);
    fs::create_directories(dir);
    fs::create_symlink(outside, fs::path(dir) / "checkpoints");
    EXPECT_TRUE(Refused(t.learner->Send(chunk("l1", t.job, "checkpoints/ckpt-000000000001.pb", 0,
                                              policy, policy.size(), sha, aid))));
    EXPECT_TRUE(fs::is_empty(outside)) << "written through the symlink";
    fs::remove(fs::path(dir) / "checkpoints");
  }
  const size_t refused_extra = 2;
  // Out of order: the first half taken, then a chunk at the wrong offset.
  {
    auto env = t.learner->Send(chunk("l1", t.job, "policy.pb", 0, half, policy.size(), sha, aid));
    ASSERT_TRUE(env.ok() && !env->has_error());
    EXPECT_TRUE(Refused(t.learner->Send(
        chunk("l1", t.job, "policy.pb", half.size() + 1, policy.substr(half.size() + 1),
              policy.size(), sha, aid))));
  }
  const size_t refused_l1 = bad.size() + 1 + refused_extra;
  // A worker, and a member with no assignment, uploading for the job.
  Peer* evil = AddPeer("evil-up");
  ASSERT_TRUE(evil->Register(mtc::v1::MEMBER_ROLE_LEARNER).ok());
  EXPECT_TRUE(Refused(evil->Send(chunk("evil-up", t.job, "policy.pb", 0, policy, policy.size(), sha, ""))));
  EXPECT_TRUE(Refused(evil->Send(chunk("evil-up", t.job, "policy.pb", 0, policy, policy.size(), sha, aid))));
  EXPECT_TRUE(Refused(evil->Send(chunk("l1", t.job, "policy.pb", 0, policy, policy.size(), sha, aid)),
                      mtc::v1::ERROR_CODE_UNAUTHENTICATED));
  const Counters c1 = Count("l1");
  EXPECT_EQ(c1.refused_member - c0.refused_member, refused_l1 + 1) << "and the spoofed one";
  EXPECT_GE(Count("evil-up").refused_member + Count("evil-up").stale, 2u);
  // The half transfer is the one file that exists besides what was there.
  JobSnapshot after = Take(t.job);
  EXPECT_EQ(after.files.count("policy.pb.part"), 1u);
  after.files.erase("policy.pb.part");
  ExpectSame(before, after, "after refused uploads");
  EXPECT_FALSE(fs::exists(dir + "/policy.pb"));

  // Control: in order from 0 in two chunks; kept, then reported by name.
  auto first = t.learner->Send(chunk("l1", t.job, "policy.pb", 0, half, policy.size(), sha, aid));
  ASSERT_TRUE(first.ok() && !first->has_error());
  auto last = t.learner->Send(chunk("l1", t.job, "policy.pb", half.size(),
                                    policy.substr(half.size()), policy.size(), sha, aid));
  ASSERT_TRUE(last.ok() && !last->has_error()) << (last.ok() ? last->error().message() : "");
  mtc::v1::UploadReply reply;
  ASSERT_TRUE(mtc::transport::Unpack(*last, &reply).ok());
  EXPECT_TRUE(reply.complete());
  EXPECT_EQ(reply.received(), policy.size());
  EXPECT_EQ(ReadOr(dir + "/policy.pb"), policy);
  EXPECT_FALSE(fs::exists(dir + "/policy.pb.part"));
  auto p = Progress("l1", t.job, aid, 11);
  p.set_policy_path("policy.pb");
  EXPECT_TRUE(Acked(t.learner->Send(p)));
  EXPECT_EQ(Download(t.job, "policy"), policy);
}

// 19. Heartbeats of a training worker: the reply leaves out the scenario
// lists (by hash and by dir) of the assignment the member says it holds, so
// that a 388-scenario job does not resend ~0.4 MB twice a second per worker;
// anything else (no id, another id) gets the whole assignment. That the
// member agent puts the lists back, so that a worker which first takes its
// assignment after a light heartbeat trains on its scenarios, is
// tests/cluster/member_agent_test.cc (a check here that the FakeMember does
// not restart could not fail: the work loop never re-reads an assignment id).
TEST_F(SecurityTest, HeartbeatLeavesOutScenarioListsTheMemberHolds) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Train t = StartTrainWithHandLearner();
  ASSERT_TRUE(Acked(t.learner->Send(Ready("l1", t.job, t.learn.assignment_id()))));
  ASSERT_TRUE(Eventually([&] { return t.worker->trainings_started == 1; }));
  // A hand-played second worker with its own train assignment.
  Peer* w = AddPeer("hw2");
  ASSERT_TRUE(w->Register(mtc::v1::MEMBER_ROLE_WORKER).ok());
  std::optional<mtc::v1::Assignment> full;
  ASSERT_TRUE(Eventually([&] {
    auto hb = w->MakeHeartbeat();
    auto env = w->Send(hb);
    mtc::v1::HeartbeatReply reply;
    if (!env.ok() || env->has_error() || !mtc::transport::Unpack(*env, &reply).ok()) return false;
    if (!reply.assignment().has_train()) return false;
    full = reply.assignment();
    return true;
  }));
  ASSERT_GE(full->train().scenarios_size(), 1);
  EXPECT_EQ(full->train().scenarios_size(), full->train().scenario_dirs_size());
  EXPECT_FALSE(full->train().scenarios_omitted());
  auto beat = [&](const std::string& have) {
    auto hb = w->MakeHeartbeat();
    hb.set_have_scenarios_of(have);
    mtc::v1::HeartbeatReply reply;
    auto env = w->Send(hb);
    EXPECT_TRUE(env.ok() && !env->has_error());
    if (env.ok()) EXPECT_TRUE(mtc::transport::Unpack(*env, &reply).ok());
    return reply;
  };
  auto light = beat(full->assignment_id());
  EXPECT_EQ(light.assignment().assignment_id(), full->assignment_id());
  EXPECT_TRUE(light.assignment().train().scenarios_omitted());
  EXPECT_EQ(light.assignment().train().scenarios_size(), 0);
  EXPECT_EQ(light.assignment().train().scenario_dirs_size(), 0);
  EXPECT_EQ(light.assignment().train().learner().transitions(), "tcp://127.0.0.1:1");
  EXPECT_LT(light.ByteSizeLong(), full->ByteSizeLong());
  for (const std::string& other : {std::string(), std::string("a1-x-0000000000000000")}) {
    auto again = beat(other);
    EXPECT_FALSE(again.assignment().train().scenarios_omitted()) << "'" << other << "'";
    EXPECT_EQ(again.assignment().train().scenarios_size(), full->train().scenarios_size());
  }
}

// 20. Workers that cannot get a task's content (their cache full or
// read-only: the assignment fails with UNAVAILABLE) do not use up the
// task's attempts while a worker it has not failed on remains: with three
// such workers and one good one (max_task_attempts 3) the job succeeds, every
// episode run by the good one, each failure an event naming the worker.
TEST_F(SecurityTest, TasksWhoseContentAWorkerCannotGetRunElsewhere) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  std::vector<FakeMember*> bad;
  for (const char* id : {"b1", "b2", "b3"}) {
    FakeMember* m = AddWorker(id);
    m->refuse_content = mtc::Unavailable("scenario i1-1000: content cache /x/cache: cannot create "
                                         "/x/cache/.locks: Read-only file system");
    bad.push_back(m);
  }
  FakeMember* good = AddWorker("z-good");  // last in id order: tried after the bad ones
  ASSERT_TRUE(Eventually([&] { return server_->live_members() == 4; }));
  const std::string job = Submit(EvalJob({"notl"}, 4));
  auto st = WaitDone(job, 30s);
  EXPECT_EQ(st.state(), mtc::v1::JOB_STATE_SUCCEEDED) << st.reason();
  const int episodes = Results(job).report().episodes_size();
  EXPECT_EQ(episodes, 2);  // two test scenarios, NoTL, one repeat
  EXPECT_EQ(good->tasks_run, episodes) << "every episode on the good worker";
  int refusals = 0;
  for (auto* m : bad) refusals += m->refused;
  EXPECT_GE(refusals, 3);
  const JobSnapshot snap = Take(job);
  int events = 0;
  for (const auto& e : snap.event_text) {
    events += e.find(" failed on b") != std::string::npos &&
              e.find("Read-only file system") != std::string::npos;
  }
  EXPECT_EQ(events, refusals) << "one event per failed assignment, naming why";
}

}  // namespace
