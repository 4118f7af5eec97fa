// mtc-server: the control plane. Owns the job store and artifacts, serves
// the client API and the cluster API (two ROUTER sockets), keeps the pool of
// registered learners and workers alive by heartbeats, schedules jobs onto
// them (one job at a time, oldest first), reassigns the work of members that
// die and aggregates evaluation results into the paper's tables.
//
// The parts: `Server` keeps the sockets, the loop, dispatch and the two run
// types (TrainRun, EvalRun); client_api.cc has one handler per client
// request; Members (server/members.h) is the registry and its identity
// rules; Artifacts (server/artifacts.h) names every file the server reads or
// serves; eval_plan.h plans evaluation tasks; JobStore persists.
//
// Threading: everything runs on the thread that calls Run()/RunOnce(); the
// sockets, store and scheduler state are owned by it.
#pragma once

#include <atomic>
#include <deque>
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
#include "mtc/v1/jobs.pb.h"
#include "mtc/v1/scenario.pb.h"
#include "server/artifacts.h"
#include "server/content.h"
#include "server/eval_plan.h"
#include "server/job_store.h"
#include "server/members.h"
#include "server/supervisor.h"

namespace mtc::server {

// Send/receive high-water mark of the cluster API's ROUTER (messages per
// peer connection).
inline constexpr int kClusterHwm = 64;

// Resolves a selector against the scenario catalog. NotFound names a
// scenario id that is not in the catalog; an empty result is an error too.
using ScenarioResolver =
    std::function<StatusOr<std::vector<ResolvedScenario>>(const mtc::v1::ScenarioSelector&)>;

struct ServerOptions {
  std::string home = "./mtc-data";  // MTC_HOME
  std::string client_endpoint = "tcp://127.0.0.1:7700";
  std::string cluster_endpoint = "tcp://127.0.0.1:7701";
  std::chrono::milliseconds heartbeat_interval{500};
  uint32_t liveness = 6;              // missed intervals before a member is dead
  uint32_t max_learner_restarts = 3;  // per job, then the job fails
  uint32_t max_task_attempts = 3;     // per eval task / worker failures per train job x workers
  // CURVE (common/security.h): with curve.keys set both APIs are CURVE
  // servers; a client's key must be in allowed_clients, a member's in
  // allowed_members (which learners also apply to their data sockets).
  // Without keys, a bind beyond loopback needs curve.allow_plain_remote.
  transport::SocketSecurity curve;
  transport::AllowList allowed_clients, allowed_members;
  // Directories whose policy files an evaluation may name by path (besides
  // job:<id> references to the jobs' own artifacts). Empty: only
  // MTC_HOME/policies. A named file must resolve (symlinks followed) into
  // one of them and be a regular file of at most kMaxPolicyFileBytes.
  std::vector<std::string> policy_dirs;
  // Move a damaged job store aside and start a new one (mtc-server --init)
  // instead of refusing to start.
  bool init_store = false;
};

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
  const std::string& store_error() const { return store_error_; }

