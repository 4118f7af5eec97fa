// mtc-server: the control plane. Owns the job store and artifacts, serves
// the client API and the cluster API (two ROUTER sockets), keeps the pool of
// registered learners and workers alive by heartbeats, schedules jobs onto
// them (one job at a time, oldest first), reassigns the work of members that
// die and aggregates evaluation results into the paper's tables.
//
// The parts (server/README.md "Where things are"): `Server` wires them and
// keeps the sockets and the loop; it serves the client API (client_api.cc)
// and the cluster API (cluster_api.cc), one handler per message type on one
// shared authenticate-and-check step, and hands each report's job part to
// JobManager (jobs.h: the running job's lifecycle, assignments, periodic
// evaluation, leases). Decisions and bookkeeping are classes of their own:
// Scheduler (who gets what, on plain data), PeriodicEval (which snapshot is
// evaluated, which is best), JobLog (events, final states,
// metrics rows, the degraded store), ValidateSubmit (submit_check.h),
// Members (registry and identity rules), Artifacts (every file the server
// reads or serves), ContentIndex, eval_plan.h (task plans), JobStore.
//
// Threading: everything runs on the thread that calls Run()/RunOnce(); the
// sockets, store and scheduler state are owned by it.
#pragma once

#include <atomic>
#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "common/status.h"
#include "common/transport.h"
#include "mtc/v1/cluster.pb.h"
#include "mtc/v1/eval.pb.h"
#include "mtc/v1/jobs.pb.h"
#include "mtc/v1/scenario.pb.h"
#include "server/artifacts.h"
#include "server/content.h"
#include "server/eval_plan.h"
#include "server/job_log.h"
#include "server/job_runs.h"
#include "server/job_store.h"
#include "server/jobs.h"
#include "server/options.h"
#include "server/members.h"
#include "server/scheduler.h"
#include "server/submit_check.h"
#include "server/supervisor.h"

namespace mtc::server {

// Send/receive high-water mark of the cluster API's ROUTER (messages per
// peer connection).
inline constexpr int kClusterHwm = 64;

class Server {
 public:
  Server(ServerOptions options, ScenarioResolver resolver);
  ~Server();
  // Takes MTC_HOME/server.lock (one server per home: FailedPrecondition
  // naming the holder's pid when another server has it), opens the store
  // (MTC_HOME/jobs.sqlite; DataLoss when it is damaged), binds both sockets, writes
  // MTC_HOME/server.json with the bound endpoints (and the CURVE public key),
  // and restores active jobs. FailedPrecondition when the security policy
  // refuses a bind.
  Status Init();
  // The one-server-per-home lock alone (Init takes it too; idempotent): for
  // a caller that writes into MTC_HOME before Init.
  Status LockHome();
  // Adds a member key to the cluster allow-list; before Init.
  void AllowMember(const std::string& public_key, const std::string& name) {
    options_.allowed_members[public_key] = name;
  }
  // Serves until *stop is true.
  void Run(const std::atomic<bool>* stop);
  // One iteration: waits up to `timeout` for requests, handles them, then
  // expires dead members and schedules.
  void RunOnce(std::chrono::milliseconds timeout);

  // Handles one decoded request as if it had arrived on the client API
  // (cluster = false) or the cluster API; the reply goes to req.identity.
  // For tests and fuzz targets; same thread rules as RunOnce.
  void Dispatch(bool cluster, const transport::Request& req) {
    cluster ? HandleCluster(req) : HandleClient(req);
  }

  const std::string& client_endpoint() const { return client_endpoint_; }
  const std::string& cluster_endpoint() const { return cluster_endpoint_; }
  Supervisor& supervisor() { return supervisor_; }
  JobStore& store() { return *store_; }
  // Members currently alive (for tests and status).
  size_t live_members() const { return members_.size(); }
  // Member reports refused as stale: from a member declared dead (unknown),
  // or for an assignment that is no longer the member's current one.
  uint64_t stale_reports() const { return members_.stale_reports(); }
  // Cluster messages refused because the sender is not who it says it is
  // (no or a wrong session token, a live member id registered again) or
  // names work that is not its own; per member id named, and in all.
  uint64_t refused_messages() const { return members_.refused_total(); }
  uint64_t refused_messages(const std::string& member_id) const {
    return members_.refused(member_id);
  }
  const std::string& incarnation() const { return members_.incarnation(); }
  // For tests and fuzz targets (what only the member itself is told): the
  // session token of a registered member and its current assignment id;
  // empty when none.
  std::string SessionOf(const std::string& member_id) const {
    const Member* m = members_.Find(member_id);
    return m ? m->session : "";
  }
  std::string AssignmentOf(const std::string& member_id) const {
    const Member* m = members_.Find(member_id);
    return m && m->assignment ? m->assignment->assignment_id() : "";
  }
  // Why the job store cannot be written (disk full, I/O error), empty when
  // it can. While set the server schedules nothing, refuses submissions
  // (naming the reason), keeps serving reads and keeps the events and final
  // job states it could not store in memory; it retries every second and
  // writes them, in order, once the store takes writes again.
  const std::string& store_error() const { return log_.store_error(); }

