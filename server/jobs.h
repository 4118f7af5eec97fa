// JobManager: the running job, at most one (a train run or an eval run),
// from start to end. It starts the oldest queued job once its members
// exist, makes the Scheduler's decisions (server/scheduler.h) into
// assignments, takes what members report for the job (progress, results,
// releases, losses), runs a train job's periodic evaluation, and ends the
// job with its verdict and events.
//
// It sees decoded, already-checked reports only: the Server authenticates
// every message, checks it names the member's current assignment and
// answers it (server/cluster_api.cc), then hands the job's part here.
// No sockets. One thread, the Server's.
//
// Files: jobs.cc (lifecycle), assign.cc (assignments), periodic_run.cc
// (periodic evaluation, with PeriodicEval), leases.cc (leases and lost members), reports.cc
// (what members report for the job).
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include "common/status.h"
#include "mtc/v1/cluster.pb.h"
#include "mtc/v1/eval.pb.h"
#include "mtc/v1/jobs.pb.h"
#include "server/artifacts.h"
#include "server/content.h"
#include "server/job_log.h"
#include "server/job_runs.h"
#include "server/job_store.h"
#include "server/members.h"
#include "server/options.h"
#include "server/scheduler.h"
#include "server/submit_check.h"

namespace mtc::server {

class JobManager {
 public:
  // The references outlive the manager (the Server owns them all).
  JobManager(const ServerOptions& options, const ScenarioResolver& resolver, Members& members,
             Artifacts& artifacts, ContentIndex& content, JobLog& log)
      : options_(options),
        resolver_(resolver),
        members_(members),
        artifacts_(artifacts),
        content_(content),
        log_(log) {}
  // The store (opened by Server::Init) and this home's id (LearnWork.storage_key).
  void Attach(JobStore* store, std::string home_id) {
    store_ = store;
    home_id_ = std::move(home_id);
  }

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

  // ---- jobs.cc: the lifecycle.
  // Starts the next job when none runs (nothing while the store cannot be
  // written), then assigns the running job's work.
  void Schedule();
  // Ends the running job: its assignments withdrawn, its final state stored.
  void FinishJob(mtc::v1::JobState state, const std::string& reason);

  // ---- leases.cc: leases and liveness.
  // Keeps the learner's LearnWork.leases equal to the job's current worker
  // assignments (updated in place; the learner picks it up by heartbeat).
  void UpdateLeases();
  // A train assignment is shown to its worker only once the learner has
  // heartbeated since it was made, i.e. has been sent the lease: so the
  // learner knows a lease before the worker's first batch arrives.
  bool LeaseVisible(const Member& m) const;
  // Members past their deadline are dropped; their work goes elsewhere.
  void ExpireMembers();
  // `m` is gone (dead, its process exited): its assignment's work goes on
  // elsewhere, or the job ends.
  void MemberLost(Member& m, const std::string& why);

  // ---- reports.cc: what members report for the job (checked by the Server).
  // The learner of `train` is ready at r.endpoints: workers follow it.
  void LearnerReady(TrainRun& train, const mtc::v1::LearnerReady& r);
  // A learner report: the artifacts it names (server paths, checked) and
  // its metrics (progress, event, metrics row).
  void LearnerProgress(TrainRun& train, const mtc::v1::LearnerProgress& p,
                       const std::string& checkpoint, const std::string& policy_file,
                       const std::string& snapshot);
  // A worker's progress on its training assignment.
  void WorkerProgress(TrainRun& train, Member& m, const mtc::v1::WorkerProgress& p);
  // What a result is stored as: the task's own figures and method name.
  mtc::v1::EpisodeMetrics TaskMetrics(const mtc::v1::EvalTask& task, const mtc::v1::EvalResult& r);
  // A result of `job_id` was stored; true when it completed a periodic
  // evaluation (the caller answers the member, then CompletePeriodic()).
  bool ResultStored(const std::string& job_id, const std::string& task_key,
                    const mtc::v1::EpisodeMetrics& metrics);
  // `m` released an assignment (its own current one, or the learner's
  // final one after the budget).
  void Released(Member& m, const mtc::v1::Release& r);

