// The member side of the cluster API against a stand-in for mtc-server (a
// RouterServer on loopback, on its own thread): how a MemberAgent takes an
// assignment that it first sees in a light heartbeat (issue 26), and how
// UploadFile retries and resumes an upload from the server's offset.
#include "cluster/member_agent.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <functional>
#include <future>
#include <map>
#include <mutex>
#include <thread>

#include "cluster/transfer.h"
#include "common/file_util.h"
#include "common/sha256.h"
#include "common/transport.h"

namespace mtc::cluster {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

mtc::v1::Assignment TrainAssignment(const std::string& id, std::vector<std::string> scenarios) {
  mtc::v1::Assignment a;
  a.set_job_id("job-1");
  a.set_assignment_id(id);
  auto* t = a.mutable_train();
  t->mutable_learner()->set_transitions("tcp://127.0.0.1:1");
  for (const auto& s : scenarios) {
    t->add_scenarios()->set_id(s);
    t->add_scenario_dirs("/scenarios/" + s);
  }
  return a;
}

// The stand-in: answers Register, Heartbeat (the current assignment, light
// when the member names it as held, as mtc-server does), Release and
// UploadArtifact (kept in memory; `on_upload` may refuse or lose a reply).
class FakeServer {
 public:
  // What to do with one data chunk: kAccept, kRefuse (not kept, error
  // reply) or kLoseReply (kept, but answered with an error, as a reply lost
  // on the way).
  enum class Chunk { kAccept, kRefuse, kLoseReply };
  std::function<Chunk(const mtc::v1::UploadArtifact&)> on_upload = [](const auto&) {
    return Chunk::kAccept;
  };

  FakeServer() {
    std::promise<std::string> endpoint;
    auto got = endpoint.get_future();
    thread_ = std::thread([this, &endpoint] { Loop(&endpoint); });
    endpoint_ = got.get();
  }
  ~FakeServer() {
    stop_ = true;
    thread_.join();
  }
  const std::string& endpoint() const { return endpoint_; }
  void set_assignment(const mtc::v1::Assignment& a) {
    std::lock_guard<std::mutex> lock(mu_);
    assignment_ = a;
  }
  int light_sent() const { return light_sent_; }
  int releases() const { return releases_; }
  std::vector<uint64_t> data_offsets() const {
    std::lock_guard<std::mutex> lock(mu_);
    return data_offsets_;
  }
  int probes() const { return probes_; }
  std::map<std::string, std::string> kept() const {
    std::lock_guard<std::mutex> lock(mu_);
    return kept_;
  }

 private:
  void Loop(std::promise<std::string>* endpoint) {
    zmq::context_t ctx(1);
    transport::RouterServer server(ctx, "tcp://127.0.0.1:*", "fake-server");
    endpoint->set_value(server.endpoint());
    std::map<std::string, std::string> held;  // name -> bytes of the transfer so far
    while (!stop_) {
      auto req = server.Receive(10ms);
      if (!req) continue;
      const std::string& type = req->envelope.payload_type();
      if (type == "mtc.v1.Register") {
        mtc::v1::RegisterReply reply;
        reply.set_heartbeat_interval_ms(20);
        reply.set_liveness(50);
        server.Reply(*req, reply);
      } else if (type == "mtc.v1.Heartbeat") {
        mtc::v1::Heartbeat hb;
        ASSERT_TRUE(transport::Unpack(req->envelope, &hb).ok());
        mtc::v1::HeartbeatReply reply;
        {
          std::lock_guard<std::mutex> lock(mu_);
          *reply.mutable_assignment() = assignment_;
        }
        auto* a = reply.mutable_assignment();
        const bool light = a->has_train() && hb.have_scenarios_of() == a->assignment_id();
        if (light) {
          a->mutable_train()->clear_scenarios();
          a->mutable_train()->clear_scenario_dirs();
          a->mutable_train()->set_scenarios_omitted(true);
        }
        server.Reply(*req, reply);
        if (light) ++light_sent_;
      } else if (type == "mtc.v1.Release") {
        ++releases_;
        server.Reply(*req, mtc::v1::Ack());
      } else if (type == "mtc.v1.UploadArtifact") {
        mtc::v1::UploadArtifact u;
        ASSERT_TRUE(transport::Unpack(req->envelope, &u).ok());
        std::string& bytes = held[u.name()];
        mtc::v1::UploadReply reply;
        if (u.probe()) {
          ++probes_;
          reply.set_received(bytes.size());
          server.Reply(*req, reply);
          continue;
        }
        {
          std::lock_guard<std::mutex> lock(mu_);
          data_offsets_.push_back(u.offset());
        }
        const Chunk what = on_upload(u);
        if (what == Chunk::kRefuse) {
          server.ReplyError(*req, mtc::v1::ERROR_CODE_UNAVAILABLE, "refused by the test");
          continue;
        }
        if (u.offset() == 0) bytes.clear();
        if (u.offset() != bytes.size()) {
          server.ReplyError(*req, mtc::v1::ERROR_CODE_INVALID_ARGUMENT,
                            "chunk at " + std::to_string(u.offset()) + ", the server holds " +
                                std::to_string(bytes.size()));
          continue;
        }
        bytes += u.data();
        reply.set_received(bytes.size());
        if (bytes.size() == u.total_size() && Sha256Hex(bytes) == u.sha256()) {
          std::lock_guard<std::mutex> lock(mu_);
          kept_[u.name()] = bytes;
          reply.set_complete(true);
          bytes.clear();
        }
        if (what == Chunk::kLoseReply) {
          server.ReplyError(*req, mtc::v1::ERROR_CODE_UNAVAILABLE, "reply lost (the test)");
        } else {
          server.Reply(*req, reply);
        }
      } else {
        server.ReplyError(*req, mtc::v1::ERROR_CODE_UNKNOWN_TYPE, type);
      }
    }
  }

