// The running job's state, at most one at a time: a train run (learner,
// workers, periodic evaluation, safe model selection) or an eval run (its
// tasks). Plain data: the Server owns the one in flight, the scheduler
// (server/scheduler.h) reads it. One thread, the Server's.
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "mtc/v1/cluster.pb.h"
#include "mtc/v1/eval.pb.h"
#include "server/eval_plan.h"

namespace mtc::server {

// One evaluation task (of an eval job or of a periodic evaluation).
struct EvalTaskState {
  mtc::v1::EvalTask task;
  std::string member;  // running on, empty when pending
  uint32_t attempts = 0;
  bool done = false;
  std::string label;  // the method as the results name it
  std::set<std::string> failed_on;  // members whose attempt failed: others go first
};

// Appends planned tasks as pending task states.
inline void AddTasks(std::vector<PlannedTask> planned, std::vector<EvalTaskState>* tasks) {
  for (auto& p : planned) {
    EvalTaskState t;
    t.task = std::move(p.task);
    t.label = std::move(p.label);
    tasks->push_back(std::move(t));
  }
}

// The "all" row of TL's periodic episodes among `results`, if any
// (server/periodic_eval.cc).
std::optional<mtc::v1::EvalRow> TlReference(const std::vector<mtc::v1::EpisodeMetrics>& results);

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

  // True when a report from `member_id` under `assignment_id` is the final
  // one of the learner whose assignment was withdrawn at the budget.
  bool IsFinishingReport(const std::string& member_id, const std::string& assignment_id) const {
    return finishing && !finishing_assignment.empty() && assignment_id == finishing_assignment &&
           member_id == finishing_learner;
  }
  // Keeps `row` (the "all" row of a snapshot of `tier`) as the best so far.
  void SetBest(int tier, const mtc::v1::EvalRow& row) {
    has_best = true;
    best_tier = tier;
    best_collisions = row.collisions_per_1000();
    best_throughput = row.throughput_rate_e3();
    best_wait = row.avg_wait_s();
  }
};

struct EvalRun : JobRun {
  std::vector<EvalTaskState> tasks;
};

}  // namespace mtc::server