  // ---- periodic_run.cc.
  void CompletePeriodic();

 private:
  // jobs.cc
  void StartNextJob();
  Status StartJob(mtc::v1::JobStatus& job);
  Status StartTrain(const mtc::v1::JobStatus& job, JobRun base);
  Status StartEval(const mtc::v1::JobStatus& job, JobRun base);
  void WithdrawAll();
  void CompleteEval();
  void FinishEval(const mtc::v1::EvalReport& report);
  // Env steps of the running train job: finished assignments' and current ones'.
  uint64_t JobEnvSteps() const;

  // assign.cc: the Scheduler's decisions made into assignments.
  mtc::v1::Assignment NewAssignment(const std::string& job_id);
  void ScheduleTrain();
  void WatchTrainBudget(const mtc::v1::TrainSpec& spec, double elapsed);
  void AssignLearner(const mtc::v1::TrainSpec& spec, double elapsed);
  void AssignTrainWorkers(const mtc::v1::TrainSpec& spec);
  void ScheduleEval();
  // Fills an evaluation task's ContentRefs (scenario, policy) from its
  // server-local paths.
  Status AttachContent(mtc::v1::EvalTask* task);
  // The server's name of one of its files in content references: the path
  // relative to MTC_HOME when inside it, else the file name.
  std::string ContentId(const std::string& path) const;

  // periodic_run.cc: starts an evaluation on the newest snapshot when none
  // is in flight, gives its tasks (one at a time, on one worker) and, when
  // done, reports it and keeps the best snapshot as the job's "best" artifact.
  void MaybeStartPeriodic();
  void SchedulePeriodic();
  // The event and metrics rows of a finished evaluation (best_tier: the
  // snapshot's tier when it is the best so far, else -1).
  void ReportPeriodic(uint64_t updates, const mtc::v1::EvalRow& all, const mtc::v1::EvalRow* tl,
                      int best_tier);
  // After an evaluation: the next one on a newer snapshot, or the end of a
  // job whose training is over.
  void NextPeriodic();
  // The learner finished: registers the final policy and, with periodic
  // evaluation on, evaluates it before the job succeeds.
  void TrainingDone();

  // leases.cc
  void FollowLearner(TrainRun& train, const mtc::v1::LearnerEndpoints& endpoints);
  void LearnerLost(const Member& m, const mtc::v1::Assignment& a, const std::string& why);

  // reports.cc
  void LearnerArtifacts(TrainRun& train, const std::string& checkpoint,
                        const std::string& policy_file, const std::string& snapshot);
  void LearnerMetrics(TrainRun& train, const mtc::v1::LearnerProgress& p);
  void WorkerEpisode(const TrainRun& train, const mtc::v1::WorkerProgress& p);
  void EvalTaskDone(EvalRun& eval, const std::string& task_key,
                    const mtc::v1::EpisodeMetrics& metrics);
  void LearnerReleased(TrainRun& train, const mtc::v1::Release& r);
  void TrainWorkerReleased(TrainRun& train, Member& m, const mtc::v1::Assignment& a,
                           const mtc::v1::Release& r);
  void PeriodicTaskReleased(TrainRun& train, const mtc::v1::Assignment& a,
                            const mtc::v1::Release& r);
  void EvalTaskReleased(EvalRun& eval, const mtc::v1::Assignment& a, const mtc::v1::Release& r);

  const ServerOptions& options_;
  const ScenarioResolver& resolver_;
  Members& members_;
  Artifacts& artifacts_;
  ContentIndex& content_;
  JobLog& log_;
  JobStore* store_ = nullptr;
  std::string home_id_;  // MTC_HOME/home-id
  std::optional<TrainRun> train_;
  std::optional<EvalRun> eval_;
};

}  // namespace mtc::server
