// ZeroMQ transport shared by every mtc process.
//
// Every frame that carries data is one serialized mtc.v1.Envelope (see
// proto/mtc/v1/common.proto). Decoding is strict: a frame that is not a valid
// Envelope of kProtocolVersion, or whose payload does not parse as the type it
// names, is rejected with a counted error and never crashes the process.
// Request sockets answer such a frame with an Error; PULL/SUB drop and count.
// Rejections are logged at most once per peer per minute.
//
// Threading: every class here owns one zmq socket and must be used from one
// thread at a time (zmq(7)). All sockets use ZMQ_LINGER 0 and bounded
// high-water marks. Closing the zmq::context_t (context.shutdown()) makes
// blocked calls return with kCancelled.
#pragma once

#include <google/protobuf/message.h>

#include <chrono>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "common/security.h"
#include "common/status.h"
#include "mtc/v1/common.pb.h"

namespace mtc::transport {

using Clock = std::chrono::steady_clock;
using Millis = std::chrono::milliseconds;

// Default high-water marks (messages) for data and control sockets.
inline constexpr int kDefaultHwm = 1000;
// Largest frame any mtc socket accepts (ZMQ_MAXMSGSIZE). A peer that sends a
// larger one is disconnected by ZeroMQ before the frame is buffered, so no
// peer can make a process allocate without bound. The largest legitimate
// frames are artifact chunks (1 MiB) and policy weights (~0.3 MiB at
// [256, 256]).
inline constexpr int64_t kMaxFrameBytes = 64ll << 20;
// Requests to a RouterServer (client API, cluster API, weights snapshot):
// at most this many bytes in all frames of one message together, and at
// most kMaxRequestFrames frames (routing id, delimiter, envelope). Larger
// ones are discarded frame by frame as they are read (never buffered whole),
// answered with an error naming the limit and counted.
inline constexpr int64_t kMaxRequestBytes = 16ll << 20;
inline constexpr size_t kMaxRequestFrames = 4;

// Wall-clock time, ms since the Unix epoch (Envelope.sent_unix_ms, job times).
int64_t NowUnixMs();

// Serializes `msg` into an Envelope frame of the current protocol version.
std::string Encode(const google::protobuf::Message& msg, uint64_t request_id = 0,
                   const std::string& sender_id = "", const std::string& session = "");
// An Envelope frame carrying only an Error.
std::string EncodeError(mtc::v1::ErrorCode code, const std::string& message,
                        uint64_t request_id = 0, const std::string& sender_id = "");

// Parses and validates one frame: DataLoss for bytes that are not an
// Envelope, FailedPrecondition for a wrong protocol version.
StatusOr<mtc::v1::Envelope> Decode(const void* data, size_t size);

// Unpacks the payload of `env` into `out`. InvalidArgument when the envelope
// carries an Error (its message is passed on), a different payload_type, or
// bytes that do not parse as `out`'s type.
Status Unpack(const mtc::v1::Envelope& env, google::protobuf::Message* out);

// Maps an Error message to a Status and back.
Status StatusFromError(const mtc::v1::Error& error);
mtc::v1::ErrorCode ErrorCodeFromStatus(const Status& status);

// Binds `socket` to `endpoint` (which may be "tcp://127.0.0.1:*" or
// "ipc://..." or "inproc://...") and returns the endpoint actually bound,
// e.g. "tcp://127.0.0.1:40123". Unavailable when the bind fails. Plain: the
// socket classes below apply SocketSecurity (common/security.h) first.
StatusOr<std::string> Bind(zmq::socket_t& socket, const std::string& endpoint);

// Applies the mtc defaults: linger 0, send/receive HWM, kMaxFrameBytes.
void ConfigureSocket(zmq::socket_t& socket, int hwm = kDefaultHwm);

// Counts rejected frames and rate-limits their log lines (one per peer per
// minute). Not thread-safe; owned by the socket wrapper.
class RejectCounter {
 public:
  explicit RejectCounter(std::string socket_name) : name_(std::move(socket_name)) {}
  void Reject(const std::string& peer, const Status& why);
  uint64_t count() const { return count_; }

 private:
  std::string name_;
  uint64_t count_ = 0;
  std::map<std::string, Clock::time_point> last_log_;
};

// Client side of request/reply: a DEALER socket that sends [empty, envelope]
// and waits for the reply with the same request_id (stale replies are
// dropped). Works against RouterServer and plain REP sockets. With
// security.server_key set it is a CURVE client; a socket monitor records
// failed handshakes so that a timeout names the cause (key refused by the
// server's allow-list, server requires CURVE, ...).
class RequestClient {
 public:
  RequestClient(zmq::context_t& ctx, std::string endpoint, std::string sender_id,
                SocketSecurity security = {});
  ~RequestClient();
  // Sends `request` and blocks up to `timeout` for the reply envelope.
  // Unavailable on timeout (the socket is then re-created so that a late
  // reply can not be mistaken for the next one; the message names a failed
  // handshake when one was seen, else hints at CURVE keys; a handshake the
  // server refused, key not allowed or CURVE required, fails at once); Cancelled on
  // context shutdown; FailedPrecondition for unusable security settings.
  // Error replies are returned as an Envelope with `error` set.
  StatusOr<mtc::v1::Envelope> CallRaw(const google::protobuf::Message& request, Millis timeout);
  // CallRaw + Unpack; Error replies become a non-OK Status.
  Status Call(const google::protobuf::Message& request, google::protobuf::Message* reply,
              Millis timeout);
  const std::string& endpoint() const { return endpoint_; }
  uint64_t rejected() const { return rejects_.count(); }
  // Envelope.session of every later request (the cluster API's member token).
  void set_session(std::string session) { session_ = std::move(session); }