  std::thread thread_;
  std::string endpoint_;
  std::atomic<bool> stop_{false};
  mutable std::mutex mu_;
  mtc::v1::Assignment assignment_;           // guarded by mu_
  std::vector<uint64_t> data_offsets_;       // guarded by mu_
  std::map<std::string, std::string> kept_;  // guarded by mu_
  std::atomic<int> light_sent_{0}, releases_{0}, probes_{0};
};

// Runs a MemberAgent with `work` until `done` returns true (bounded).
void RunAgent(FakeServer& server, const WorkFn& work, const std::function<bool()>& done,
              std::chrono::seconds limit = 20s) {
  zmq::context_t ctx(1);
  MemberOptions opt;
  opt.server = server.endpoint();
  opt.member_id = "w1";
  opt.request_timeout = 1000ms;
  MemberAgent agent(ctx, opt);
  std::atomic<bool> stop{false};
  std::thread runner([&] { (void)agent.Run(work, &stop); });
  const auto deadline = std::chrono::steady_clock::now() + limit;
  while (!done() && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(10ms);
  stop = true;
  runner.join();
}

// A worker busy with one assignment while the server replaces it sees the
// new one in a full heartbeat, then in light ones (it named it as held):
// when it then takes the new assignment, its scenario lists are those of
// the full heartbeat, not the light heartbeat's empty ones.
TEST(MemberAgentTest, AnAssignmentTakenAfterALightHeartbeatKeepsItsScenarios) {
  FakeServer server;
  const auto first = TrainAssignment("a-1", {"s-old"});
  const auto second = TrainAssignment("a-2", {"s-1", "s-2", "s-3"});
  server.set_assignment(first);
  std::mutex mu;
  std::vector<std::string> trained_on;
  std::atomic<bool> second_done{false};
  auto work = [&](const mtc::v1::Assignment& a, WorkContext& ctx) -> Status {
    if (a.assignment_id() == "a-1") {
      server.set_assignment(second);
      while (!ctx.cancelled()) std::this_thread::sleep_for(5ms);
      // Still busy: the agent's heartbeats bring a-2 in full, then light.
      // Two light replies sent: the first was taken in before the second
      // heartbeat went out.
      const auto until = std::chrono::steady_clock::now() + 10s;
      while (server.light_sent() < 2 && std::chrono::steady_clock::now() < until) {
        std::this_thread::sleep_for(5ms);
      }
      return Status::Ok();
    }
    std::lock_guard<std::mutex> lock(mu);
    EXPECT_FALSE(a.train().scenarios_omitted());
    for (const auto& ref : a.train().scenarios()) trained_on.push_back(ref.id());
    EXPECT_EQ(a.train().scenario_dirs_size(), a.train().scenarios_size());
    second_done = true;
    return Status::Ok();
  };
  RunAgent(server, work, [&] { return second_done.load(); });
  ASSERT_GE(server.light_sent(), 2) << "the stand-in never sent a light heartbeat";
  ASSERT_TRUE(second_done) << "the second assignment never ran";
  EXPECT_EQ(trained_on, (std::vector<std::string>{"s-1", "s-2", "s-3"}));
}

// An upload through UploadFile from an agent's work function; returns its status.
Status Upload(FakeServer& server, const std::string& name, const std::string& bytes,
              UploadRetry retry = {3, 5ms, 20ms}) {
  const fs::path file =
      fs::temp_directory_path() / ("mtc_upload_test_" + std::to_string(::getpid()) + ".bin");
  EXPECT_TRUE(WriteFileAtomic(file.string(), bytes).ok());
  mtc::v1::Assignment a;
  a.set_job_id("job-1");
  a.set_assignment_id("a-up");
  a.mutable_learn();
  server.set_assignment(a);
  Status result = Internal("the upload never ran");
  std::atomic<bool> done{false};
  RunAgent(
      server,
      [&](const mtc::v1::Assignment&, WorkContext& ctx) {
        result = UploadFile(ctx, "job-1", name, file.string(), nullptr, retry);
        done = true;
        return Status::Ok();
      },
      [&] { return done.load(); });
  fs::remove(file);
  return result;
}

std::string Bytes(size_t n) {
  std::string s(n, '\0');
  for (size_t i = 0; i < n; ++i) s[i] = static_cast<char>((i * 131) % 251);
  return s;
}

// A reply lost after the server kept the chunk at 1 MiB: the upload asks
// what the server holds and goes on from 2 MiB, not from 0.
TEST(UploadFileTest, ALostReplyResumesFromTheServersOffset) {
  FakeServer server;
  const std::string data = Bytes((5u << 20) / 2);  // 2.5 MiB: chunks at 0, 1, 2 MiB
  std::atomic<int> lost{0};
  server.on_upload = [&](const mtc::v1::UploadArtifact& u) {
    return u.offset() == (1u << 20) && lost++ == 0 ? FakeServer::Chunk::kLoseReply
                                                   : FakeServer::Chunk::kAccept;
  };
  Status st = Upload(server, "checkpoints/ckpt-1.pb", data);
  ASSERT_TRUE(st.ok()) << st.ToString();
  EXPECT_EQ(server.kept()["checkpoints/ckpt-1.pb"], data);
  EXPECT_GE(server.probes(), 1);
  EXPECT_EQ(server.data_offsets(), (std::vector<uint64_t>{0, 1u << 20, 2u << 20}))
      << "resumed from the server's offset, each chunk sent once";
}

// A file of one chunk (a policy) refused twice is retried with backoff and kept.
TEST(UploadFileTest, AOneChunkFileIsRetriedUntilTheServerTakesIt) {
  FakeServer server;
  std::atomic<int> refused{0};
  server.on_upload = [&](const mtc::v1::UploadArtifact&) {
    return refused++ < 2 ? FakeServer::Chunk::kRefuse : FakeServer::Chunk::kAccept;
  };
  const std::string policy = Bytes(1000);
  Status st = Upload(server, "policy.pb", policy);
  ASSERT_TRUE(st.ok()) << st.ToString();
  EXPECT_EQ(server.kept()["policy.pb"], policy);
  EXPECT_EQ(server.data_offsets().size(), 3u);
}

// Refused every time: after the attempts the error names the file, the
// artifact and how often it was tried.
TEST(UploadFileTest, AlwaysRefusedFailsNamingTheArtifact) {
  FakeServer server;
  server.on_upload = [](const mtc::v1::UploadArtifact&) { return FakeServer::Chunk::kRefuse; };
  Status st = Upload(server, "policy.pb", Bytes(1000));
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.message().find("as policy.pb: failed 3 times"), std::string::npos) << st.ToString();
  EXPECT_NE(st.message().find("refused by the test"), std::string::npos) << st.ToString();
  EXPECT_EQ(server.data_offsets().size(), 3u);
  EXPECT_TRUE(server.kept().empty());
}

}  // namespace
}  // namespace mtc::cluster
