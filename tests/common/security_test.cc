// CURVE authentication over real sockets on tcp://127.0.0.1:*, with the
// ZAP handler and allow-lists of common/security.h.
#include "common/security.h"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <thread>

#include "common/transport.h"
#include "mtc/v1/cluster.pb.h"
#include "mtc/v1/policy.pb.h"
#include "mtc/v1/rollout.pb.h"

namespace {

namespace fs = std::filesystem;
using mtc::transport::AllowList;
using mtc::transport::CurveKeyPair;
using mtc::transport::Millis;
using mtc::transport::SocketSecurity;
using namespace std::chrono_literals;

CurveKeyPair Keys() {
  auto k = mtc::transport::GenerateCurveKeyPair();
  EXPECT_TRUE(k.ok()) << k.status().ToString();
  return *k;
}

fs::path TempDir(const std::string& name) {
  fs::path d =
      fs::temp_directory_path() / ("mtc_security_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

TEST(CurveKeysTest, CurveIsAvailableOnThisLibzmq) {
  // The project's Debian libzmq is built with libsodium; the tests below need it.
  ASSERT_TRUE(mtc::transport::CurveAvailable());
  EXPECT_TRUE(mtc::transport::RequireCurve("test").ok());
}

TEST(CurveKeysTest, KeyFilesRoundTripWithPrivateSecret) {
  const fs::path dir = TempDir("keys");
  const CurveKeyPair keys = Keys();
  const std::string base = (dir / "alice").string();
  ASSERT_TRUE(mtc::transport::WriteKeyFiles(base, keys, false).ok());
  struct stat sb {};
  ASSERT_EQ(::stat((base + ".key").c_str(), &sb), 0);
  EXPECT_EQ(sb.st_mode & 0777, 0600u);
  auto read = mtc::transport::ReadSecretKeyFile(base + ".key");
  ASSERT_TRUE(read.ok()) << read.status().ToString();
  EXPECT_EQ(read->secret_key, keys.secret_key);
  EXPECT_EQ(read->public_key, keys.public_key);  // derived from the secret
  auto pub = mtc::transport::ReadPublicKey(base + ".pub");
  ASSERT_TRUE(pub.ok()) << pub.status().ToString();
  EXPECT_EQ(*pub, keys.public_key);
  EXPECT_EQ(*mtc::transport::ReadPublicKey(keys.public_key), keys.public_key);
  // The .pub file is an allow-list line.
  auto allow = mtc::transport::ReadAllowList(base + ".pub");
  ASSERT_TRUE(allow.ok());
  EXPECT_EQ(allow->at(keys.public_key), "alice");
  // No silent overwrite.
  auto again = mtc::transport::WriteKeyFiles(base, Keys(), false);
  EXPECT_FALSE(again.ok());
  EXPECT_NE(again.message().find("exists"), std::string::npos) << again.message();
  EXPECT_EQ(mtc::transport::ReadSecretKeyFile(base + ".key")->secret_key, keys.secret_key);
  fs::remove_all(dir);
}

TEST(CurveKeysTest, BadKeysAndAllowListsAreNamed) {
  const fs::path dir = TempDir("bad");
  const std::string list = (dir / "members.allow").string();
  std::ofstream(list) << "# members\n" << Keys().public_key << " w1\n\nnot-a-key w2\n";
  auto allow = mtc::transport::ReadAllowList(list);
  ASSERT_FALSE(allow.ok());
  EXPECT_NE(allow.status().message().find(list + ":4"), std::string::npos)
      << allow.status().message();
  auto missing = mtc::transport::ReadSecretKeyFile((dir / "nope.key").string());
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("nope.key"), std::string::npos);
  EXPECT_FALSE(mtc::transport::ReadPublicKey("short").ok());
  EXPECT_FALSE(mtc::transport::ValidateCurveKey(std::string(40, '~'), "k").ok());
  fs::remove_all(dir);
}

TEST(CurveKeysTest, LocalEndpoints) {
  using mtc::transport::IsLocalEndpoint;
  EXPECT_TRUE(IsLocalEndpoint("tcp://127.0.0.1:7700"));
  EXPECT_TRUE(IsLocalEndpoint("tcp://127.3.2.1:*"));
  EXPECT_TRUE(IsLocalEndpoint("tcp://localhost:1"));
  EXPECT_TRUE(IsLocalEndpoint("tcp://[::1]:7700"));
  EXPECT_TRUE(IsLocalEndpoint("ipc:///tmp/x"));
  EXPECT_TRUE(IsLocalEndpoint("inproc://x"));
  EXPECT_FALSE(IsLocalEndpoint("tcp://0.0.0.0:7700"));
  EXPECT_FALSE(IsLocalEndpoint("tcp://*:7700"));
  EXPECT_FALSE(IsLocalEndpoint("tcp://10.0.0.2:7700"));
  EXPECT_FALSE(IsLocalEndpoint("tcp://eth0:7700"));
  EXPECT_FALSE(IsLocalEndpoint("tcp://127.0.0.1.evil.example:7700"));
  EXPECT_FALSE(IsLocalEndpoint("tcp://[::]:7700"));
}

// A plain bind beyond loopback is refused with the reason; opting in binds.
TEST(CurvePolicyTest, PlainRemoteBindIsRefusedUnlessAskedFor) {
  zmq::context_t ctx;
  mtc::transport::RouterServer refused(ctx, "tcp://0.0.0.0:*", "t");
  ASSERT_FALSE(refused.status().ok());
  EXPECT_EQ(refused.status().code(), mtc::StatusCode::kFailedPrecondition);
  EXPECT_NE(refused.status().message().find("without CURVE keys"), std::string::npos);
  EXPECT_NE(refused.status().message().find("--curve-secret"), std::string::npos);
  mtc::transport::Receiver pull(ctx, mtc::transport::Receiver::Kind::kPull, "tcp://*:*", true, "p");
  EXPECT_EQ(pull.status().code(), mtc::StatusCode::kFailedPrecondition);
  SocketSecurity open;
  open.allow_plain_remote = true;
  mtc::transport::RouterServer opted(ctx, "tcp://0.0.0.0:*", "t", 10, open);
  EXPECT_TRUE(opted.status().ok()) << opted.status().ToString();
  // Loopback stays the plain local default.
  mtc::transport::RouterServer local(ctx, "tcp://127.0.0.1:*", "t");
  EXPECT_TRUE(local.status().ok());
}

// A CURVE server with an allow-list, and clients with and without keys.
class CurveRouterTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto zap = mtc::transport::ZapHandler::Start(ctx_);
    ASSERT_TRUE(zap.ok()) << zap.status().ToString();
    zap_ = std::move(zap).value();
    server_keys_ = Keys();
    allowed_ = Keys();
    zap_->Allow(mtc::transport::kClientsDomain, AllowList{{allowed_.public_key, "allowed"}});
    SocketSecurity sec;
    sec.keys = server_keys_;
    sec.zap_domain = mtc::transport::kClientsDomain;
    server_.emplace(ctx_, "tcp://127.0.0.1:*", "curve-test", 100, sec);
    ASSERT_TRUE(server_->status().ok()) << server_->status().ToString();
    thread_ = std::thread([this] {
      while (!stop_) {
        auto req = server_->Receive(20ms);
        if (!req) continue;
        ++served_;
        mtc::v1::PolicyWeights w;
        w.set_version(7);
        server_->Reply(*req, w);
      }
    });
  }
  void TearDown() override {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
    server_.reset();
    zap_.reset();
  }
  SocketSecurity ClientSecurity(const CurveKeyPair& keys) const {
    SocketSecurity s;
    s.keys = keys;
    s.server_key = server_keys_.public_key;
    return s;
  }
  mtc::Status CallWith(const SocketSecurity& sec, std::chrono::milliseconds timeout = 1500ms) {
    zmq::context_t cctx;  // the client's own process-like context
    mtc::transport::RequestClient client(cctx, server_->endpoint(), "c", sec);
    mtc::v1::WeightsRequest req;
    mtc::v1::PolicyWeights w;
    auto st = client.Call(req, &w, timeout);
    if (st.ok()) EXPECT_EQ(w.version(), 7u);
    return st;
  }