 private:
  // ---- server.cc: setup, the loop, dispatch.
  Status InitHomeId();
  Status BindSockets();
  void RequeueInterrupted();
  void HandleClient(const transport::Request& req);

  // ---- client_api.cc: one handler per client request type.
 public:
  using ClientRoute =
      std::function<StatusOr<std::unique_ptr<google::protobuf::Message>>(Server&,
                                                                         const mtc::v1::Envelope&)>;
  using ClientRoutes = std::map<std::string, ClientRoute>;
  using ClusterRoute = std::function<void(Server&, const transport::Request&)>;
  using ClusterRoutes = std::map<std::string, ClusterRoute>;
  // Answers a cluster request with `st` (its code and message), counting
  // nothing: a malformed payload, the server's own trouble.
  void ReplyStatus(const transport::Request& req, const Status& st);

 private:
  static ClientRoutes MakeClientRoutes();
  StatusOr<mtc::v1::SubmitJobReply> OnSubmitJob(const mtc::v1::SubmitJob& submit);
  StatusOr<mtc::v1::ListJobsReply> OnListJobs(const mtc::v1::ListJobs& q);
  StatusOr<mtc::v1::JobStatus> OnGetJob(const mtc::v1::GetJob& q);
  StatusOr<mtc::v1::JobStatus> OnCancelJob(const mtc::v1::CancelJob& q);
  StatusOr<mtc::v1::WatchJobReply> OnWatchJob(const mtc::v1::WatchJob& q);
  StatusOr<mtc::v1::GetResultsReply> OnGetResults(const mtc::v1::GetResults& q);
  StatusOr<mtc::v1::DownloadArtifactReply> OnDownloadArtifact(const mtc::v1::DownloadArtifact& q);
  void ExplainQueued(mtc::v1::JobStatus* job) const;

  // ---- cluster_api.cc: one handler per cluster message type, on the
  // shared checks below; the job's part of each goes to jobs_.
  static ClusterRoutes MakeClusterRoutes();
  void HandleCluster(const transport::Request& req);
  void OnRegister(const transport::Request& req, const mtc::v1::Register& r);
  void OnHeartbeat(const transport::Request& req, const mtc::v1::Heartbeat& hb);
  void OnLearnerReady(const transport::Request& req, const mtc::v1::LearnerReady& r);
  void OnLearnerProgress(const transport::Request& req, const mtc::v1::LearnerProgress& p);
  void OnWorkerProgress(const transport::Request& req, const mtc::v1::WorkerProgress& p);
  void OnEvalResult(const transport::Request& req, const mtc::v1::EvalResult& r);
  void OnRelease(const transport::Request& req, const mtc::v1::Release& r);
  void OnFetchContent(const transport::Request& req, const mtc::v1::FetchContent& f);
  void OnUploadArtifact(const transport::Request& req, const mtc::v1::UploadArtifact& u);
  // The member a cluster message names, when the envelope carries its
  // session token; else nullptr, the message answered with an error, counted.
  Member* Authenticate(const transport::Request& req, const std::string& kind,
                       const std::string& member_id);
  // Authenticate (kind: the payload type) and the member seen now.
  Member* Sender(const transport::Request& req, const std::string& member_id);
  // Sender, and the report must name its current assignment (RefuseStale).
  Member* Reporter(const transport::Request& req, const std::string& member_id,
                   const std::string& kind, const std::string& job_id,
                   const std::string& assignment_id);
  // True (and the report answered with an error, counted, logged) when a
  // report names an assignment that is not `m`'s current one.
  bool RefuseStale(const transport::Request& req, const Member& m, const std::string& kind,
                   const std::string& job_id, const std::string& assignment_id);
  // Answers `req` with `st`, counts it against `member_id`, logs it.
  void Refuse(const transport::Request& req, const std::string& member_id, const Status& st,
              mtc::v1::ErrorCode code = mtc::v1::ERROR_CODE_UNSPECIFIED);
  // A report of the learner of `train`, or the final one of the learner
  // that wrapped up at the budget; else refused and false.
  bool FromLearner(const transport::Request& req, const Member& m, const std::string& kind,
                   const std::string& job_id, const std::string& assignment_id,
                   const TrainRun* train);

  ServerOptions options_;
  ScenarioResolver resolver_;
  zmq::context_t ctx_;
  std::unique_ptr<transport::ZapHandler> zap_;  // with CURVE; outlives the sockets
  std::unique_ptr<transport::RouterServer> client_;
  std::unique_ptr<transport::RouterServer> cluster_;
  std::string client_endpoint_, cluster_endpoint_;
  std::unique_ptr<JobStore> store_;
  Supervisor supervisor_;
  Members members_;      // identity, sessions, assignments, liveness
  Artifacts artifacts_;  // artifacts/<job>/ and policy references
  ContentIndex content_;  // hashes of what assignments name (FetchContent)
  JobLog log_;            // events, final states, metrics rows; the degraded store
  JobManager jobs_;       // the running job: lifecycle, assignments, periodic evaluation
  std::string home_id_;   // MTC_HOME/home-id
  int home_lock_fd_ = -1;    // flock on MTC_HOME/server.lock, held for life
};

}  // namespace mtc::server
