#include "common/security.h"

#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <sys/stat.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <random>
#include <set>
#include <sstream>
#include <vector>
#include <zmq_addon.hpp>

#include "common/file_util.h"
#include "common/flags.h"

namespace mtc::transport {
namespace {

constexpr const char* kZapEndpoint = "inproc://zeromq.zap.01";

std::mutex g_running_mu;
std::set<void*> g_running;  // contexts with a ZapHandler; guarded by g_running_mu

bool IsZ85Char(char c) {
  static const std::string kAlphabet =
      "0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ.-:+=^!/*?&<>()[]{}@%$#";
  return kAlphabet.find(c) != std::string::npos;
}

std::string Trim(const std::string& s) {
  size_t b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return "";
  size_t e = s.find_last_not_of(" \t\r\n");
  return s.substr(b, e - b + 1);
}

std::string FirstToken(const std::string& line) {
  return line.substr(0, line.find_first_of(" \t"));
}

// Lines of `text` without blanks and comments, with their 1-based numbers.
// '#' is a Z85 character, so a line starting with '#' is a comment unless its
// first token is a whole Z85 key.
std::vector<std::pair<int, std::string>> ContentLines(const std::string& text) {
  std::vector<std::pair<int, std::string>> out;
  std::istringstream in(text);
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    line = Trim(line);
    if (line.empty()) continue;
    if (line[0] == '#' && !ValidateCurveKey(FirstToken(line), "").ok()) continue;
    out.emplace_back(n, line);
  }
  return out;
}

// Writes `bytes` to `path` with `mode`, atomically (temp file + rename, or
// link when an existing file must not be replaced).
Status WriteWithMode(const std::string& path, const std::string& bytes, mode_t mode,
                     bool overwrite) {
  std::random_device rd;
  const std::string tmp = path + ".tmp." + std::to_string(getpid()) + "." + std::to_string(rd());
  int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, mode);
  if (fd < 0) return Unavailable("cannot create " + tmp + ": " + std::strerror(errno));
  (void)::fchmod(fd, mode);  // the umask must not widen or narrow it
  bool ok = ::write(fd, bytes.data(), bytes.size()) == static_cast<ssize_t>(bytes.size());
  ok = ::fsync(fd) == 0 && ok;
  ok = ::close(fd) == 0 && ok;
  if (!ok) {
    std::string err = std::strerror(errno);
    ::unlink(tmp.c_str());
    return Unavailable("cannot write " + path + ": " + err);
  }
  int rc = overwrite ? ::rename(tmp.c_str(), path.c_str()) : ::link(tmp.c_str(), path.c_str());
  std::string err = std::strerror(errno);
  if (!overwrite || rc != 0) ::unlink(tmp.c_str());
  if (rc != 0) {
    if (!overwrite && err == std::strerror(EEXIST)) {
      return FailedPrecondition(path + " exists already (give --force to replace it)");
    }
    return Unavailable("cannot create " + path + ": " + err);
  }
  return Status::Ok();
}

}  // namespace

bool CurveAvailable() { return zmq_has("curve") != 0; }

Status RequireCurve(const std::string& why) {
  if (CurveAvailable()) return Status::Ok();
  int major = 0, minor = 0, patch = 0;
  zmq_version(&major, &minor, &patch);
  return FailedPrecondition(why + ", but this libzmq " + std::to_string(major) + "." +
                            std::to_string(minor) + "." + std::to_string(patch) +
                            " was built without CURVE (zmq_has(\"curve\") is false; install a "
                            "libzmq built with libsodium)");
}

StatusOr<CurveKeyPair> GenerateCurveKeyPair() {
  MTC_RETURN_IF_ERROR(RequireCurve("a CURVE key pair was asked for"));
  std::array<char, kCurveKeyZ85Len + 1> pub{}, sec{};
  if (zmq_curve_keypair(pub.data(), sec.data()) != 0) {
    return Internal(std::string("zmq_curve_keypair failed: ") + zmq_strerror(zmq_errno()));
  }
  return CurveKeyPair{pub.data(), sec.data()};
}

Status ValidateCurveKey(const std::string& z85, const std::string& what) {
  if (z85.size() != kCurveKeyZ85Len) {
    return InvalidArgument(what + ": a CURVE key is " + std::to_string(kCurveKeyZ85Len) +
                           " Z85 characters, got " + std::to_string(z85.size()));
  }
  for (char c : z85) {
    if (!IsZ85Char(c)) return InvalidArgument(what + ": '" + std::string(1, c) + "' is not Z85");
  }
  std::array<uint8_t, 32> raw{};
  if (zmq_z85_decode(raw.data(), z85.c_str()) == nullptr) {
    return InvalidArgument(what + ": not a valid Z85 key");
  }
  return Status::Ok();
}

