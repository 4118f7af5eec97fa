// PeriodicEval: the periodic evaluation of one train job
// (TrainSpec.eval_every_updates, README "Periodic evaluation") as state and
// decisions on plain data: which snapshot is evaluated next (one
// evaluation at a time, always the newest snapshot newer than the last one
// evaluated), its tasks (TL's reference once per job), and safe model
// selection of the best snapshot (server/model_selection.h) from the
// job's stored results. No sockets, no store, no files: JobManager
// (server/periodic_run.cc) feeds it results, assigns its tasks and keeps
// the best artifact; tests/server/periodic_eval_test.cc checks it on
// hand-made results. Not thread-safe (the Server's thread).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "mtc/v1/eval.pb.h"
#include "mtc/v1/jobs.pb.h"
#include "server/eval_plan.h"
#include "server/eval_task.h"

namespace mtc::server {

// The "all" row of TL's periodic episodes among `results`, if any.
std::optional<mtc::v1::EvalRow> TlReference(const std::vector<mtc::v1::EpisodeMetrics>& results);

class PeriodicEval {
 public:
  // The evaluation set; none: periodic evaluation is off.
  void set_scenarios(std::vector<ResolvedScenario> scenarios) { scenarios_ = std::move(scenarios); }
  const std::vector<ResolvedScenario>& scenarios() const { return scenarios_; }
  bool on() const { return !scenarios_.empty(); }

  // A resumed job: the newest snapshot evaluated and the best score so far,
  // from the results already stored (the same rule as Finish).
  void Restore(const std::vector<mtc::v1::EpisodeMetrics>& results);
  // A snapshot the learner reported (".../policy-<updates>.pb"): true when
  // evaluation is on and it is not the newest one already known.
  bool Offer(const std::string& snapshot);
  // Training over: the final policy at `updates` is the newest snapshot when
  // no snapshot of as many updates is known.
  void OfferFinal(const std::string& policy, uint64_t updates);

  // Whether an evaluation can start: none in flight, and a snapshot newer
  // than the newest evaluated.
  bool Due() const;
  // Whether TL's reference episodes are still to be planned (once per job).
  bool NeedsTl() const { return !tl_reference_started_; }
  // Starts the due evaluation: its tasks (and TL's when `with_tl`); TL is
  // planned no more after it.
  void Start(const mtc::v1::TrainSpec& spec, bool with_tl);

  // The evaluation in flight: its tasks (none when idle), its snapshot.
  std::vector<EvalTaskState>& tasks() { return tasks_; }
  bool in_flight() const { return !tasks_.empty(); }
  uint64_t updates() const { return updates_; }

  // What an evaluation came to.
  struct Verdict {
    uint64_t updates = 0;   // the snapshot evaluated
    std::string policy;     // its file
    size_t episodes = 0;    // its episodes run (failed ones too)
    std::optional<mtc::v1::EvalRow> all;  // its "all" row; none without a successful episode
    std::optional<mtc::v1::EvalRow> tl;   // TL's on the same scenarios, when measured
    int tier = 0;           // SnapshotTier against TL
    bool better = false;    // the best so far (Keep it)
  };
  // Ends the evaluation in flight, judged on the job's stored `results`.
  Verdict Finish(const std::vector<mtc::v1::EpisodeMetrics>& results);
  // The verdict's snapshot becomes the best so far.
  void Keep(const Verdict& v);
  bool has_best() const { return has_best_; }

 private:
  // Whether `row` of `tier` beats the best so far.
  bool Better(int tier, const mtc::v1::EvalRow& row) const;
  void SetBest(int tier, const mtc::v1::EvalRow& row);

  std::vector<ResolvedScenario> scenarios_;
  std::string newest_snapshot_;  // newest policy snapshot the learner reported
  uint64_t newest_snapshot_updates_ = 0;
  std::vector<EvalTaskState> tasks_;  // of the evaluation in flight
  uint64_t updates_ = 0;              // the snapshot they evaluate
  std::string policy_;
  uint64_t evaluated_updates_ = 0;  // newest snapshot evaluated
  bool tl_reference_started_ = false;
  // Safe model selection: tier 2 beats TL on collisions, wait and
  // throughput, tier 1 is as safe as TL; the best is of the highest tier,
  // then the highest throughput; in tier 0 the fewest collisions.
  bool has_best_ = false;
  int best_tier_ = -1;
  double best_throughput_ = 0, best_wait_ = 0, best_collisions_ = 0;
};

}  // namespace mtc::server
