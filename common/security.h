// Authentication of mtc's ZeroMQ endpoints with CURVE (libzmq + libsodium).
//
// Model: every process that binds a socket peers can reach over the network
// (mtc-server's client and cluster APIs, the learner's data sockets) is a
// CURVE server with a key pair; every process that connects (mtc, workers,
// learners) is a CURVE client with its own key pair and the server's public
// key. A bound socket names an allow-list (ZAP domain): the ZapHandler of its
// context accepts a connecting peer only when its public key is on that list,
// so a peer without an allowed key completes no handshake and gets no frame
// through (it sees a timeout, which RequestClient turns into a message that
// names the cause when the socket monitor saw one).
//
// Policy (SocketSecurity, enforced where sockets bind): a process with keys
// uses CURVE on every TCP socket, loopback included; without keys it binds
// loopback, ipc:// and inproc:// in plain text (the local default), and a
// TCP bind beyond loopback is refused unless allow_plain_remote is set (the
// user asked for plain text explicitly, e.g. on an isolated network).
//
// Key files (written by `mtc keygen`): NAME.key holds the Z85 secret key on
// one line (mode 0600), NAME.pub holds "PUBLIC NAME" on one line, which is
// also an allow-list line. An allow-list file has one public key per line,
// optionally followed by a name. Lines starting with '#' are comments unless
// they start with a whole key ('#' is a Z85 character); no trailing comments.
#pragma once

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <zmq.hpp>

#include "common/status.h"

namespace mtc {
class Flags;
}

namespace mtc::transport {

// Length of a Z85-encoded CURVE key.
inline constexpr size_t kCurveKeyZ85Len = 40;
// ZAP domains of mtc's bound sockets: the allow-list each one checks.
inline constexpr const char* kClientsDomain = "mtc-clients";
inline constexpr const char* kMembersDomain = "mtc-members";

// True when this libzmq was built with CURVE (zmq_has("curve")).
bool CurveAvailable();
// FailedPrecondition naming the library when CURVE is unavailable.
Status RequireCurve(const std::string& why);

struct CurveKeyPair {
  std::string public_key;  // Z85, 40 characters
  std::string secret_key;  // Z85, 40 characters
  bool empty() const { return secret_key.empty(); }
};

// A fresh key pair (zmq_curve_keypair).
StatusOr<CurveKeyPair> GenerateCurveKeyPair();
// InvalidArgument naming `what` unless `z85` is 40 Z85 characters.
Status ValidateCurveKey(const std::string& z85, const std::string& what);
// The key pair of a Z85 secret key (the public key is derived).
StatusOr<CurveKeyPair> KeyPairFromSecret(const std::string& secret_z85);

// Writes NAME.key (secret, mode 0600) and NAME.pub ("PUBLIC NAME") for
// `base` = ".../NAME". AlreadyExists-style FailedPrecondition when either
// file exists and !overwrite; nothing is left half-written on failure.
Status WriteKeyFiles(const std::string& base, const CurveKeyPair& keys, bool overwrite);
// Reads a secret key file (first non-comment line). Errors name the file;
// a file readable by group or others is accepted with a warning.
StatusOr<CurveKeyPair> ReadSecretKeyFile(const std::string& path);
// A public key given as 40 Z85 characters, or the path of a file whose first
// non-comment line starts with one (a NAME.pub).
StatusOr<std::string> ReadPublicKey(const std::string& text_or_path);

// Public key (Z85) -> name, for log lines and the ZAP user id.
using AllowList = std::map<std::string, std::string>;
// Reads an allow-list file; InvalidArgument names file:line of a bad key.
StatusOr<AllowList> ReadAllowList(const std::string& path);

// True for endpoints only this machine can reach: ipc://, inproc://, and
// tcp:// on 127.0.0.0/8, [::1] or localhost. tcp://*, 0.0.0.0, an interface
// name or any other address is not local.
bool IsLocalEndpoint(const std::string& endpoint);

// How one socket is secured.
struct SocketSecurity {
  CurveKeyPair keys;                        // this side's key pair; empty: plain text
  std::string server_key;                   // connecting side: the bound peer's public key
  std::string zap_domain = kMembersDomain;  // binding side: the allow-list checked
  bool allow_plain_remote = false;          // binding side: see the policy above

  bool curve() const { return !keys.empty(); }
};

// Sets the CURVE options for a socket that will bind `endpoint`, or refuses
// a plain non-local bind (FailedPrecondition naming the endpoint and the
// flags to give). A CURVE server socket needs a ZapHandler on `ctx`
// (MTC_CHECK: without one libzmq would accept any client key).
Status SecureForBind(zmq::context_t& ctx, zmq::socket_t& socket, const SocketSecurity& security,
                     const std::string& endpoint);
// Sets the CURVE client options when security.server_key is set
// (FailedPrecondition when it is set but this side has no key pair).
Status SecureForConnect(zmq::socket_t& socket, const SocketSecurity& security);

// The ZAP handler of one zmq context (RFC 27, inproc://zeromq.zap.01): a
// thread that answers libzmq's authentication requests for every CURVE
// server socket of the context, accepting a client key only when it is on
// the allow-list of the socket's domain. Unknown domains and mechanisms
// other than CURVE are refused. Refusals are logged (rate-limited) with the
// key and the peer address.
class ZapHandler {
 public:
  // Binds the ZAP endpoint on `ctx` and starts the thread. Unavailable when
  // the context has a handler already. The handler must be destroyed before
  // the context is closed.
  static StatusOr<std::unique_ptr<ZapHandler>> Start(zmq::context_t& ctx);
  ~ZapHandler();
  ZapHandler(const ZapHandler&) = delete;
  ZapHandler& operator=(const ZapHandler&) = delete;

  // Replaces the keys allowed in `domain`. Thread-safe; applies to
  // handshakes that start afterwards.
  void Allow(const std::string& domain, AllowList keys);
  uint64_t accepted() const { return accepted_.load(); }
  uint64_t refused() const { return refused_.load(); }
  // True when `ctx` has a running ZapHandler.
  static bool Running(zmq::context_t& ctx);

 private:
  explicit ZapHandler(zmq::context_t& ctx);
  void Loop();

  zmq::context_t& ctx_;
  zmq::socket_t socket_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::mutex mu_;
  std::map<std::string, AllowList> domains_;  // guarded by mu_
  std::atomic<uint64_t> accepted_{0}, refused_{0};
  std::map<std::string, std::chrono::steady_clock::time_point> last_log_;  // thread only
};

// The flags every mtc executable takes for its own keys:
//   --curve-secret FILE     this process's secret key (env MTC_CURVE_SECRET)
//   --curve-server-key KEY  the server's public key, Z85 text or a .pub file
//                           (env MTC_CURVE_SERVER_KEY); connecting processes
void AddCurveFlags(Flags& flags, bool connects);
// The key pair of --curve-secret (empty when not given) and, with
// `connects`, --curve-server-key. InvalidArgument names the flag and file;
// FailedPrecondition when keys are given but CURVE is unavailable, or only
// one of the two is given by a connecting process. `fallback_server_key`
// stands in for a missing --curve-server-key when --curve-secret is given.
StatusOr<SocketSecurity> CurveFromFlags(const Flags& flags, bool connects,
                                        const std::string& fallback_server_key = "");

// Hint appended to "no reply" errors of connecting sides.
inline constexpr const char* kCurveHint =
    "if the server requires CURVE keys, check --curve-secret and --curve-server-key";

}  // namespace mtc::transport
