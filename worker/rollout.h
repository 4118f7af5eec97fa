// Evaluation episodes: one scenario, one method, one seed -> EpisodeMetrics.
#pragma once

#include <functional>
#include <memory>
#include <string>

#include "mtc/v1/eval.pb.h"
#include "mtc/v1/jobs.pb.h"
#include "mtc/v1/policy.pb.h"
#include "worker/actions.h"
#include "worker/env.h"
#include "worker/scenario.h"
#include "worker/simulator.h"

namespace mtc::worker {

struct EvalRequest {
  // "notl" (0 % RV, lights off, no right of way), "tl" (0 % RV, static
  // signals, SUMO's default driving), "random", "full-throttle" (every RV
  // at +action_limit: the sanity floor), "shielded-full-throttle" (the same
  // through the safety layer, env.safety shield: first come, first served)
  // or "policy" (P_rv RVs, lights off, no right of way).
  std::string method = "notl";
  double penetration = 0;  // ignored (0) for notl and tl
  uint64_t seed = 0;
  int steps = 3000;
  std::string policy_ref;  // recorded in the metrics
  // Ablations only (mtc-worker rollout --force-safety): run a policy under
  // this safety layer whatever it was trained with (a warning names both).
  // Empty: the policy's own layer, a mismatch refused.
  std::string force_safety;
};

// Method name check: InvalidArgument unless
// notl|tl|random|full-throttle|shielded-full-throttle|policy.
Status ValidateMethod(const std::string& method);

// The action source an evaluation request needs: nullptr for notl/tl, the
// seeded random baseline, or the policy file named by request->policy_ref
// (checked to map obs_dim -> 1; policy_ref then gets "@v<version>"). Errors
// name the file. Blocking (reads the file).
StatusOr<std::unique_ptr<ActionSource>> MakeEvalActions(EvalRequest* request, int obs_dim,
                                                        bool deterministic);

// The action source of an already loaded policy file (request->policy_ref
// names it in errors and gets "@v<version>"); the checks of MakeEvalActions.
StatusOr<std::unique_ptr<ActionSource>> PolicyActionsFrom(const mtc::v1::PolicyWeights& weights,
                                                          EvalRequest* request, int obs_dim,
                                                          bool deterministic);

// What an evaluation episode runs with: the action source and the
// environment. For a policy, the rules, observation and learning reward it
// records (PolicyWeights.rules/observation) fill those left empty in `env`,
// and one set explicitly to something else is refused (InvalidArgument
// naming the file, the field and both values); a file that records nothing
// (older versions) loads under the paper's 60-float observation with a
// warning naming the file. Baselines take `env` as given. Blocking (reads
// the policy file).
struct EvalSetup {
  std::unique_ptr<ActionSource> actions;  // null for notl/tl
  EnvConfig env;
};
StatusOr<EvalSetup> PrepareEval(EvalRequest* request, const mtc::v1::EnvConfig& env,
                                bool deterministic);

// Runs one evaluation episode. `actions` chooses the RVs' actions (required
// for random/policy, ignored for notl/tl). Never fails as a call: a SUMO error
// (at start or mid-episode) gives metrics with failed=true and error set to
// SUMO's message, and the simulator is closed, ready for the next episode.
// Blocking (simulates the whole horizon).
// `cancelled`, when given, is polled between steps; true ends the episode as
// failed ("cancelled").
mtc::v1::EpisodeMetrics RunEvalEpisode(Simulator* sim, const EnvConfig& config,
                                       const ScenarioInfo& scenario, const EvalRequest& request,
                                       ActionSource* actions,
                                       const std::function<bool()>& cancelled = nullptr);

}  // namespace mtc::worker