StatusOr<CurveKeyPair> KeyPairFromSecret(const std::string& secret_z85) {
  MTC_RETURN_IF_ERROR(ValidateCurveKey(secret_z85, "secret key"));
  MTC_RETURN_IF_ERROR(RequireCurve("a CURVE secret key was given"));
  std::array<char, kCurveKeyZ85Len + 1> pub{};
  if (zmq_curve_public(pub.data(), secret_z85.c_str()) != 0) {
    return InvalidArgument(std::string("cannot derive the public key: ") +
                           zmq_strerror(zmq_errno()));
  }
  return CurveKeyPair{pub.data(), secret_z85};
}

Status WriteKeyFiles(const std::string& base, const CurveKeyPair& keys, bool overwrite) {
  namespace fs = std::filesystem;
  const std::string key_path = base + ".key", pub_path = base + ".pub";
  std::error_code ec;
  if (!overwrite) {
    for (const auto& p : {key_path, pub_path}) {
      if (fs::exists(p, ec))
        return FailedPrecondition(p + " exists already (give --force to replace it)");
    }
  }
  fs::path parent = fs::path(base).parent_path();
  if (!parent.empty()) fs::create_directories(parent, ec);
  const std::string name = fs::path(base).filename().string();
  MTC_RETURN_IF_ERROR(WriteWithMode(key_path,
                                    "# mtc CURVE secret key '" + name +
                                        "' (keep private)\n# public " + keys.public_key + "\n" +
                                        keys.secret_key + "\n",
                                    0600, overwrite));
  Status st = WriteWithMode(pub_path, keys.public_key + " " + name + "\n", 0644, overwrite);
  if (!st.ok()) ::unlink(key_path.c_str());
  return st;
}

StatusOr<CurveKeyPair> ReadSecretKeyFile(const std::string& path) {
  struct stat sb {};
  if (::stat(path.c_str(), &sb) != 0) {
    return InvalidArgument("secret key file " + path + ": " + std::strerror(errno));
  }
  if ((sb.st_mode & 077) != 0) {
    spdlog::warn("secret key file {} is readable by group or others (mode {:o}); chmod 600 it",
                 path, sb.st_mode & 0777);
  }
  auto text = ReadFile(path);
  if (!text.ok())
    return InvalidArgument("secret key file " + path + ": " + text.status().message());
  auto lines = ContentLines(*text);
  if (lines.empty()) return InvalidArgument("secret key file " + path + " holds no key");
  const std::string key = FirstToken(lines.front().second);
  if (auto st = ValidateCurveKey(key, path + ":" + std::to_string(lines.front().first)); !st.ok())
    return st;
  auto pair = KeyPairFromSecret(key);
  if (!pair.ok()) return Status(pair.status().code(), path + ": " + pair.status().message());
  return pair;
}

StatusOr<std::string> ReadPublicKey(const std::string& text_or_path) {
  if (ValidateCurveKey(text_or_path, "").ok()) return text_or_path;
  auto text = ReadFile(text_or_path);
  if (!text.ok()) {
    return InvalidArgument("'" + text_or_path +
                           "' is neither a 40-character Z85 public key nor a readable file");
  }
  auto lines = ContentLines(*text);
  if (lines.empty()) return InvalidArgument("public key file " + text_or_path + " holds no key");
  const std::string key = FirstToken(lines.front().second);
  MTC_RETURN_IF_ERROR(
      ValidateCurveKey(key, text_or_path + ":" + std::to_string(lines.front().first)));
  return key;
}

StatusOr<AllowList> ReadAllowList(const std::string& path) {
  auto text = ReadFile(path);
  if (!text.ok()) return InvalidArgument("allow-list " + path + ": " + text.status().message());
  AllowList out;
  for (const auto& [n, line] : ContentLines(*text)) {
    const std::string key = FirstToken(line);
    MTC_RETURN_IF_ERROR(ValidateCurveKey(key, "allow-list " + path + ":" + std::to_string(n)));
    std::string name = key.size() < line.size() ? Trim(line.substr(key.size())) : "";
    out[key] = name.empty() ? key.substr(0, 8) : name;
  }
  return out;
}

bool IsLocalEndpoint(const std::string& endpoint) {
  if (endpoint.rfind("ipc://", 0) == 0 || endpoint.rfind("inproc://", 0) == 0) return true;
  if (endpoint.rfind("tcp://", 0) != 0) return false;
  std::string host = endpoint.substr(6);
  // A connect endpoint may name a source: tcp://src;dst. The bound side is dst.
  if (auto semi = host.find(';'); semi != std::string::npos) host = host.substr(semi + 1);
  if (!host.empty() && host.front() == '[') {
    auto close = host.find(']');
    if (close == std::string::npos) return false;
    return host.substr(1, close - 1) == "::1";
  }
  host = host.substr(0, host.rfind(':'));
  if (host == "localhost") return true;
  // 127.0.0.0/8, written as a dotted quad.
  if (host.rfind("127.", 0) != 0) return false;
  int parts = 0;
  std::istringstream in(host);
  std::string part;
  while (std::getline(in, part, '.')) {
    if (part.empty() || part.size() > 3 ||
        part.find_first_not_of("0123456789") != std::string::npos || std::stoi(part) > 255)
      return false;
    ++parts;
  }
  return parts == 4;
}

