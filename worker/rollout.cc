#include "worker/rollout.h"

#include <spdlog/spdlog.h>

#include <chrono>
#include <memory>
#include <optional>

#include "nn/policy.h"
#include "worker/serve.h"

namespace mtc::worker {

Status ValidateMethod(const std::string& method) {
  if (method == "notl" || method == "tl" || method == "random" || method == "full-throttle" ||
      method == "shielded-full-throttle" || method == "policy") {
    return Status::Ok();
  }
  return InvalidArgument("unknown method '" + method +
                         "' (want notl|tl|random|full-throttle|shielded-full-throttle|policy)");
}

mtc::v1::EpisodeMetrics RunEvalEpisode(Simulator* sim, const EnvConfig& config,
                                       const ScenarioInfo& scenario, const EvalRequest& request,
                                       ActionSource* actions,
                                       const std::function<bool()>& cancelled) {
  const auto t0 = std::chrono::steady_clock::now();
  EpisodeSpec spec;
  spec.seed = request.seed;
  spec.max_steps = request.steps;
  const bool baseline = request.method == "notl" || request.method == "tl";  // 0 % RV
  spec.penetration = baseline ? 0.0 : request.penetration;
  spec.rules = request.method == "tl" ? TrafficRules::kSignals : TrafficRules::kNoRightOfWay;

  EnvConfig run_config = config;
  if (request.method == "shielded-full-throttle") run_config.safety = SafetyMode::kShield;
  Env env(sim, run_config);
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

StatusOr<std::unique_ptr<ActionSource>> MakeEvalActions(EvalRequest* request, int obs_dim,
                                                        bool deterministic) {
  MTC_RETURN_IF_ERROR(ValidateMethod(request->method));
  if (request->method == "random") {
    return std::unique_ptr<ActionSource>(
        std::make_unique<RandomActions>(request->seed ^ 0x72616e64ull));
  }
  if (request->method == "full-throttle" || request->method == "shielded-full-throttle") {
    return std::unique_ptr<ActionSource>(std::make_unique<ConstantActions>(10.0f));
  }
  if (request->method != "policy") return std::unique_ptr<ActionSource>();
  auto weights = nn::LoadPolicyFile(request->policy_ref);
  if (!weights.ok()) return weights.status();
  return PolicyActionsFrom(*weights, request, obs_dim, deterministic);
}

StatusOr<std::unique_ptr<ActionSource>> PolicyActionsFrom(const mtc::v1::PolicyWeights& weights,
                                                          EvalRequest* request, int obs_dim,
                                                          bool deterministic) {
  const std::string path = request->policy_ref;
  auto p = nn::Policy::FromWeights(weights);
  if (!p.ok()) return Status(p.status().code(), path + ": " + p.status().message());
  if (p->obs_dim() != obs_dim || p->act_dim() != 1) {
    return InvalidArgument(path + ": policy maps " + std::to_string(p->obs_dim()) + " -> " +
                           std::to_string(p->act_dim()) + ", the environment needs " +
                           std::to_string(obs_dim) + " -> 1");
  }
  request->policy_ref = path + "@v" + std::to_string(p->version());
  return std::unique_ptr<ActionSource>(std::make_unique<PolicyActions>(
      std::make_shared<const nn::Policy>(std::move(*p)), deterministic, request->seed));
}

}  // namespace mtc::worker

namespace mtc::worker {

StatusOr<EvalSetup> PrepareEval(EvalRequest* request, const mtc::v1::EnvConfig& env,
                                bool deterministic) {
  MTC_RETURN_IF_ERROR(ValidateMethod(request->method));
  mtc::v1::EnvConfig resolved = env;
  std::optional<mtc::v1::PolicyWeights> weights;  // read once, for the record and the network
  if (request->method == "policy") {
    const std::string& path = request->policy_ref;
    auto loaded = nn::LoadPolicyFile(path);
    if (!loaded.ok()) return loaded.status();
    weights = std::move(*loaded);
    if (weights->rules().empty() && weights->observation().empty()) {
      spdlog::warn(
          "{}: the policy records no rules or observation (an older file): "
          "loading it under the paper's 60-float observation",
          path);
      if (resolved.observation().empty()) resolved.set_observation("paper");
    }
    struct Field {
      const char* name;
      const std::string& recorded;
      std::string* wanted;
    };
    std::string rules = resolved.rules(), observation = resolved.observation();
    std::string learning = resolved.learning_reward();
    // The safety layer: a file that records none was trained without it.
    std::string safety = resolved.safety();
    std::string recorded_safety = weights->safety().empty() ? "off" : weights->safety();
    if (!request->force_safety.empty()) {
      if (request->force_safety != recorded_safety) {
        spdlog::warn("{}: trained with safety '{}', run with '{}' (--force-safety: an ablation)",
                     path, recorded_safety, request->force_safety);
      }
      recorded_safety = request->force_safety;
      safety = request->force_safety;
    }
    for (const Field& f : {Field{"rules", weights->rules(), &rules},
                           Field{"observation", weights->observation(), &observation},
                           Field{"learning_reward", weights->learning_reward(), &learning},
                           Field{"safety", recorded_safety, &safety}}) {
      if (f.recorded.empty()) continue;
      if (f.wanted->empty()) {
        *f.wanted = f.recorded;
      } else if (*f.wanted != f.recorded && std::string(f.name) != "learning_reward") {
        return InvalidArgument(path + ": the policy was trained with " + f.name + " '" +
                               f.recorded + "', the evaluation asks for env." + f.name + " '" +
                               *f.wanted + "'");
      }
    }
    resolved.set_rules(rules);
    resolved.set_observation(observation);
    resolved.set_learning_reward(learning);
    resolved.set_safety(safety);
  } else if (request->method == "shielded-full-throttle") {
    resolved.set_safety("shield");
  }
  auto config = EnvConfigFromProto(resolved);
  if (!config.ok()) return config.status();
  EvalSetup setup;
  setup.env = *config;
  const int obs_dim = ObservationDim(setup.env.observation_kind);
  auto actions = weights ? PolicyActionsFrom(*weights, request, obs_dim, deterministic)
                         : MakeEvalActions(request, obs_dim, deterministic);
  if (!actions.ok()) return actions.status();
  setup.actions = std::move(*actions);
  return setup;
}

}  // namespace mtc::worker
