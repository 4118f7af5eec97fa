#include "common/transport.h"

#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/wire_format_lite.h>
#include <spdlog/spdlog.h>

#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cstring>
#include <vector>

#include "common/version.h"

namespace mtc::transport {
int64_t NowUnixMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

namespace {

// Polls one socket for input; true when readable. Cancelled context or a
// closed socket make zmq::poll throw ETERM/ENOTSOCK: reported as false with
// *terminated set.
bool PollIn(zmq::socket_t& socket, Millis timeout, bool* terminated) {
  zmq::pollitem_t item{socket.handle(), 0, ZMQ_POLLIN, 0};
  try {
    zmq::poll(&item, 1, timeout);
  } catch (const zmq::error_t& e) {
    if (e.num() == ETERM || e.num() == ENOTSOCK) *terminated = true;
    return false;
  }
  return (item.revents & ZMQ_POLLIN) != 0;
}

// Receives all frames of one message (non-blocking: call after PollIn).
bool RecvMultipart(zmq::socket_t& socket, std::vector<zmq::message_t>* frames, bool* terminated) {
  frames->clear();
  try {
    while (true) {
      zmq::message_t msg;
      auto got = socket.recv(msg, zmq::recv_flags::dontwait);
      if (!got) return !frames->empty();
      bool more = msg.more();
      frames->push_back(std::move(msg));
      if (!more) return true;
    }
  } catch (const zmq::error_t& e) {
    if (e.num() == ETERM || e.num() == ENOTSOCK) *terminated = true;
    return false;
  }
}

// RecvMultipart with bounds: frames past `max_frames` or `max_bytes` (all
// frames together) are read and dropped at once; *oversized says so. The
// first frame (a ROUTER's routing id) is always kept.
// The request_id of an Envelope from the first bytes of its encoding
// (version = 1, then request_id = 2: fields are written in order); 0 when
// it cannot be read there. For answering a request too large to decode.
uint64_t RequestIdFromPrefix(const std::string& prefix) {
  google::protobuf::io::CodedInputStream in(reinterpret_cast<const uint8_t*>(prefix.data()),
                                            static_cast<int>(prefix.size()));
  while (true) {
    const uint32_t tag = in.ReadTag();
    if (tag == 0) return 0;
    const int field = static_cast<int>(tag >> 3), wire = static_cast<int>(tag & 7);
    if (field == 2 && wire == 0) {
      uint64_t id = 0;
      return in.ReadVarint64(&id) ? id : 0;
    }
    if (field != 1 || !google::protobuf::internal::WireFormatLite::SkipField(&in, tag)) return 0;
  }
}

bool RecvMultipartBounded(zmq::socket_t& socket, std::vector<zmq::message_t>* frames,
                          bool* terminated, size_t max_frames, int64_t max_bytes,
                          bool* oversized, int64_t* total_bytes, std::string* last_prefix) {
  frames->clear();
  *oversized = false;
  *total_bytes = 0;
  last_prefix->clear();
  size_t seen = 0;
  try {
    while (true) {
      zmq::message_t msg;
      auto got = socket.recv(msg, zmq::recv_flags::dontwait);
      if (!got) return seen > 0;
      ++seen;
      const bool more = msg.more();
      last_prefix->assign(static_cast<const char*>(msg.data()), std::min<size_t>(msg.size(), 64));
      *total_bytes += static_cast<int64_t>(msg.size());
      if (seen > max_frames || *total_bytes > max_bytes) *oversized = true;
      if (!*oversized || frames->empty()) frames->push_back(std::move(msg));
      if (!more) return true;
    }
  } catch (const zmq::error_t& e) {
    if (e.num() == ETERM || e.num() == ENOTSOCK) *terminated = true;
    return false;
  }
}

StatusOr<std::string> SecureBind(zmq::context_t& ctx, zmq::socket_t& socket,
                                 const std::string& endpoint, const SocketSecurity& security) {
  MTC_RETURN_IF_ERROR(SecureForBind(ctx, socket, security, endpoint));
  return Bind(socket, endpoint);
}

Status SecureConnect(zmq::socket_t& socket, const std::string& endpoint,
                     const SocketSecurity& security) {
  MTC_RETURN_IF_ERROR(SecureForConnect(socket, security));
  try {
    socket.connect(endpoint);
  } catch (const zmq::error_t& e) {
    return Unavailable("cannot connect " + endpoint + ": " + e.what());
  }
  return Status::Ok();
}

}  // namespace

std::string Encode(const google::protobuf::Message& msg, uint64_t request_id,
                   const std::string& sender_id, const std::string& session) {
  mtc::v1::Envelope env;
  env.set_version(static_cast<mtc::v1::ProtocolVersion>(kProtocolVersion));
  env.set_request_id(request_id);
  env.set_sender_id(sender_id);
  if (!session.empty()) env.set_session(session);
  env.set_payload_type(msg.GetTypeName());
  msg.SerializeToString(env.mutable_payload());
  env.set_sent_unix_ms(NowUnixMs());
  return env.SerializeAsString();
}

std::string EncodeError(mtc::v1::ErrorCode code, const std::string& message, uint64_t request_id,
                        const std::string& sender_id) {
  mtc::v1::Envelope env;
  env.set_version(static_cast<mtc::v1::ProtocolVersion>(kProtocolVersion));
  env.set_request_id(request_id);
  env.set_sender_id(sender_id);
  env.mutable_error()->set_code(code);
  env.mutable_error()->set_message(message);
  env.set_sent_unix_ms(NowUnixMs());
  return env.SerializeAsString();
}

StatusOr<mtc::v1::Envelope> Decode(const void* data, size_t size) {
  mtc::v1::Envelope env;
  if (size == 0) return DataLoss("empty frame is not an mtc.v1.Envelope");
  if (size > static_cast<size_t>(INT32_MAX) || !env.ParseFromArray(data, static_cast<int>(size))) {
    return DataLoss("frame of " + std::to_string(size) + " bytes is not a valid mtc.v1.Envelope");
  }
  if (env.version() != kProtocolVersion) {
    return FailedPrecondition("protocol version " + std::to_string(env.version()) +
                              " not supported (this process speaks v" +
                              std::to_string(kProtocolVersion) + ")");
  }
  if (!env.has_error() && env.payload_type().empty()) {
    return DataLoss("envelope has neither payload_type nor error");
  }
  return env;
}

Status StatusFromError(const mtc::v1::Error& error) {
  using mtc::v1::ErrorCode;
  StatusCode code = StatusCode::kInternal;
  switch (error.code()) {
    case mtc::v1::ERROR_CODE_MALFORMED:
      code = StatusCode::kDataLoss;
      break;
    case mtc::v1::ERROR_CODE_VERSION_MISMATCH:
      code = StatusCode::kFailedPrecondition;
      break;
    case mtc::v1::ERROR_CODE_UNKNOWN_TYPE:
    case mtc::v1::ERROR_CODE_INVALID_ARGUMENT:
    case mtc::v1::ERROR_CODE_UNAUTHENTICATED:
      code = StatusCode::kInvalidArgument;
      break;
    case mtc::v1::ERROR_CODE_NOT_FOUND:
      code = StatusCode::kNotFound;
      break;
    case mtc::v1::ERROR_CODE_NOT_READY:
      code = StatusCode::kNotReady;
      break;
    case mtc::v1::ERROR_CODE_UNAVAILABLE:
    case mtc::v1::ERROR_CODE_TIMEOUT:
      code = StatusCode::kUnavailable;
      break;
    default:
      break;
  }
  return Status(code, mtc::v1::ErrorCode_Name(error.code()) + ": " + error.message());
}

mtc::v1::ErrorCode ErrorCodeFromStatus(const Status& status) {
  switch (status.code()) {
    case StatusCode::kOk:
      return mtc::v1::ERROR_CODE_UNSPECIFIED;
    case StatusCode::kInvalidArgument:
      return mtc::v1::ERROR_CODE_INVALID_ARGUMENT;
    case StatusCode::kNotFound:
      return mtc::v1::ERROR_CODE_NOT_FOUND;
    case StatusCode::kNotReady:
      return mtc::v1::ERROR_CODE_NOT_READY;
    case StatusCode::kDataLoss:
      return mtc::v1::ERROR_CODE_MALFORMED;
    case StatusCode::kUnavailable:
      return mtc::v1::ERROR_CODE_UNAVAILABLE;
    case StatusCode::kFailedPrecondition:
      return mtc::v1::ERROR_CODE_INVALID_ARGUMENT;
    default:
      return mtc::v1::ERROR_CODE_INTERNAL;
  }
}

Status Unpack(const mtc::v1::Envelope& env, google::protobuf::Message* out) {
  if (env.has_error()) return StatusFromError(env.error());
  if (env.payload_type() != out->GetTypeName()) {
    return InvalidArgument("expected " + out->GetTypeName() + ", got '" + env.payload_type() + "'");
  }
  if (!out->ParseFromString(env.payload())) {
    return InvalidArgument("payload of " + env.payload_type() + " (" +
                           std::to_string(env.payload().size()) + " bytes) does not parse");
  }
  return Status::Ok();
}

void ConfigureSocket(zmq::socket_t& socket, int hwm) {
  socket.set(zmq::sockopt::linger, 0);
  socket.set(zmq::sockopt::sndhwm, hwm);
  socket.set(zmq::sockopt::rcvhwm, hwm);
  socket.set(zmq::sockopt::maxmsgsize, kMaxFrameBytes);
}

StatusOr<std::string> Bind(zmq::socket_t& socket, const std::string& endpoint) {
  try {
    socket.bind(endpoint);
  } catch (const zmq::error_t& e) {
    return Unavailable("cannot bind " + endpoint + ": " + e.what());
  }
  return socket.get(zmq::sockopt::last_endpoint);
}

void RejectCounter::Reject(const std::string& peer, const Status& why) {
  ++count_;
  auto now = Clock::now();
  auto it = last_log_.find(peer);
  if (it == last_log_.end() || now - it->second >= std::chrono::minutes(1)) {
    if (last_log_.size() > 4096) last_log_.clear();  // bound memory under a flood of peers
    last_log_[peer] = now;
    spdlog::warn("{}: rejected frame from {}: {} ({} rejected so far)", name_,
                 peer.empty() ? "<anonymous>" : peer, why.ToString(), count_);
  }
}

// ---------------------------------------------------------------- RequestClient

RequestClient::RequestClient(zmq::context_t& ctx, std::string endpoint, std::string sender_id,
                             SocketSecurity security)
    : ctx_(ctx),
      endpoint_(std::move(endpoint)),
      sender_id_(std::move(sender_id)),
      security_(std::move(security)),
      rejects_("request-client " + endpoint_) {
  Reset();
}

RequestClient::~RequestClient() {
  if (socket_ && monitor_) (void)zmq_socket_monitor(socket_->handle(), nullptr, 0);
}

void RequestClient::Reset() {
  if (socket_ && monitor_) (void)zmq_socket_monitor(socket_->handle(), nullptr, 0);
  monitor_.reset();
  handshake_why_.clear();
  socket_.reset();
  socket_.emplace(ctx_, zmq::socket_type::dealer);
  ConfigureSocket(*socket_, 100);
  // Failed handshakes are invisible to a DEALER (it just waits): a monitor
  // keeps them so that a timeout can say why.
  static std::atomic<uint64_t> monitor_seq{0};
  const std::string monitor_ep = "inproc://mtc-request-monitor-" + std::to_string(getpid()) + "-" +
                                 std::to_string(++monitor_seq);
  if (zmq_socket_monitor(socket_->handle(), monitor_ep.c_str(),
                         ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL |
                             ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL |
                             ZMQ_EVENT_HANDSHAKE_FAILED_AUTH) == 0) {
    monitor_.emplace(ctx_, zmq::socket_type::pair);
    monitor_->set(zmq::sockopt::linger, 0);
    monitor_->connect(monitor_ep);
  }
  status_ = SecureConnect(*socket_, endpoint_, security_);
}

bool RequestClient::DrainMonitor() {
  if (!monitor_) return false;
  bool definitive = false;
  std::vector<zmq::message_t> frames;
  bool terminated = false;
  while (PollIn(*monitor_, Millis(0), &terminated) &&
         RecvMultipart(*monitor_, &frames, &terminated)) {
    if (frames.empty() || frames[0].size() < 6) continue;
    uint16_t event = 0;
    uint32_t value = 0;
    std::memcpy(&event, frames[0].data(), 2);
    std::memcpy(&value, static_cast<const char*>(frames[0].data()) + 2, 4);
    if (event == ZMQ_EVENT_HANDSHAKE_FAILED_AUTH) {
      handshake_why_ = "the server refused this client's CURVE key (ZAP status " +
                       std::to_string(value) + "): public key " + security_.keys.public_key +
                       " is not on its allow-list; ask its operator to add it";
      definitive = true;
    } else if (event == ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL &&
               value == ZMQ_PROTOCOL_ERROR_ZMTP_MECHANISM_MISMATCH) {
      handshake_why_ = security_.server_key.empty()
                           ? "the server requires CURVE and this client has no keys: give "
                             "--curve-secret FILE and --curve-server-key KEY"
                           : "the server does not use CURVE but this client was given "
                             "--curve-server-key";
      definitive = true;
    } else if (event == ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL &&
               value == ZMQ_PROTOCOL_ERROR_ZMTP_CRYPTOGRAPHIC) {
      handshake_why_ =
          "the CURVE handshake failed cryptographically: is --curve-server-key the server's "
          "public key?";
    } else if (event == ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL && !security_.server_key.empty()) {
      handshake_why_ = "the server dropped the CURVE handshake: is --curve-server-key (" +
                       security_.server_key + ") the server's public key?";
    } else {
      handshake_why_ = "the handshake with the server failed (event " + std::to_string(event) +
                       ", code " + std::to_string(value) + "); " + kCurveHint;
    }
  }
  return definitive;
}

StatusOr<mtc::v1::Envelope> RequestClient::CallRaw(const google::protobuf::Message& request,
                                                   Millis timeout) {
  if (!status_.ok()) return Status(status_.code(), endpoint_ + ": " + status_.message());
  const uint64_t id = next_id_++;
  std::string frame = Encode(request, id, sender_id_, session_);
  try {
    std::array<zmq::const_buffer, 2> parts{zmq::const_buffer(nullptr, 0), zmq::buffer(frame)};
    if (!zmq::send_multipart(*socket_, parts, zmq::send_flags::dontwait)) {
      Reset();
      return Unavailable("cannot send to " + endpoint_ +
                         ": no connected peer, or its queue is full");
    }
  } catch (const zmq::error_t& e) {
    if (e.num() == ETERM) return Cancelled("context shut down");
    return Unavailable(std::string("send to ") + endpoint_ + " failed: " + e.what());
  }
  const auto deadline = Clock::now() + timeout;
  std::vector<zmq::message_t> frames;
  while (true) {
    auto left = std::chrono::duration_cast<Millis>(deadline - Clock::now());
    if (left.count() < 0) left = Millis(0);
    bool terminated = false;
    zmq::pollitem_t items[2] = {{socket_->handle(), 0, ZMQ_POLLIN, 0},
                                {monitor_ ? monitor_->handle() : nullptr, 0, ZMQ_POLLIN, 0}};
    try {
      zmq::poll(items, monitor_ ? 2 : 1, left);
    } catch (const zmq::error_t& e) {
      if (e.num() == ETERM || e.num() == ENOTSOCK) return Cancelled("context shut down");
    }
    // A handshake the server refused (key not allowed, CURVE required) will
    // not succeed by waiting: fail now, naming the cause.
    if (monitor_ && (items[1].revents & ZMQ_POLLIN) && DrainMonitor()) {
      std::string why = handshake_why_;
      Reset();
      return Unavailable("no reply from " + endpoint_ + ": " + why);
    }
    if ((items[0].revents & ZMQ_POLLIN) == 0) {
      if (Clock::now() >= deadline) {
        DrainMonitor();
        std::string why = handshake_why_;
        Reset();
        return Unavailable("no reply from " + endpoint_ + " within " +
                           std::to_string(timeout.count()) + " ms" +
                           (why.empty() ? std::string("; ") + kCurveHint : ": " + why));
      }
      continue;
    }
    if (!RecvMultipart(*socket_, &frames, &terminated)) {
      if (terminated) return Cancelled("context shut down");
      continue;
    }
    const zmq::message_t& last = frames.back();
    auto env = Decode(last.data(), last.size());
    if (!env.ok()) {
      rejects_.Reject(endpoint_, env.status());
      continue;
    }
    if (env->request_id() != id) continue;  // stale reply to an earlier request
    return env;
  }
}

Status RequestClient::Call(const google::protobuf::Message& request,
                           google::protobuf::Message* reply, Millis timeout) {
  auto env = CallRaw(request, timeout);
  if (!env.ok()) return env.status();
  return Unpack(*env, reply);
}

// ---------------------------------------------------------------- RouterServer

RouterServer::RouterServer(zmq::context_t& ctx, const std::string& endpoint, std::string name,
                           int hwm, const SocketSecurity& security)
    : socket_(ctx, zmq::socket_type::router), name_(std::move(name)), rejects_(name_) {
  ConfigureSocket(socket_, hwm);
  socket_.set(zmq::sockopt::maxmsgsize, kMaxRequestBytes);  // per frame; the total below
  auto bound = SecureBind(ctx, socket_, endpoint, security);
  if (bound.ok())
    endpoint_ = *bound;
  else
    status_ = bound.status();
}

void RouterServer::SendFrames(const std::string& identity, const std::string& frame) {
  try {
    std::array<zmq::const_buffer, 3> parts{zmq::buffer(identity), zmq::const_buffer(nullptr, 0),
                                           zmq::buffer(frame)};
    (void)zmq::send_multipart(socket_, parts, zmq::send_flags::dontwait);
  } catch (const zmq::error_t& e) {
    if (e.num() == ETERM || e.num() == ENOTSOCK) closed_ = true;
    // EHOSTUNREACH/EAGAIN: the peer is gone or slow; the reply is dropped.
  }
}

std::optional<Request> RouterServer::Receive(Millis timeout) {
  const auto deadline = Clock::now() + timeout;
  std::vector<zmq::message_t> frames;
  while (!closed_) {
    auto left = std::chrono::duration_cast<Millis>(deadline - Clock::now());
    if (left.count() < 0) left = Millis(0);
    bool terminated = false;
    if (!PollIn(socket_, left, &terminated)) {
      if (terminated) closed_ = true;
      if (terminated || Clock::now() >= deadline) return std::nullopt;
      continue;
    }
    bool oversized = false;
    int64_t total = 0;
    std::string last_prefix;
    if (!RecvMultipartBounded(socket_, &frames, &terminated, kMaxRequestFrames, kMaxRequestBytes,
                              &oversized, &total, &last_prefix)) {
      if (terminated) closed_ = true;
      continue;
    }
    std::string identity = frames.front().to_string();
    if (oversized) {
      const std::string why = "request of " + std::to_string(total) + " bytes in several frames " +
                              "exceeds the limit of " + std::to_string(kMaxRequestBytes) +
                              " bytes and " + std::to_string(kMaxRequestFrames) +
                              " frames per message";
      rejects_.Reject(identity, InvalidArgument(why));
      // The reply names the request when its last frame starts like an
      // envelope, so that the sender can match it.
      SendFrames(identity, EncodeError(mtc::v1::ERROR_CODE_MALFORMED, why,
                                       RequestIdFromPrefix(last_prefix)));
      continue;
    }
    if (frames.size() < 2) {
      rejects_.Reject(identity, DataLoss("message without an envelope frame"));
      continue;
    }
    const zmq::message_t& last = frames.back();
    auto env = Decode(last.data(), last.size());
    if (!env.ok()) {
      rejects_.Reject(identity, env.status());
      auto code = env.status().code() == StatusCode::kFailedPrecondition
                      ? mtc::v1::ERROR_CODE_VERSION_MISMATCH
                      : mtc::v1::ERROR_CODE_MALFORMED;
      SendFrames(identity, EncodeError(code, env.status().message()));
      continue;
    }
    if (env->has_error()) {
      rejects_.Reject(identity, InvalidArgument("request carries an Error, not a payload"));
      SendFrames(identity, EncodeError(mtc::v1::ERROR_CODE_MALFORMED,
                                       "a request must carry a payload", env->request_id()));
      continue;
    }
    return Request{std::move(identity), std::move(env).value()};
  }
  return std::nullopt;
}

void RouterServer::Reply(const Request& req, const google::protobuf::Message& reply) {
  SendFrames(req.identity, Encode(reply, req.envelope.request_id(), name_));
}

void RouterServer::ReplyError(const Request& req, mtc::v1::ErrorCode code,
                              const std::string& message) {
  SendFrames(req.identity, EncodeError(code, message, req.envelope.request_id(), name_));
}

// ---------------------------------------------------------------- Publisher

Publisher::Publisher(zmq::context_t& ctx, const std::string& endpoint, int hwm,
                     const SocketSecurity& security)
    : socket_(ctx, zmq::socket_type::pub) {
  ConfigureSocket(socket_, hwm);
  auto bound = SecureBind(ctx, socket_, endpoint, security);
  if (bound.ok())
    endpoint_ = *bound;
  else
    status_ = bound.status();
}

void Publisher::Publish(const google::protobuf::Message& msg, const std::string& sender_id) {
  std::string frame = Encode(msg, ++seq_, sender_id);
  try {
    (void)socket_.send(zmq::buffer(frame), zmq::send_flags::dontwait);
  } catch (const zmq::error_t&) {
    // PUB never blocks; errors only on shutdown.
  }
}

// ---------------------------------------------------------------- Receiver

Receiver::Receiver(zmq::context_t& ctx, Kind kind, const std::string& endpoint, bool bind,
                   std::string name, int hwm, const SocketSecurity& security)
    : socket_(ctx, kind == Kind::kSubscribe ? zmq::socket_type::sub : zmq::socket_type::pull),
      rejects_(std::move(name)) {
  ConfigureSocket(socket_, hwm);
  if (kind == Kind::kSubscribe) socket_.set(zmq::sockopt::subscribe, "");
  if (bind) {
    auto bound = SecureBind(ctx, socket_, endpoint, security);
    if (bound.ok())
      endpoint_ = *bound;
    else
      status_ = bound.status();
  } else {
    status_ = SecureConnect(socket_, endpoint, security);
    if (status_.ok()) endpoint_ = endpoint;
  }
}

std::optional<mtc::v1::Envelope> Receiver::Receive(Millis timeout) {
  const auto deadline = Clock::now() + timeout;
  std::vector<zmq::message_t> frames;
  while (true) {
    auto left = std::chrono::duration_cast<Millis>(deadline - Clock::now());
    if (left.count() < 0) left = Millis(0);
    bool terminated = false;
    if (!PollIn(socket_, left, &terminated)) {
      if (terminated || Clock::now() >= deadline) return std::nullopt;
      continue;
    }
    if (!RecvMultipart(socket_, &frames, &terminated)) {
      if (terminated) return std::nullopt;
      continue;
    }
    const zmq::message_t& last = frames.back();
    auto env = Decode(last.data(), last.size());
    if (!env.ok()) {
      rejects_.Reject("", env.status());
      continue;
    }
    if (env->has_error()) {
      rejects_.Reject(env->sender_id(), InvalidArgument("data message carries an Error"));
      continue;
    }
    ++received_;
    return std::move(env).value();
  }
}

// ---------------------------------------------------------------- Pusher

Pusher::Pusher(zmq::context_t& ctx, const std::string& endpoint, bool bind, OverflowPolicy policy,
               int hwm, Millis block_timeout, const SocketSecurity& security)
    : socket_(ctx, zmq::socket_type::push), policy_(policy), block_timeout_(block_timeout) {
  ConfigureSocket(socket_, hwm);
  if (policy_ == OverflowPolicy::kBlock) {
    socket_.set(zmq::sockopt::sndtimeo, static_cast<int>(block_timeout_.count()));
  }
  if (bind) {
    auto bound = SecureBind(ctx, socket_, endpoint, security);
    if (bound.ok())
      endpoint_ = *bound;
    else
      status_ = bound.status();
  } else {
    status_ = SecureConnect(socket_, endpoint, security);
    if (status_.ok()) endpoint_ = endpoint;
  }
}

bool Pusher::Send(const google::protobuf::Message& msg, const std::string& sender_id) {
  std::string frame = Encode(msg, ++seq_, sender_id);
  auto flags =
      policy_ == OverflowPolicy::kBlock ? zmq::send_flags::none : zmq::send_flags::dontwait;
  try {
    if (socket_.send(zmq::buffer(frame), flags)) {
      ++sent_;
      return true;
    }
  } catch (const zmq::error_t&) {
    // ETERM on shutdown: counted as dropped.
  }
  ++dropped_;
  return false;
}

}  // namespace mtc::transport