 private:
  struct EvalTaskState {
    mtc::v1::EvalTask task;
    std::string member;  // running on, empty when pending
    uint32_t attempts = 0;
    bool done = false;
    std::string label;  // the method as the results name it
    std::set<std::string> failed_on;  // members whose attempt failed: others go first
  };
  // The running job, at most one: a train run or an eval run.
  struct JobRun {
    std::string job_id;
    std::chrono::steady_clock::time_point started;  // first start (resumes count from it)
    uint64_t stale_events = 0;  // "refused stale" events of this job (bounded)
  };
  struct TrainRun : JobRun {
    std::vector<ResolvedScenario> scenarios;
    std::vector<mtc::v1::ContentRef> scenario_refs;  // the same, by hash (TrainWork.scenarios)
    std::string learner;  // member id, empty when none
    bool learner_ready = false;
    bool finishing = false;            // budget met: learner asked to wrap up
    std::string finishing_assignment;  // the learner assignment that was withdrawn
    std::string finishing_learner;     // the member that held it
    mtc::v1::LearnerEndpoints endpoints;
    uint32_t learner_restarts = 0;
    uint32_t worker_failures = 0;
    uint64_t updates = 0, env_steps_done = 0;  // env steps of finished assignments
    double updates_per_s = 0;
    uint64_t worker_seq = 0;
    // Periodic evaluation (TrainSpec.eval_every_updates).
    std::vector<ResolvedScenario> eval_scenarios;
    std::string newest_snapshot;  // newest policy snapshot the learner reported
    uint64_t newest_snapshot_updates = 0;
    std::vector<EvalTaskState> periodic;  // tasks of the evaluation in flight
    uint64_t periodic_updates = 0;        // the snapshot they evaluate
    std::string periodic_policy;
    uint64_t evaluated_updates = 0;  // newest snapshot evaluated
    bool final_eval = false;         // training over: evaluating the final policy
    // Safe model selection (server/model_selection.h): against TL on the
    // same evaluation set (TL runs once per job, with the first periodic
    // evaluation), tier 2 beats TL on collisions, wait and throughput, tier 1
    // is as safe as TL; the best is of the highest tier, then the highest
    // throughput; in tier 0 the fewest collisions.
    bool has_best = false;
    int best_tier = -1;
    double best_throughput = 0, best_wait = 0, best_collisions = 0;
    bool tl_reference_started = false;
  };
  struct EvalRun : JobRun {
    std::vector<EvalTaskState> tasks;
  };
  // The running job's common part, or nullptr.
  JobRun* running() { return train_ ? static_cast<JobRun*>(&*train_) : eval_ ? &*eval_ : nullptr; }
  const JobRun* running() const {
    return train_ ? static_cast<const JobRun*>(&*train_) : eval_ ? &*eval_ : nullptr;
  }
  bool Running(const std::string& job_id) const { return running() && running()->job_id == job_id; }
  // The running train (eval) job when it is `job_id`, else nullptr.
  TrainRun* TrainOf(const std::string& job_id) {
    return train_ && train_->job_id == job_id ? &*train_ : nullptr;
  }
  EvalRun* EvalOf(const std::string& job_id) {
    return eval_ && eval_->job_id == job_id ? &*eval_ : nullptr;
  }

  void HandleClient(const transport::Request& req);
  // Client API (server/client_api.cc): one handler per request type.
 public:
  using ClientRoute =
      std::function<StatusOr<std::unique_ptr<google::protobuf::Message>>(Server&,
                                                                         const mtc::v1::Envelope&)>;
  using ClientRoutes = std::map<std::string, ClientRoute>;