  zmq::context_t ctx_;
  std::unique_ptr<mtc::transport::ZapHandler> zap_;
  CurveKeyPair server_keys_, allowed_;
  std::optional<mtc::transport::RouterServer> server_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<int> served_{0};
};

TEST_F(CurveRouterTest, AllowedKeyIsServed) {
  auto st = CallWith(ClientSecurity(allowed_));
  EXPECT_TRUE(st.ok()) << st.ToString();
  EXPECT_EQ(served_, 1);
  EXPECT_GE(zap_->accepted(), 1u);
}

TEST_F(CurveRouterTest, KeyNotOnTheAllowListGetsNothingAndIsToldWhy) {
  const CurveKeyPair stranger = Keys();
  auto st = CallWith(ClientSecurity(stranger));
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.code(), mtc::StatusCode::kUnavailable);
  EXPECT_NE(st.message().find("no reply from " + server_->endpoint()), std::string::npos);
  EXPECT_NE(st.message().find("not on its allow-list"), std::string::npos) << st.message();
  EXPECT_NE(st.message().find(stranger.public_key), std::string::npos) << st.message();
  EXPECT_EQ(served_, 0);
  EXPECT_GE(zap_->refused(), 1u);
}

TEST_F(CurveRouterTest, PlainClientGetsNothingAndIsToldToUseKeys) {
  auto st = CallWith(SocketSecurity{});
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.message().find("requires CURVE"), std::string::npos) << st.message();
  EXPECT_NE(st.message().find("--curve-secret"), std::string::npos) << st.message();
  EXPECT_EQ(served_, 0);
}

