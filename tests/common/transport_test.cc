// Transport tests over real sockets: tcp://127.0.0.1:* and inproc://.
#include "common/transport.h"

#include <gtest/gtest.h>

#include <atomic>
#include <random>
#include <thread>

#include "mtc/v1/cluster.pb.h"
#include "mtc/v1/policy.pb.h"
#include "mtc/v1/rollout.pb.h"

namespace {

using mtc::transport::Millis;
using namespace std::chrono_literals;

// Serves WeightsRequest -> PolicyWeights{version = have_version + 1} until
// `stop` is set or `max_requests` were answered.
void ServeWeights(mtc::transport::RouterServer* server, std::atomic<bool>* stop,
                  int max_requests = 1 << 30) {
  int served = 0;
  while (!*stop && served < max_requests) {
    auto req = server->Receive(20ms);
    if (!req) continue;
    mtc::v1::WeightsRequest wr;
    auto st = mtc::transport::Unpack(req->envelope, &wr);
    if (!st.ok()) {
      server->ReplyError(*req, mtc::v1::ERROR_CODE_UNKNOWN_TYPE, st.message());
      continue;
    }
    mtc::v1::PolicyWeights w;
    w.set_version(wr.have_version() + 1);
    server->Reply(*req, w);
    ++served;
  }
}

class TransportTest : public ::testing::TestWithParam<std::string> {
 protected:
  // tcp://127.0.0.1:* or a fresh inproc name.
  std::string Endpoint() {
    static int n = 0;
    if (GetParam() == "tcp") return "tcp://127.0.0.1:*";
    return "inproc://transport-test-" + std::to_string(++n);
  }
  zmq::context_t ctx_;
};

TEST_P(TransportTest, RequestReply) {
  mtc::transport::RouterServer server(ctx_, Endpoint(), "server");
  ASSERT_TRUE(server.status().ok()) << server.status().ToString();
  if (GetParam() == "tcp") EXPECT_EQ(server.endpoint().rfind("tcp://127.0.0.1:", 0), 0u);
  std::atomic<bool> stop{false};
  std::thread t(ServeWeights, &server, &stop, 1 << 30);
  mtc::transport::RequestClient client(ctx_, server.endpoint(), "client-1");
  for (uint64_t v = 0; v < 5; ++v) {
    mtc::v1::WeightsRequest req;
    req.set_have_version(v);
    mtc::v1::PolicyWeights reply;
    auto st = client.Call(req, &reply, 2000ms);
    ASSERT_TRUE(st.ok()) << st.ToString();
    EXPECT_EQ(reply.version(), v + 1);
  }
  // A request of a type the server does not serve gets a typed Error back.
  mtc::v1::Heartbeat hb;
  mtc::v1::PolicyWeights reply;
  auto st = client.Call(hb, &reply, 2000ms);
  EXPECT_EQ(st.code(), mtc::StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("ERROR_CODE_UNKNOWN_TYPE"), std::string::npos) << st.ToString();
  stop = true;
  t.join();
}

TEST_P(TransportTest, TimeoutWhenPeerGone) {
  std::string endpoint;
  {
    mtc::transport::RouterServer server(ctx_, Endpoint(), "server");
    ASSERT_TRUE(server.status().ok());
    endpoint = server.endpoint();
    std::atomic<bool> stop{false};
    std::thread t(ServeWeights, &server, &stop, 1);
    mtc::transport::RequestClient client(ctx_, endpoint, "c");
    mtc::v1::PolicyWeights w;
    ASSERT_TRUE(client.Call(mtc::v1::WeightsRequest(), &w, 2000ms).ok());
    t.join();
  }  // server socket closed: the peer is gone
  mtc::transport::RequestClient client(ctx_, endpoint, "c2");
  auto start = mtc::transport::Clock::now();
  mtc::v1::PolicyWeights w;
  auto st = client.Call(mtc::v1::WeightsRequest(), &w, 200ms);
  auto took = mtc::transport::Clock::now() - start;
  EXPECT_EQ(st.code(), mtc::StatusCode::kUnavailable) << st.ToString();
  EXPECT_NE(st.message().find(endpoint), std::string::npos) << st.ToString();
  EXPECT_LT(took, 2000ms);
  if (st.message().find("no reply") != std::string::npos) {
    EXPECT_GE(took, 190ms);  // waited for the whole timeout
  } else {
    // inproc: once the bound socket is gone ZeroMQ refuses the send at once.
    EXPECT_NE(st.message().find("no connected peer"), std::string::npos) << st.ToString();
  }
}

TEST_P(TransportTest, LateSubscriberGetsSnapshotThenStream) {
  // Weights are published before the subscriber exists (slow joiner): the
  // late subscriber fetches the snapshot first, then follows the PUB stream.
  mtc::transport::Publisher pub(ctx_, Endpoint());
  ASSERT_TRUE(pub.status().ok());
  mtc::transport::RouterServer snapshot(ctx_, Endpoint(), "snapshot");
  ASSERT_TRUE(snapshot.status().ok());
  mtc::v1::PolicyWeights current;
  for (uint64_t v = 1; v <= 3; ++v) {
    current.set_version(v);
    pub.Publish(current);
  }
  mtc::transport::Receiver sub(ctx_, mtc::transport::Receiver::Kind::kSubscribe, pub.endpoint(),
                               false, "sub");
  ASSERT_TRUE(sub.status().ok());
  // Nothing published before the connection reaches the late subscriber.
  EXPECT_FALSE(sub.Receive(100ms).has_value());

  std::atomic<bool> stop{false};
  std::thread server([&] {
    while (!stop) {
      auto req = snapshot.Receive(20ms);
      if (req) snapshot.Reply(*req, current);
    }
  });
  mtc::transport::RequestClient client(ctx_, snapshot.endpoint(), "late");
  mtc::v1::PolicyWeights got;
  ASSERT_TRUE(client.Call(mtc::v1::WeightsRequest(), &got, 2000ms).ok());
  EXPECT_EQ(got.version(), 3u);
  stop = true;
  server.join();

  // New versions arrive on the stream; keep publishing until the
  // subscription has propagated (bounded).
  std::optional<mtc::v1::Envelope> env;
  for (uint64_t v = 4; v < 200 && !env; ++v) {
    current.set_version(v);
    pub.Publish(current);
    env = sub.Receive(20ms);
  }
  ASSERT_TRUE(env.has_value());
  mtc::v1::PolicyWeights streamed;
  ASSERT_TRUE(mtc::transport::Unpack(*env, &streamed).ok());
  EXPECT_GT(streamed.version(), got.version());
}

TEST_P(TransportTest, GarbageFramesRejectedWhileServing) {
  mtc::transport::RouterServer server(ctx_, Endpoint(), "server");
  ASSERT_TRUE(server.status().ok());
  std::atomic<bool> stop{false};
  std::thread t(ServeWeights, &server, &stop, 1 << 30);

  zmq::socket_t raw(ctx_, zmq::socket_type::dealer);
  mtc::transport::ConfigureSocket(raw);
  raw.connect(server.endpoint());
  auto send_raw = [&](const std::string& frame) {
    std::array<zmq::const_buffer, 2> parts{zmq::const_buffer(nullptr, 0), zmq::buffer(frame)};
    ASSERT_TRUE(zmq::send_multipart(raw, parts));
  };
  auto recv_error = [&]() -> mtc::v1::Envelope {
    std::vector<zmq::message_t> frames;
    raw.set(zmq::sockopt::rcvtimeo, 2000);
    auto n = zmq::recv_multipart(raw, std::back_inserter(frames));
    EXPECT_TRUE(n.has_value());
    mtc::v1::Envelope env;
    if (!frames.empty())
      EXPECT_TRUE(env.ParseFromArray(frames.back().data(), frames.back().size()));
    return env;
  };

  std::mt19937 rng(42);
  std::string random_bytes(257, '\0');
  for (auto& c : random_bytes) c = static_cast<char>(rng());
  random_bytes[0] = '\xff';  // invalid wire type at the first tag
  send_raw(random_bytes);
  auto e1 = recv_error();
  EXPECT_EQ(e1.error().code(), mtc::v1::ERROR_CODE_MALFORMED);

  mtc::v1::WeightsRequest wr;
  wr.set_have_version(1);
  std::string good = mtc::transport::Encode(wr, 77, "raw");
  send_raw(good.substr(0, good.size() / 2));  // truncated protobuf
  auto e2 = recv_error();
  EXPECT_EQ(e2.error().code(), mtc::v1::ERROR_CODE_MALFORMED);

  mtc::v1::Envelope wrong;
  ASSERT_TRUE(wrong.ParseFromString(good));
  wrong.set_version(static_cast<mtc::v1::ProtocolVersion>(99));
  send_raw(wrong.SerializeAsString());
  auto e3 = recv_error();
  EXPECT_EQ(e3.error().code(), mtc::v1::ERROR_CODE_VERSION_MISMATCH);
  EXPECT_NE(e3.error().message().find("99"), std::string::npos);

  // Still serving valid requests, and the three were counted.
  mtc::transport::RequestClient client(ctx_, server.endpoint(), "c");
  mtc::v1::PolicyWeights reply;
  ASSERT_TRUE(client.Call(wr, &reply, 2000ms).ok());
  EXPECT_EQ(reply.version(), 2u);
  stop = true;
  t.join();
  EXPECT_EQ(server.rejected(), 3u);
}

TEST_P(TransportTest, PullDropsAndCountsGarbage) {
  mtc::transport::Receiver pull(ctx_, mtc::transport::Receiver::Kind::kPull, Endpoint(), true,
                                "pull");
  ASSERT_TRUE(pull.status().ok());
  zmq::socket_t raw(ctx_, zmq::socket_type::push);
  mtc::transport::ConfigureSocket(raw);
  raw.connect(pull.endpoint());
  ASSERT_TRUE(raw.send(zmq::str_buffer("\xff\xfe garbage"), zmq::send_flags::none));
  mtc::v1::TransitionBatch b;
  b.set_worker_id("w");
  b.add_reward(1.0f);
  std::string frame = mtc::transport::Encode(b);
  ASSERT_TRUE(raw.send(zmq::buffer(frame.substr(0, frame.size() - 3)), zmq::send_flags::none));
  ASSERT_TRUE(raw.send(zmq::message_t(), zmq::send_flags::none));  // empty frame
  ASSERT_TRUE(raw.send(zmq::buffer(frame), zmq::send_flags::none));
  auto env = pull.Receive(2000ms);
  ASSERT_TRUE(env.has_value());
  mtc::v1::TransitionBatch got;
  ASSERT_TRUE(mtc::transport::Unpack(*env, &got).ok());
  EXPECT_EQ(got.worker_id(), "w");
  EXPECT_EQ(pull.rejected(), 3u);
  EXPECT_EQ(pull.received(), 1u);
}

TEST(FrameLimit, OversizedFrameIsRefusedAndOthersStillServed) {
  zmq::context_t ctx;
  mtc::transport::Receiver pull(ctx, mtc::transport::Receiver::Kind::kPull, "tcp://127.0.0.1:*",
                                true, "pull");
  ASSERT_TRUE(pull.status().ok());
  // A peer without the limit sends one frame just over it: ZeroMQ drops that
  // peer's connection before buffering the frame.
  zmq::socket_t big(ctx, zmq::socket_type::push);
  big.set(zmq::sockopt::linger, 0);
  big.connect(pull.endpoint());
  // A valid envelope, so that without the limit it would be delivered.
  mtc::v1::Envelope env_big;
  env_big.set_version(mtc::v1::PROTOCOL_VERSION_CURRENT);
  env_big.set_payload_type("mtc.v1.TransitionBatch");
  env_big.set_payload(std::string(static_cast<size_t>(mtc::transport::kMaxFrameBytes), 'x'));
  std::string huge = env_big.SerializeAsString();
  ASSERT_GT(huge.size(), static_cast<size_t>(mtc::transport::kMaxFrameBytes));
  ASSERT_TRUE(big.send(zmq::buffer(huge), zmq::send_flags::none));
  EXPECT_FALSE(pull.Receive(300ms).has_value());
  // A well-behaved peer is still served.
  mtc::transport::Pusher ok(ctx, pull.endpoint(), false,
                            mtc::transport::OverflowPolicy::kDropAndCount);
  mtc::v1::TransitionBatch b;
  b.set_worker_id("small");
  ASSERT_TRUE(ok.Send(b));
  auto env = pull.Receive(2000ms);
  ASSERT_TRUE(env.has_value());
  mtc::v1::TransitionBatch got;
  ASSERT_TRUE(mtc::transport::Unpack(*env, &got).ok());
  EXPECT_EQ(got.worker_id(), "small");
  EXPECT_EQ(pull.received(), 1u);
}

INSTANTIATE_TEST_SUITE_P(Transports, TransportTest, ::testing::Values("tcp", "inproc"),
                         [](const auto& info) { return info.param; });

// PUSH into a peer that is not reading: the queue is bounded by the HWM and
// the named overflow policy decides what happens to the rest.
TEST(PusherOverflow, DropAndCountNeverBlocks) {
  zmq::context_t ctx;
  const std::string ep = "inproc://overflow-drop";
  mtc::transport::Pusher push(ctx, ep, false, mtc::transport::OverflowPolicy::kDropAndCount, 10);
  ASSERT_TRUE(push.status().ok());
  mtc::v1::TransitionBatch b;
  b.add_reward(1.0f);
  const int n = 1000;
  auto start = mtc::transport::Clock::now();
  for (int i = 0; i < n; ++i) push.Send(b);
  EXPECT_LT(mtc::transport::Clock::now() - start, 1000ms);
  EXPECT_EQ(push.sent() + push.dropped(), static_cast<uint64_t>(n));
  EXPECT_GT(push.dropped(), 0u);
  EXPECT_LE(push.sent(), 20u);  // bounded by the high-water mark
  // What was accepted is delivered once a reader appears: nothing else.
  mtc::transport::Receiver pull(ctx, mtc::transport::Receiver::Kind::kPull, ep, true, "pull", 10);
  ASSERT_TRUE(pull.status().ok());
  uint64_t got = 0;
  while (pull.Receive(200ms)) ++got;
  EXPECT_EQ(got, push.sent());
}

TEST(PusherOverflow, BlockWaitsForTimeoutThenDrops) {
  zmq::context_t ctx;
  mtc::transport::Pusher push(ctx, "inproc://overflow-block", false,
                              mtc::transport::OverflowPolicy::kBlock, 5, Millis(100));
  mtc::v1::TransitionBatch b;
  b.add_reward(1.0f);
  while (push.dropped() == 0 && push.sent() < 1000) {
    auto start = mtc::transport::Clock::now();
    bool ok = push.Send(b);
    if (!ok) EXPECT_GE(mtc::transport::Clock::now() - start, 90ms);
  }
  EXPECT_EQ(push.dropped(), 1u);
  EXPECT_LE(push.sent(), 10u);
}

TEST(PusherOverflow, BlockDeliversWhenReaderDrains) {
  zmq::context_t ctx;
  mtc::transport::Receiver pull(ctx, mtc::transport::Receiver::Kind::kPull, "tcp://127.0.0.1:*",
                                true, "pull", 5);
  ASSERT_TRUE(pull.status().ok());
  std::atomic<uint64_t> got{0};
  std::thread reader([&] {
    while (got < 500) {
      if (pull.Receive(2000ms))
        ++got;
      else
        break;
    }
  });
  mtc::transport::Pusher push(ctx, pull.endpoint(), false, mtc::transport::OverflowPolicy::kBlock,
                              5, Millis(2000));
  mtc::v1::TransitionBatch b;
  b.add_reward(1.0f);
  for (int i = 0; i < 500; ++i) push.Send(b);
  reader.join();
  EXPECT_EQ(push.dropped(), 0u);
  EXPECT_EQ(got.load(), 500u);
}

TEST(Codec, DecodeRejectsWithNamedReasons) {
  auto empty = mtc::transport::Decode("", 0);
  EXPECT_EQ(empty.status().code(), mtc::StatusCode::kDataLoss);
  mtc::v1::Envelope no_type;
  no_type.set_version(mtc::v1::PROTOCOL_VERSION_CURRENT);
  std::string s = no_type.SerializeAsString();
  auto r = mtc::transport::Decode(s.data(), s.size());
  EXPECT_EQ(r.status().code(), mtc::StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("payload_type"), std::string::npos);
  // Wrong payload type is named.
  mtc::v1::Heartbeat hb;
  std::string f = mtc::transport::Encode(hb);
  auto env = mtc::transport::Decode(f.data(), f.size());
  ASSERT_TRUE(env.ok());
  mtc::v1::PolicyWeights w;
  auto st = mtc::transport::Unpack(*env, &w);
  EXPECT_NE(st.message().find("mtc.v1.Heartbeat"), std::string::npos);
}

TEST(Shutdown, ContextShutdownUnblocksReceive) {
  zmq::context_t ctx;
  mtc::transport::Receiver pull(ctx, mtc::transport::Receiver::Kind::kPull, "inproc://shut", true,
                                "pull");
  std::thread t([&] {
    std::this_thread::sleep_for(100ms);
    ctx.shutdown();
  });
  auto start = mtc::transport::Clock::now();
  EXPECT_FALSE(pull.Receive(Millis(10000)).has_value());
  EXPECT_LT(mtc::transport::Clock::now() - start, 5000ms);
  t.join();
}

}  // namespace