 private:
  void Reset();
  // Reads the monitor's events into handshake_why_; true when one says the
  // server refused the handshake for good (key not allowed, CURVE required).
  bool DrainMonitor();
  zmq::context_t& ctx_;
  std::string endpoint_, sender_id_, session_;
  SocketSecurity security_;
  Status status_;
  std::optional<zmq::socket_t> socket_;
  std::optional<zmq::socket_t> monitor_;
  std::string handshake_why_;
  uint64_t next_id_ = 1;
  RejectCounter rejects_;
};

// One request received by a RouterServer.
struct Request {
  std::string identity;  // ROUTER routing id of the peer
  mtc::v1::Envelope envelope;
};

// Server side of request/reply over a ROUTER socket. Malformed frames and
// wrong versions are answered with an Error automatically, counted, and not
// returned to the caller.
class RouterServer {
 public:
  // With security.keys set it is a CURVE server checking security.zap_domain.
  RouterServer(zmq::context_t& ctx, const std::string& endpoint, std::string name,
               int hwm = kDefaultHwm, const SocketSecurity& security = {});
  // Unavailable when the bind failed, FailedPrecondition when the security
  // policy refused it (common/security.h); check before use.
  const Status& status() const { return status_; }
  const std::string& endpoint() const { return endpoint_; }
  // Waits up to `timeout` for one valid request. std::nullopt on timeout or
  // when only invalid frames arrived; Cancelled context shutdown also gives
  // nullopt and sets closed().
  std::optional<Request> Receive(Millis timeout);
  // Replies to `req` (non-blocking; dropped when the peer is gone).
  void Reply(const Request& req, const google::protobuf::Message& reply);
  void ReplyError(const Request& req, mtc::v1::ErrorCode code, const std::string& message);
  uint64_t rejected() const { return rejects_.count(); }
  bool closed() const { return closed_; }
  zmq::socket_t& socket() { return socket_; }

 private:
  void SendFrames(const std::string& identity, const std::string& frame);
  zmq::socket_t socket_;
  std::string endpoint_, name_;
  Status status_;
  RejectCounter rejects_;
  bool closed_ = false;
};

// What a sender does when the peer's queue (HWM) is full.
enum class OverflowPolicy {
  kDropAndCount,  // never block: the message is dropped and counted
  kBlock,         // block up to the send timeout, then drop and count
};

// PUB side of weights broadcast (binds).
class Publisher {
 public:
  Publisher(zmq::context_t& ctx, const std::string& endpoint, int hwm = kDefaultHwm,
            const SocketSecurity& security = {});
  const Status& status() const { return status_; }
  const std::string& endpoint() const { return endpoint_; }
  // Never blocks (PUB drops for slow subscribers by design).
  void Publish(const google::protobuf::Message& msg, const std::string& sender_id = "");

 private:
  zmq::socket_t socket_;
  std::string endpoint_;
  Status status_;
  uint64_t seq_ = 0;
};

// Receiving side of PUB/SUB or PUSH/PULL: SUB (connects, subscribes to all)
// or PULL (binds or connects). Invalid frames are dropped and counted.
class Receiver {
 public:
  enum class Kind { kSubscribe, kPull };
  // bind=true binds `endpoint` (read back with endpoint()); else connects.
  // `security` as for RouterServer (bind) or RequestClient (connect).
  Receiver(zmq::context_t& ctx, Kind kind, const std::string& endpoint, bool bind, std::string name,
           int hwm = kDefaultHwm, const SocketSecurity& security = {});
  const Status& status() const { return status_; }
  const std::string& endpoint() const { return endpoint_; }
  // Waits up to `timeout` for one valid envelope; nullopt on timeout.
  // timeout 0 polls without blocking.
  std::optional<mtc::v1::Envelope> Receive(Millis timeout);
  uint64_t rejected() const { return rejects_.count(); }
  uint64_t received() const { return received_; }
  zmq::socket_t& socket() { return socket_; }

 private:
  zmq::socket_t socket_;
  std::string endpoint_;
  Status status_;
  RejectCounter rejects_;
  uint64_t received_ = 0;
};

// PUSH side of transitions (connects, or binds). The queue is bounded by
// `hwm`; when it is full the OverflowPolicy decides.
class Pusher {
 public:
  Pusher(zmq::context_t& ctx, const std::string& endpoint, bool bind, OverflowPolicy policy,
         int hwm = kDefaultHwm, Millis block_timeout = Millis(1000),
         const SocketSecurity& security = {});
  const Status& status() const { return status_; }
  const std::string& endpoint() const { return endpoint_; }
  // True when queued; false when dropped (counted in dropped()).
  bool Send(const google::protobuf::Message& msg, const std::string& sender_id = "");
  uint64_t sent() const { return sent_; }
  uint64_t dropped() const { return dropped_; }
  OverflowPolicy policy() const { return policy_; }

 private:
  zmq::socket_t socket_;
  std::string endpoint_;
  Status status_;
  OverflowPolicy policy_;
  Millis block_timeout_;
  uint64_t seq_ = 0, sent_ = 0, dropped_ = 0;
};

}  // namespace mtc::transport