TEST_F(CurveRouterTest, WrongServerKeyGetsNothing) {
  SocketSecurity sec = ClientSecurity(allowed_);
  sec.server_key = Keys().public_key;
  auto st = CallWith(sec);
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.message().find("--curve-server-key (" + sec.server_key + ")"), std::string::npos)
      << st.message();
  EXPECT_EQ(served_, 0);
}

TEST_F(CurveRouterTest, AllowListChangesApplyToNewHandshakes) {
  const CurveKeyPair later = Keys();
  EXPECT_FALSE(CallWith(ClientSecurity(later), 800ms).ok());
  zap_->Allow(mtc::transport::kClientsDomain,
              AllowList{{allowed_.public_key, "allowed"}, {later.public_key, "later"}});
  EXPECT_TRUE(CallWith(ClientSecurity(later)).ok());
}

// The data plane: PUSH -> PULL and PUB -> SUB under CURVE; a pusher or
// subscriber without an allowed key moves no frame.
TEST(CurveDataTest, OnlyAllowedMembersPushAndSubscribe) {
  zmq::context_t ctx;
  auto zap = mtc::transport::ZapHandler::Start(ctx);
  ASSERT_TRUE(zap.ok());
  const CurveKeyPair learner = Keys(), member = Keys(), stranger = Keys();
  (*zap)->Allow(mtc::transport::kMembersDomain, AllowList{{member.public_key, "w"}});
  SocketSecurity bind_sec;
  bind_sec.keys = learner;
  mtc::transport::Receiver pull(ctx, mtc::transport::Receiver::Kind::kPull, "tcp://127.0.0.1:*",
                                true, "pull", 100, bind_sec);
  ASSERT_TRUE(pull.status().ok()) << pull.status().ToString();
  mtc::transport::Publisher pub(ctx, "tcp://127.0.0.1:*", 100, bind_sec);
  ASSERT_TRUE(pub.status().ok());

  auto connect_sec = [&](const CurveKeyPair& k) {
    SocketSecurity s;
    s.keys = k;
    s.server_key = learner.public_key;
    return s;
  };
  zmq::context_t wctx;
  mtc::transport::Pusher bad(wctx, pull.endpoint(), false,
                             mtc::transport::OverflowPolicy::kDropAndCount, 100, Millis(100),
                             connect_sec(stranger));
  mtc::transport::Pusher plain(wctx, pull.endpoint(), false,
                               mtc::transport::OverflowPolicy::kDropAndCount);
  mtc::transport::Pusher good(wctx, pull.endpoint(), false,
                              mtc::transport::OverflowPolicy::kDropAndCount, 100, Millis(100),
                              connect_sec(member));
  mtc::transport::Receiver sub_bad(wctx, mtc::transport::Receiver::Kind::kSubscribe, pub.endpoint(),
                                   false, "sub-bad", 100, connect_sec(stranger));
  mtc::transport::Receiver sub_good(wctx, mtc::transport::Receiver::Kind::kSubscribe,
                                    pub.endpoint(), false, "sub-good", 100, connect_sec(member));
  for (auto* p : {&bad, &plain, &good}) ASSERT_TRUE(p->status().ok());

  // The refused ones are never connected, so their sends are dropped or queued
  // locally; the good one delivers. Send a few rounds to get past connect.
  int from_good = 0, from_others = 0;
  const auto deadline = std::chrono::steady_clock::now() + 3s;
  while (from_good < 3 && std::chrono::steady_clock::now() < deadline) {
    mtc::v1::TransitionBatch b;
    b.set_worker_id("stranger");
    (void)bad.Send(b, "stranger");
    b.set_worker_id("plain");
    (void)plain.Send(b, "plain");
    b.set_worker_id("member");
    (void)good.Send(b, "member");
    for (auto env = pull.Receive(50ms); env; env = pull.Receive(0ms)) {
      (env->sender_id() == "member" ? from_good : from_others)++;
    }
  }
  EXPECT_GE(from_good, 3);
  EXPECT_EQ(from_others, 0);

  int got_good = 0, got_bad = 0;
  const auto deadline2 = std::chrono::steady_clock::now() + 3s;
  while (got_good < 2 && std::chrono::steady_clock::now() < deadline2) {
    mtc::v1::PolicyWeights w;
    w.set_version(1);
    pub.Publish(w, "learner");
    if (sub_good.Receive(50ms)) ++got_good;
    if (sub_bad.Receive(0ms)) ++got_bad;
  }
  EXPECT_GE(got_good, 2);
  EXPECT_EQ(got_bad, 0);
  EXPECT_GE((*zap)->refused(), 2u);  // the stranger's PUSH and SUB (the plain one fails earlier)
}

}  // namespace