 private:
  static ClientRoutes MakeClientRoutes();
  StatusOr<mtc::v1::SubmitJobReply> OnSubmitJob(const mtc::v1::SubmitJob& submit);
  StatusOr<mtc::v1::ListJobsReply> OnListJobs(const mtc::v1::ListJobs& q);
  StatusOr<mtc::v1::JobStatus> OnGetJob(const mtc::v1::GetJob& q);
  StatusOr<mtc::v1::JobStatus> OnCancelJob(const mtc::v1::CancelJob& q);
  StatusOr<mtc::v1::WatchJobReply> OnWatchJob(const mtc::v1::WatchJob& q);
  StatusOr<mtc::v1::GetResultsReply> OnGetResults(const mtc::v1::GetResults& q);
  StatusOr<mtc::v1::DownloadArtifactReply> OnDownloadArtifact(const mtc::v1::DownloadArtifact& q);
  void HandleCluster(const transport::Request& req);
  // FetchContent and UploadArtifact (content over the cluster API).
  void HandleContent(const transport::Request& req);
  // Fills an evaluation task's ContentRefs (scenario, policy) from its
  // server-local paths.
  Status AttachContent(mtc::v1::EvalTask* task);
  // The server's name of one of its files in content references: the path
  // relative to MTC_HOME when inside it, else the file name.
  std::string ContentId(const std::string& path) const;
  void ExpireMembers();
  void Schedule();
  Status StartJob(mtc::v1::JobStatus& job);
  Status StartTrain(const mtc::v1::JobStatus& job, JobRun base);
  Status StartEval(const mtc::v1::JobStatus& job, JobRun base);
  void ScheduleTrain();
  void ScheduleEval();
  // A live worker the task has not failed on (members that left do not count).
  bool WorkerBesides(const EvalTaskState& t) const;
  void FinishJob(mtc::v1::JobState state, const std::string& reason);
  void WithdrawAll();
  void MemberLost(Member& m, const std::string& why);
  void Event(const std::string& job_id, const std::string& message,
             std::optional<mtc::v1::JobEvent> base = std::nullopt);
  // One row of the job's metrics.csv (Artifacts::kMetricsHeader's columns
  // by name; those not given stay empty). A row not written is counted
  // for its job (JobStatus.metrics_rows_dropped, stored when the job ends)
  // and told in the job's events at the 1st, 10th, 100th, ... failure.
  void MetricsRow(const std::string& job_id, const std::map<std::string, std::string>& fields);
  void ExplainQueued(mtc::v1::JobStatus* job) const;
  // Rows of metrics.csv not written, by job (since this server started;
  // a finished job's count is in its stored JobStatus too).
  std::map<std::string, uint64_t> metrics_rows_dropped_;
  uint64_t JobEnvSteps() const;
  Status ValidateSubmit(const mtc::v1::SubmitJob& submit) const;
  void CompleteEval();
  // Periodic evaluation: starts one on the newest snapshot when none is in
  // flight, gives its tasks (one at a time, on one worker) and, when done,
  // reports it and keeps the best snapshot as the job's "best" artifact.
  void MaybeStartPeriodic();
  void SchedulePeriodic();
  void CompletePeriodic();
  // The learner finished: registers the final policy and, with periodic
  // evaluation on, evaluates it before the job succeeds.
  void TrainingDone();
  // After an evaluation: the next one on a newer snapshot, or the end of a
  // job whose training is over.
  void NextPeriodic();
  // Keeps the learner's LearnWork.leases equal to the job's current worker
  // assignments (updated in place; the learner picks it up by heartbeat).
  void UpdateLeases();
  // A train assignment is shown to its worker only once the learner has
  // heartbeated since it was made, i.e. has been sent the lease: so the
  // learner knows a lease before the worker's first batch arrives.
  bool LeaseVisible(const Member& m) const;
  // True (and the report answered with an error, counted, logged) when a
  // report names an assignment that is not `m`'s current one.
  bool RefuseStale(const transport::Request& req, const Member& m, const std::string& kind,
                   const std::string& job_id, const std::string& assignment_id);
  // The member a cluster message names, when the envelope carries its
  // session token; else nullptr, the message answered with an error, counted.
  Member* Authenticate(const transport::Request& req, const std::string& kind,
                       const std::string& member_id);
  // Answers `req` with `st`, counts it against `member_id`, logs it.
  void Refuse(const transport::Request& req, const std::string& member_id, const Status& st,
              mtc::v1::ErrorCode code = mtc::v1::ERROR_CODE_UNSPECIFIED);

  // A store write failed: enter (or stay in) the degraded mode above.
  void StoreFailed(const std::string& what, const Status& st);
  // Writes what is pending; true (and the degraded mode left) when the
  // store takes writes again.
  bool RetryStore();
  // The job as stored, or as it will be stored once writes succeed again.
  StatusOr<mtc::v1::JobStatus> JobOf(const std::string& job_id) const;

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
  std::string home_id_;   // MTC_HOME/home-id
  std::optional<TrainRun> train_;
  std::optional<EvalRun> eval_;
  int home_lock_fd_ = -1;    // flock on MTC_HOME/server.lock, held for life
  std::string store_error_;
  std::deque<mtc::v1::JobEvent> pending_events_;              // not yet stored, in order
  std::map<std::string, mtc::v1::JobStatus> pending_final_;  // final states not yet stored
  std::chrono::steady_clock::time_point next_store_retry_{};
};

}  // namespace mtc::server
