// The running job's state, at most one at a time: a train run (learner,
// workers, periodic evaluation, safe model selection) or an eval run (its
// tasks). Plain data: the Server owns the one in flight, the scheduler
// (server/scheduler.h) reads it. One thread, the Server's.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include "mtc/v1/cluster.pb.h"
#include "server/eval_plan.h"
#include "server/eval_task.h"
#include "server/periodic_eval.h"

namespace mtc::server {

// What every running job has.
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
  PeriodicEval periodic;     // TrainSpec.eval_every_updates (server/periodic_eval.h)
  bool final_eval = false;  // training over: evaluating the final policy
  // True when a report from `member_id` under `assignment_id` is the final
  // one of the learner whose assignment was withdrawn at the budget.
  bool IsFinishingReport(const std::string& member_id, const std::string& assignment_id) const {
    return finishing && !finishing_assignment.empty() && assignment_id == finishing_assignment &&
           member_id == finishing_learner;
  }
};

struct EvalRun : JobRun {
  std::vector<EvalTaskState> tasks;
};

}  // namespace mtc::server
