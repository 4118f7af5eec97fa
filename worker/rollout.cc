#include "worker/rollout.h"

#include <chrono>

namespace mtc::worker {

Status ValidateMethod(const std::string& method) {
  if (method == "notl" || method == "tl" || method == "random" || method == "policy") {
    return Status::Ok();
  }
  return InvalidArgument("unknown method '" + method + "' (want notl|tl|random|policy)");
}

mtc::v1::EpisodeMetrics RunEvalEpisode(Simulator* sim, const EnvConfig& config,
                                       const ScenarioInfo& scenario, const EvalRequest& request,
                                       ActionSource* actions,
                                       const std::function<bool()>& cancelled) {
  const auto t0 = std::chrono::steady_clock::now();
  EpisodeSpec spec;
  spec.seed = request.seed;
  spec.max_steps = request.steps;
  const bool baseline = request.method == "notl" || request.method == "tl";
  spec.penetration = baseline ? 0.0 : request.penetration;
  spec.rules = request.method == "tl" ? TrafficRules::kSignals : TrafficRules::kNoRightOfWay;

  Env env(sim, config);
  mtc::v1::EpisodeMetrics m;
  Status st = ValidateMethod(request.method);
  if (st.ok() && !baseline && actions == nullptr) {
    st = InvalidArgument("method " + request.method + " needs an action source");
  }
  if (st.ok()) st = env.Reset(scenario, spec);
  Eigen::MatrixXf act;
  while (st.ok() && !env.episode_over()) {
    if (env.rv_count() > 0) {
      actions->Act(env.observations(), &act);
    } else {
      act.resize(1, 0);
    }
    st = env.Step(act, nullptr);
    if (st.ok() && cancelled && cancelled()) st = Cancelled("episode cancelled");
  }
  m = env.Metrics();
  if (!st.ok()) {
    m.set_failed(true);
    m.set_error(st.message());
    // Keep the scenario identity even when the start failed.
    m.set_scenario_id(scenario.scenario.id());
  }
  env.Close();
  m.set_method(request.method);
  m.set_penetration(spec.penetration);
  m.set_seed(request.seed);
  m.set_policy_ref(request.policy_ref);
  m.set_collision_stoptime_s(config.collision_stoptime_s);
  m.set_wall_s(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  return m;
}

}  // namespace mtc::worker