Status SecureForBind(zmq::context_t& ctx, zmq::socket_t& socket, const SocketSecurity& security,
                     const std::string& endpoint) {
  if (!security.curve()) {
    if (endpoint.rfind("tcp://", 0) == 0 && !IsLocalEndpoint(endpoint)) {
      if (!security.allow_plain_remote) {
        return FailedPrecondition(
            "refusing to bind " + endpoint +
            " without CURVE keys: anyone who can reach it could use it. Give this process a key "
            "pair (--curve-secret FILE, from `mtc keygen`) and allow-lists, bind 127.0.0.1, or "
            "pass --allow-plain-remote to accept unauthenticated plain text");
      }
      spdlog::warn("binding {} in PLAIN TEXT without authentication (--allow-plain-remote)",
                   endpoint);
    }
    return Status::Ok();
  }
  MTC_RETURN_IF_ERROR(RequireCurve("CURVE keys are configured for " + endpoint));
  MTC_CHECK(ZapHandler::Running(ctx),
            "a CURVE server socket needs a ZapHandler on its context (allow-lists unenforced)");
  MTC_CHECK(!security.zap_domain.empty(), "a CURVE server socket needs a ZAP domain");
  try {
    socket.set(zmq::sockopt::curve_server, 1);
    socket.set(zmq::sockopt::curve_secretkey, security.keys.secret_key);
    socket.set(zmq::sockopt::zap_domain, security.zap_domain);
  } catch (const zmq::error_t& e) {
    return InvalidArgument("cannot set CURVE server options on " + endpoint + ": " + e.what());
  }
  return Status::Ok();
}

Status SecureForConnect(zmq::socket_t& socket, const SocketSecurity& security) {
  if (security.server_key.empty()) return Status::Ok();
  if (!security.curve()) {
    return FailedPrecondition(
        "the server's public key is known but this process has no key pair (give "
        "--curve-secret FILE, from `mtc keygen`)");
  }
  MTC_RETURN_IF_ERROR(RequireCurve("CURVE keys are configured"));
  MTC_RETURN_IF_ERROR(ValidateCurveKey(security.server_key, "server public key"));
  try {
    socket.set(zmq::sockopt::curve_serverkey, security.server_key);
    socket.set(zmq::sockopt::curve_publickey, security.keys.public_key);
    socket.set(zmq::sockopt::curve_secretkey, security.keys.secret_key);
  } catch (const zmq::error_t& e) {
    return InvalidArgument(std::string("cannot set CURVE client options: ") + e.what());
  }
  return Status::Ok();
}

// ---------------------------------------------------------------- ZapHandler

ZapHandler::ZapHandler(zmq::context_t& ctx) : ctx_(ctx), socket_(ctx, zmq::socket_type::rep) {
  socket_.set(zmq::sockopt::linger, 0);
}

StatusOr<std::unique_ptr<ZapHandler>> ZapHandler::Start(zmq::context_t& ctx) {
  MTC_RETURN_IF_ERROR(RequireCurve("a ZAP handler was asked for"));
  std::unique_ptr<ZapHandler> h(new ZapHandler(ctx));
  try {
    h->socket_.bind(kZapEndpoint);
  } catch (const zmq::error_t& e) {
    return Unavailable(std::string("cannot bind the ZAP handler ") + kZapEndpoint + ": " +
                       e.what() + " (one handler per context)");
  }
  {
    std::lock_guard<std::mutex> l(g_running_mu);
    g_running.insert(ctx.handle());
  }
  h->thread_ = std::thread([p = h.get()] { p->Loop(); });
  return h;
}

ZapHandler::~ZapHandler() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  std::lock_guard<std::mutex> l(g_running_mu);
  g_running.erase(ctx_.handle());
}

bool ZapHandler::Running(zmq::context_t& ctx) {
  std::lock_guard<std::mutex> l(g_running_mu);
  return g_running.count(ctx.handle()) > 0;
}

void ZapHandler::Allow(const std::string& domain, AllowList keys) {
  std::lock_guard<std::mutex> l(mu_);
  domains_[domain] = std::move(keys);
}

