// The member side of the cluster API: a learner or worker process registers
// with mtc-server, heartbeats, receives assignments and runs them.
//
// Threads: Run() runs the work function in the calling thread; a heartbeat
// thread owns its own socket and polls the server every interval. Reports
// from the work function go through WorkContext on the caller's socket.
// A server that is briefly gone (restart) is retried with backoff; the
// current work goes on meanwhile.
#pragma once

#include <atomic>
#include <chrono>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "common/status.h"
#include "common/transport.h"
#include "mtc/v1/cluster.pb.h"

namespace mtc::cluster {

struct MemberOptions {
  std::string server;  // cluster API endpoint of mtc-server
  mtc::v1::MemberRole role = mtc::v1::MEMBER_ROLE_WORKER;
  std::string member_id;  // unique per process; default host:pid:role:random
  std::chrono::milliseconds request_timeout{3000};
  // When set, rewritten (unix seconds) after every heartbeat the server
  // answers: its mtime is the member's last contact, for container probes.
  std::string health_file;
  // This member's CURVE keys and the server's public key (common/security.h);
  // the keys are also what a learner's data sockets and a worker's
  // connections to them use. Empty: plain text.
  transport::SocketSecurity security;
};

class MemberAgent;

// Handed to the work function for one assignment. Report() must be called
// from the thread that called MemberAgent::Run (it uses that thread's
// socket); cancelled() is thread-safe.
class WorkContext {
 public:
  // True once the server withdrew or replaced this assignment, or the agent
  // is stopping. Work functions poll it between steps and return promptly.
  bool cancelled() const;
  // Sends a member report (LearnerReady, LearnerProgress, WorkerProgress,
  // EvalResult) and waits for the server's Ack. Empty member_id and
  // assignment_id fields are set to this member's and this assignment's;
  // the envelope carries the member's session token. Unavailable when the
  // server does not answer within the request timeout.
  Status Report(const google::protobuf::Message& report);
  // The same for a request with its own reply type (FetchContent ->
  // ContentChunk, UploadArtifact -> UploadReply).
  Status Call(const google::protobuf::Message& request, google::protobuf::Message* reply);
  const std::string& member_id() const;
  // The id of this assignment (the lease token reports and batches carry).
  const std::string& assignment_id() const { return assignment_id_; }
  // The server's newest copy of this assignment (it may update details in
  // place, e.g. a learner's worker leases); nullopt once it was withdrawn or
  // replaced. Thread-safe.
  std::optional<mtc::v1::Assignment> Latest() const;

 private:
  friend class MemberAgent;
  WorkContext(MemberAgent* agent, std::string assignment_id)
      : agent_(agent), assignment_id_(std::move(assignment_id)) {}
  MemberAgent* agent_;
  std::string assignment_id_;
};

// The work function: runs one assignment to completion (or until
// ctx.cancelled()); its Status becomes the Release sent to the server.
using WorkFn = std::function<Status(const mtc::v1::Assignment&, WorkContext&)>;

class MemberAgent {
 public:
  MemberAgent(zmq::context_t& ctx, MemberOptions options);
  ~MemberAgent();

  // Blocks until *stop becomes true: registers, then runs every new
  // assignment with `work` and releases it. Returns OK on stop.
  Status Run(const WorkFn& work, const std::atomic<bool>* stop);
  const std::string& member_id() const { return options_.member_id; }
  uint64_t assignments_run() const { return assignments_run_; }

 private:
  friend class WorkContext;
  void HeartbeatLoop();
  Status Register(transport::RequestClient& client);
  bool IsCurrent(const std::string& assignment_id) const;
  std::string session() const;

  zmq::context_t& ctx_;
  MemberOptions options_;
  transport::RequestClient client_;  // owned by the Run() thread
  std::thread heartbeat_;
  std::atomic<bool> stopping_{false};
  std::atomic<uint32_t> interval_ms_{500};
  mutable std::mutex mu_;
  std::optional<mtc::v1::Assignment> latest_;  // guarded by mu_
  std::string running_job_;                    // guarded by mu_
  std::string session_;      // RegisterReply.session, guarded by mu_
  std::string incarnation_;  // the server incarnation registered with, guarded by mu_
  const std::atomic<bool>* stop_ = nullptr;
  uint64_t assignments_run_ = 0;
};

}  // namespace mtc::cluster
