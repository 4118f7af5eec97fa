// What an evaluation consists of, as pure functions (issue 14, "the server
// split along its seams"): the task keys results are stored under, the
// tasks of an eval job and of a train job's periodic evaluation, and the
// progress arithmetic of a train job. No sockets, no store; unit-tested in
// tests/server/eval_plan_test.cc. Thread-safe.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "mtc/v1/cluster.pb.h"
#include "mtc/v1/jobs.pb.h"

namespace mtc::server {

// A catalog scenario as the scheduler needs it.
struct ResolvedScenario {
  std::string id;
  std::string dir;  // directory holding scenario.json (server-local path)
  mtc::v1::TopologyCategory category = mtc::v1::TOPOLOGY_CATEGORY_UNSPECIFIED;
};

// One task of a plan and the method name its results are reported under.
struct PlannedTask {
  mtc::v1::EvalTask task;
  std::string label;
};

// The baselines every evaluation can name besides policies.
bool IsBaseline(const std::string& method);
// "%.2f" of a penetration: the form it takes in task keys.
std::string PenetrationKey(double p);

// Task keys. An eval job's: "<scenario>|<method>|<penetration>|<seed>".
// A periodic evaluation's: "periodic|<updates>|<scenario>|<penetration>|<seed>";
// its TL reference (once per job): "periodic-tl|<scenario>|<seed>".
inline constexpr char kPeriodicPrefix[] = "periodic|";
inline constexpr char kPeriodicTlPrefix[] = "periodic-tl|";
// The method TL's periodic episodes are stored under.
inline constexpr char kPeriodicTlMethod[] = "tl@periodic";
bool IsPeriodicKey(const std::string& key);
bool IsPeriodicTlKey(const std::string& key);
// "periodic|<updates>|..." -> updates (0 when the key has another form).
uint64_t PeriodicUpdates(const std::string& key);
// ".../policy-<updates>.pb" -> updates (0 when the name has another form).
uint64_t SnapshotUpdates(const std::string& path);

// The scenarios of a periodic evaluation: the spec's eval_scenarios, else
// the test split.
mtc::v1::ScenarioSelector PeriodicSelector(const mtc::v1::TrainSpec& spec);
// At most `max` of `all`, spread evenly over the (sorted) list so that both
// categories stay represented.
inline constexpr size_t kMaxPeriodicScenarios = 8;
std::vector<ResolvedScenario> Spread(std::vector<ResolvedScenario> all, size_t max);

// The tasks of a periodic evaluation of the snapshot at `updates` (file
// `policy`): every scenario at every distinct penetration of the spec, one
// seed (the spec's), horizon episode_steps (1000 when unset). Duplicate
// penetrations (a spec's [0.6, 1.0, 1.0] weights sampling) give one task.
std::vector<PlannedTask> PeriodicTasks(const mtc::v1::TrainSpec& spec,
                                       const std::vector<ResolvedScenario>& scenarios,
                                       uint64_t updates, const std::string& policy);
// TL on the same scenarios, the reference of safe model selection.
std::vector<PlannedTask> PeriodicTlTasks(const mtc::v1::TrainSpec& spec,
                                         const std::vector<ResolvedScenario>& scenarios);

// The tasks of an eval job: every method on every scenario at every
// penetration of the spec (1.0 when none; the baselines notl and tl at 0
// only), `repeats` seeds from spec.seed (5 when unset), horizon_steps (3000
// when unset). policy_paths[i] is the file of methods(i) (empty for a
// baseline); every task runs under `env`. Results name a policy "policy"
// when the job evaluates one file; with several each its reference.
std::vector<PlannedTask> EvalJobTasks(const mtc::v1::EvalSpec& spec,
                                      const std::vector<ResolvedScenario>& scenarios,
                                      const std::vector<std::string>& policy_paths,
                                      const mtc::v1::EnvConfig& env);

// A train job's progress in [0, 1] (the largest share of any budget used)
// and the seconds left by the fastest-ending budget (0 when unknown).
struct TrainProgress {
  double progress = 0;
  double eta_s = 0;
};
TrainProgress TrainProgressOf(const mtc::v1::TrainSpec& spec, uint64_t updates, uint64_t env_steps,
                              double elapsed_s, double updates_per_s);

}  // namespace mtc::server