void ZapHandler::Loop() {
  std::vector<zmq::message_t> frames;
  while (!stop_) {
    zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
    try {
      zmq::poll(&item, 1, std::chrono::milliseconds(100));
      if ((item.revents & ZMQ_POLLIN) == 0) continue;
      frames.clear();
      if (!zmq::recv_multipart(socket_, std::back_inserter(frames), zmq::recv_flags::dontwait))
        continue;
    } catch (const zmq::error_t&) {
      break;  // context shut down
    }
    // RFC 27: version, request id, domain, address, identity, mechanism, credentials...
    std::string version = frames.size() > 0 ? frames[0].to_string() : "";
    std::string request_id = frames.size() > 1 ? frames[1].to_string() : "";
    std::string domain = frames.size() > 2 ? frames[2].to_string() : "";
    std::string address = frames.size() > 3 ? frames[3].to_string() : "";
    std::string mechanism = frames.size() > 5 ? frames[5].to_string() : "";
    std::string code = "400", text, user;
    std::string key;
    if (version != "1.0" || frames.size() < 6) {
      text = "malformed ZAP request";
    } else if (mechanism != "CURVE" || frames.size() < 7 || frames[6].size() != 32) {
      text = "mechanism " + mechanism + " is not accepted (CURVE only)";
    } else {
      std::array<char, kCurveKeyZ85Len + 1> z85{};
      zmq_z85_encode(z85.data(), static_cast<const uint8_t*>(frames[6].data()), 32);
      key = z85.data();
      std::lock_guard<std::mutex> l(mu_);
      auto d = domains_.find(domain);
      if (d == domains_.end()) {
        text = "no allow-list for domain " + domain;
      } else if (auto k = d->second.find(key); k == d->second.end()) {
        text = "public key not allowed";
      } else {
        code = "200";
        text = "OK";
        user = k->second;
      }
    }
    if (code == "200") {
      ++accepted_;
      spdlog::debug("ZAP: accepted {} ({}) from {} on {}", user, key, address, domain);
    } else {
      ++refused_;
      auto now = std::chrono::steady_clock::now();
      auto& last = last_log_[key + domain];
      if (last_log_.size() > 4096) last_log_.clear();
      if (last.time_since_epoch().count() == 0 || now - last >= std::chrono::minutes(1)) {
        last_log_[key + domain] = now;
        spdlog::warn("CURVE: refused {} key {} from {} on {}: {} ({} refused so far)", mechanism,
                     key.empty() ? "-" : key, address, domain, text, refused_.load());
      }
    }
    std::array<zmq::const_buffer, 6> reply{zmq::str_buffer("1.0"), zmq::buffer(request_id),
                                           zmq::buffer(code),      zmq::buffer(text),
                                           zmq::buffer(user),      zmq::const_buffer(nullptr, 0)};
    try {
      (void)zmq::send_multipart(socket_, reply, zmq::send_flags::dontwait);
    } catch (const zmq::error_t&) {
      break;
    }
  }
  socket_.close();
}

// ---------------------------------------------------------------- flags

void AddCurveFlags(Flags& flags, bool connects) {
  const char* secret = std::getenv("MTC_CURVE_SECRET");
  flags.Add("curve-secret", secret ? secret : "",
            "this process's CURVE secret key file, from `mtc keygen` ($MTC_CURVE_SECRET); "
            "enables CURVE on every TCP socket");
  if (connects) {
    const char* server = std::getenv("MTC_CURVE_SERVER_KEY");
    flags.Add("curve-server-key", server ? server : "",
              "the server's CURVE public key: 40 Z85 characters or its .pub file "
              "($MTC_CURVE_SERVER_KEY)");
  }
}

StatusOr<SocketSecurity> CurveFromFlags(const Flags& flags, bool connects,
                                        const std::string& fallback_server_key) {
  SocketSecurity sec;
  const std::string secret = flags.Get("curve-secret");
  if (!secret.empty()) {
    auto keys = ReadSecretKeyFile(secret);
    if (!keys.ok()) {
      return Status(keys.status().code(), "--curve-secret: " + keys.status().message());
    }
    sec.keys = std::move(keys).value();
  }
  if (connects) {
    std::string server = flags.Get("curve-server-key");
    if (server.empty() && sec.curve()) server = fallback_server_key;
    if (!server.empty()) {
      auto key = ReadPublicKey(server);
      if (!key.ok()) return InvalidArgument("--curve-server-key: " + key.status().message());
      sec.server_key = *key;
    }
    if (sec.curve() != !sec.server_key.empty()) {
      return FailedPrecondition(sec.curve()
                                    ? "--curve-secret is given but --curve-server-key is not: "
                                      "the server's public key is needed to connect with CURVE"
                                    : "--curve-server-key is given but --curve-secret is not: "
                                      "this process needs its own key pair (`mtc keygen`)");
    }
  }
  return sec;
}

}  // namespace mtc::transport
