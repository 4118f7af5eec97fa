// What every command of `mtc` shares: exit codes, the usage text, the
// server endpoint and CURVE flags, the connection (Client), and how a job,
// a state, a time and a peer's text are printed.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

#include "common/flags.h"
#include "common/security.h"
#include "common/status.h"
#include "common/transport.h"
#include "mtc/v1/jobs.pb.h"

namespace mtc::cli {

using namespace std::chrono_literals;

// Exit codes: 0 success; 1 the job failed or was cancelled (watch, submit
// --wait); 2 usage error; 3 server unreachable; 4 request refused by the
// server (invalid spec, unknown job, ...).
inline constexpr int kExitJobFailed = 1, kExitUsage = 2, kExitUnreachable = 3, kExitRefused = 4;

extern const char* const kUsage;

// The options every command takes (they may also come before the command):
// --server and the client's CURVE flags.
void AddGlobalFlags(mtc::Flags& f);
// The client's CURVE settings from its flags; exits 2 naming the flag.
mtc::transport::SocketSecurity CurveOrExit(const mtc::Flags& f);
// Prints `st` as "mtc: CODE: message" on stderr; the exit code it means.
int ExitFor(const mtc::Status& st);

// "running" for JOB_STATE_RUNNING.
std::string StateName(mtc::v1::JobState s);
bool Terminal(mtc::v1::JobState s);
// What the server sends is printed without control characters (an ANSI
// escape in a stored name would otherwise drive the user's terminal).
std::string Safe(const std::string& s);
// The one line of `mtc list` and `mtc status`.
void PrintJob(const mtc::v1::JobStatus& j);
// "1h02m", "3m05s", "42s".
std::string Duration(double s);
// "2026-01-31 12:00:00 UTC"; "-" when unset.
std::string Time(int64_t unix_ms);

// The connection to the server's client API.
class Client {
 public:
  Client(const std::string& endpoint, mtc::transport::SocketSecurity security)
      : rpc_(ctx_, endpoint, "mtc-cli", std::move(security)) {}
  mtc::Status Call(const google::protobuf::Message& req, google::protobuf::Message* reply,
                   std::chrono::milliseconds timeout = 10s) {
    return rpc_.Call(req, reply, timeout);
  }

 private:
  zmq::context_t ctx_;
  mtc::transport::RequestClient rpc_;
};

// One page of a job's events after `after_seq` (WatchJob), with its status.
inline mtc::Status WatchPage(Client& client, const std::string& job_id, uint64_t after_seq,
                             mtc::v1::WatchJobReply* reply, std::chrono::milliseconds timeout) {
  mtc::v1::WatchJob q;
  q.set_job_id(job_id);
  q.set_after_seq(after_seq);
  return client.Call(q, reply, timeout);
}

}  // namespace mtc::cli
