// _mtc: the Python binding of the worker's environment and policy inference.
//
// NativeEnv wraps mtc::worker::Env on libsumo -- the code path of
// `mtc-worker rollout` and `mtc-worker train`, linked from mtc_worker, not a
// copy -- with arrays in and out (python/mtc/env.py builds the PettingZoo
// parallel API on top). NativePolicy is nn::Policy, the worker's inference.
//
// Errors: a bad argument (shape, id, NaN, option, a policy of another
// observation size) raises ValueError naming the field; a missing file
// FileNotFoundError; SUMO and everything else RuntimeError. A failed call
// leaves the object usable (a SUMO error mid-episode ends the episode: reset).
//
// libsumo holds one simulation per process: a second NativeEnv may exist but
// only one runs an episode at a time (reset of another raises RuntimeError).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>
#include <vector>

#include "common/proto_json.h"
#include "common/status.h"
#include "mtc/v1/jobs.pb.h"
#include "mtc/v1/rollout.pb.h"
#include "nn/policy.h"
#include "worker/env.h"
#include "worker/rollout.h"
#include "worker/scenario.h"
#include "worker/serve.h"
#include "worker/sumo_sim.h"

namespace py = pybind11;

namespace {

using Floats = py::array_t<float, py::array::c_style | py::array::forcecast>;

[[noreturn]] void Raise(const mtc::Status& st, const std::string& where) {
  const std::string msg = where.empty() ? st.message() : where + ": " + st.message();
  switch (st.code()) {
    case mtc::StatusCode::kInvalidArgument:
      throw py::value_error(msg);
    case mtc::StatusCode::kNotFound:
      PyErr_SetString(PyExc_FileNotFoundError, msg.c_str());
      throw py::error_already_set();
    default:
      throw std::runtime_error(msg);
  }
}

// (n, dim) float32 array from an obs_dim x n column-major matrix (one row per agent).
Floats RowsOf(const Eigen::MatrixXf& m) {
  Floats out({static_cast<py::ssize_t>(m.cols()), static_cast<py::ssize_t>(m.rows())});
  if (m.size() > 0) std::memcpy(out.mutable_data(), m.data(), sizeof(float) * m.size());
  return out;
}

// An (n,) or (n, 1) action array as a 1 x n matrix; checked for shape and NaN.
Eigen::MatrixXf ActionsFrom(const Floats& a, size_t n) {
  const bool column = a.ndim() == 2 && a.shape(1) == 1;
  if (!(a.ndim() == 1 || column) || static_cast<size_t>(a.shape(0)) != n) {
    std::string shape = "(";
    for (py::ssize_t i = 0; i < a.ndim(); ++i) shape += (i ? ", " : "") + std::to_string(a.shape(i));
    throw py::value_error("actions: shape " + shape + (a.ndim() == 1 ? ",)" : ")") +
                          ", want (" + std::to_string(n) + ",) or (" + std::to_string(n) +
                          ", 1): one acceleration per agent in `ids`");
  }
  Eigen::MatrixXf m(1, static_cast<Eigen::Index>(n));
  const float* p = a.data();
  for (size_t j = 0; j < n; ++j) {
    if (!std::isfinite(p[j])) {
      throw py::value_error("actions[" + std::to_string(j) + "]: not a finite number");
    }
    m(0, static_cast<Eigen::Index>(j)) = p[j];
  }
  return m;
}

py::object JsonToPython(const google::protobuf::Message& m) {
  return py::module_::import("json").attr("loads")(
      mtc::ToJson(m, {.pretty = false, .proto_names = true, .all_fields = true,
                      .int64_as_numbers = true}));
}

const void* g_running_env = nullptr;  // the NativeEnv whose episode holds libsumo

class NativeEnv {
 public:
  // env_json: protobuf JSON of mtc.v1.EnvConfig (field names as in the
  // .proto), validated by the worker's EnvConfigFromProto.
  // policy_path: a policy file whose recorded rules, observation and
  // learning reward fill those left empty (one set to something else is
  // refused) -- PrepareEval, as `mtc-worker rollout --policy` does.
  NativeEnv(const std::string& scenario_dir, const std::string& env_json, double penetration,
            bool traffic_lights, int horizon, const std::string& policy_path)
      : horizon_(horizon) {
    mtc::v1::EnvConfig proto;
    if (auto st = mtc::FromJson(env_json, &proto, "env"); !st.ok()) {
      throw py::value_error(st.message());
    }
    auto cfg = mtc::worker::EnvConfigFromProto(proto);
    if (!cfg.ok()) Raise(cfg.status(), "env");
    config_ = *cfg;
    if (!policy_path.empty()) {
      mtc::worker::EvalRequest req;
      req.method = "policy";
      req.policy_ref = policy_path;
      auto setup = mtc::worker::PrepareEval(&req, proto, true);
      if (!setup.ok()) Raise(setup.status(), "policy");
      config_ = setup->env;
    }
    config_.transition_fraction = 1.0;  // one transition per agent that acted
    if (!(penetration >= 0 && penetration <= 1)) {
      throw py::value_error("penetration: " + std::to_string(penetration) + " is not in [0, 1]");
    }
    if (horizon <= 0) throw py::value_error("horizon: must be > 0 steps");
    if (traffic_lights && penetration > 0) {
      throw py::value_error(
          "traffic_lights: the TL baseline runs without RVs (penetration 0), got penetration " +
          std::to_string(penetration));
    }
    penetration_ = penetration;
    traffic_lights_ = traffic_lights;
    auto sc = mtc::worker::LoadScenarioDir(scenario_dir);
    if (!sc.ok()) Raise(sc.status(), "scenario_dir");
    scenario_ = *sc;
    env_ = std::make_unique<mtc::worker::Env>(&sim_, config_);
  }
  ~NativeEnv() { Close(); }

  py::tuple Reset(uint64_t seed) {
    if (g_running_env != nullptr && g_running_env != this) {
      throw std::runtime_error(
          "reset: another env of this process runs a simulation (libsumo holds one per "
          "process): close it first, or use mtc.SubprocVecEnv for several");
    }
    mtc::worker::EpisodeSpec spec;
    spec.penetration = penetration_;
    spec.seed = seed;
    spec.rules = traffic_lights_ ? mtc::worker::TrafficRules::kSignals
                                 : mtc::worker::TrafficRules::kNoRightOfWay;
    spec.max_steps = horizon_;
    // Claimed before the GIL is released: another thread's reset sees it.
    g_running_env = this;
    mtc::Status st;
    {
      py::gil_scoped_release unlocked;
      std::lock_guard<std::mutex> lock(mu_);
      st = env_->Reset(scenario_, spec);
    }
    if (!st.ok()) {
      g_running_env = nullptr;
      Raise(st, "reset (SUMO)");
    }
    return py::make_tuple(env_->rv_ids(), RowsOf(env_->observations()));
  }

  // One step. ids: the agents acting (must be exactly the current agents, in
  // any order); actions: one acceleration each (m/s^2, clipped to the limit).
  py::dict Step(const std::vector<std::string>& ids, const Floats& actions) {
    if (!env_->running()) {
      throw std::runtime_error(closed_ ? "step: the env is closed"
                                       : "step: no episode is running (call reset)");
    }
    if (env_->episode_over()) {
      throw std::runtime_error("step: the episode is over (" + std::to_string(env_->steps()) +
                               " steps, the horizon): call reset");
    }
    const std::vector<std::string>& agents = env_->rv_ids();
    Eigen::MatrixXf given = ActionsFrom(actions, ids.size());
    Eigen::MatrixXf act(1, static_cast<Eigen::Index>(agents.size()));
    if (ids == agents) {
      act = given;
    } else {
      std::unordered_map<std::string, int> col;
      for (size_t j = 0; j < agents.size(); ++j) col.emplace(agents[j], static_cast<int>(j));
      std::vector<char> seen(agents.size(), 0);
      for (size_t i = 0; i < ids.size(); ++i) {
        auto it = col.find(ids[i]);
        if (it == col.end()) {
          throw py::value_error("ids[" + std::to_string(i) + "]: '" + ids[i] +
                                "' is not an agent of this step");
        }
        if (seen[it->second]) throw py::value_error("ids: '" + ids[i] + "' given twice");
        seen[it->second] = 1;
        act(0, it->second) = given(0, static_cast<Eigen::Index>(i));
      }
      for (size_t j = 0; j < agents.size(); ++j) {
        if (!seen[j]) throw py::value_error("ids: agent '" + agents[j] + "' has no action");
      }
    }
    const std::vector<std::string> acted = agents;
    mtc::v1::TransitionBatch batch;
    mtc::Status st;
    {
      py::gil_scoped_release unlocked;
      std::lock_guard<std::mutex> lock(mu_);
      st = env_->Step(act, &batch);
    }
    if (!st.ok()) {
      env_->Close();
      g_running_env = nullptr;
      Raise(st, "step (SUMO; the episode is over, reset)");
    }
    const int dim = env_->obs_dim();
    const size_t n = acted.size();
    if (static_cast<size_t>(batch.reward_size()) != n) {
      throw std::runtime_error("step: " + std::to_string(batch.reward_size()) +
                               " transitions for " + std::to_string(n) + " agents");
    }
    py::array_t<float> rewards(n), final_obs({static_cast<py::ssize_t>(n), static_cast<py::ssize_t>(dim)});
    py::array_t<bool> term(n), trunc(n);
    for (size_t j = 0; j < n; ++j) {
      rewards.mutable_data()[j] = batch.reward(static_cast<int>(j));
      term.mutable_data()[j] = batch.done(static_cast<int>(j));
      trunc.mutable_data()[j] = batch.truncated(static_cast<int>(j));
    }
    if (n > 0) std::memcpy(final_obs.mutable_data(), batch.next_obs().data(), sizeof(float) * n * dim);
    const mtc::worker::RewardTerms& r = env_->last_reward();
    py::dict out;
    out["acted"] = acted;
    out["rewards"] = rewards;
    out["terminated"] = term;
    out["truncated"] = trunc;
    out["next_obs"] = final_obs;  // per acted agent: its observation after the step
    out["ids"] = env_->episode_over() ? std::vector<std::string>{} : env_->rv_ids();
    out["obs"] = RowsOf(env_->observations());
    out["global_reward"] = r.total;
    out["step"] = env_->steps();
    out["vehicles"] = env_->vehicles_in_network();
    out["episode_over"] = env_->episode_over();
    return out;
  }

  py::object Metrics() {
    if (!env_->running() && env_->steps() == 0) {
      throw std::runtime_error("metrics: no episode was run (call reset)");
    }
    return JsonToPython(env_->Metrics());
  }

  void Close() {
    std::lock_guard<std::mutex> lock(mu_);  // not while another thread steps
    if (env_) env_->Close();
    if (g_running_env == this) g_running_env = nullptr;
    closed_ = true;
  }

  int obs_dim() const { return env_->obs_dim(); }
  double action_limit() const { return config_.action_limit; }
  int steps() const { return env_->steps(); }
  int horizon() const { return horizon_; }
  bool running() const { return env_->running(); }
  bool episode_over() const { return env_->episode_over(); }
  std::vector<std::string> agents() const {
    return env_->running() && !env_->episode_over() ? env_->rv_ids() : std::vector<std::string>{};
  }
  std::string scenario_id() const { return scenario_.scenario.id(); }
  std::string rules() const { return mtc::worker::RuleSetName(config_.rules); }
  std::string observation() const { return mtc::worker::ObservationName(config_.observation_kind); }
  std::string learning_reward() const {
    return mtc::worker::LearningRewardName(config_.learning.reward);
  }
  int speed_mode() const { return config_.speed_mode; }

 private:
  mtc::worker::LibsumoSimulator sim_;
  mtc::worker::EnvConfig config_;
  mtc::worker::ScenarioInfo scenario_;
  std::unique_ptr<mtc::worker::Env> env_;
  double penetration_ = 1.0;
  bool traffic_lights_ = false;
  int horizon_ = 3000;
  bool closed_ = false;
  std::mutex mu_;  // Reset/Step run without the GIL; Close waits for them
};

class NativePolicy {
 public:
  explicit NativePolicy(const std::string& path) : path_(path) {
    auto w = mtc::nn::LoadPolicyFile(path);
    if (!w.ok()) Raise(w.status(), "");
    weights_ = *w;
    auto p = mtc::nn::Policy::FromWeights(weights_);
    if (!p.ok()) Raise(p.status(), path);
    policy_ = std::make_unique<mtc::nn::Policy>(std::move(*p));
  }
  // obs: (n, obs_dim) -> (n,) deterministic actions scale*tanh(mean).
  py::array_t<float> Act(const Floats& obs) const {
    if (obs.ndim() != 2 || obs.shape(1) != policy_->obs_dim()) {
      std::string got = obs.ndim() == 2 ? "(" + std::to_string(obs.shape(0)) + ", " +
                                              std::to_string(obs.shape(1)) + ")"
                                        : std::to_string(obs.ndim()) + " dimensions";
      throw py::value_error("obs: " + got + ", the policy " + path_ + " takes (n, " +
                            std::to_string(policy_->obs_dim()) + ")");
    }
    const auto n = static_cast<Eigen::Index>(obs.shape(0));
    Eigen::MatrixXf x(policy_->obs_dim(), n);
    if (n > 0) std::memcpy(x.data(), obs.data(), sizeof(float) * x.size());
    Eigen::MatrixXf a;
    {
      py::gil_scoped_release unlocked;
      policy_->Act(x, true, nullptr, &a);
    }
    py::array_t<float> out(n);
    for (Eigen::Index j = 0; j < n; ++j) out.mutable_data()[j] = a(0, j);
    return out;
  }
  int obs_dim() const { return policy_->obs_dim(); }
  int act_dim() const { return policy_->act_dim(); }
  float action_scale() const { return policy_->action_scale(); }
  uint64_t version() const { return policy_->version(); }
  std::string rules() const { return weights_.rules(); }
  std::string observation() const { return weights_.observation(); }
  std::string learning_reward() const { return weights_.learning_reward(); }
  std::string path() const { return path_; }

 private:
  std::string path_;
  mtc::v1::PolicyWeights weights_;
  std::unique_ptr<mtc::nn::Policy> policy_;
};

}  // namespace

PYBIND11_MODULE(_mtc, m) {
  m.doc() = "mtc's C++ environment (worker/env.h on libsumo) and policy inference";

  py::class_<NativeEnv>(m, "NativeEnv")
      .def(py::init<const std::string&, const std::string&, double, bool, int,
                    const std::string&>(),
           py::arg("scenario_dir"), py::arg("env_json"), py::arg("penetration"),
           py::arg("traffic_lights"), py::arg("horizon"), py::arg("policy_path") = "")
      .def("reset", &NativeEnv::Reset, py::arg("seed"),
           "Starts an episode; returns (agent ids, observations (n, obs_dim) float32).")
      .def("step", &NativeEnv::Step, py::arg("ids"), py::arg("actions"),
           "One step: a dict of arrays (acted, rewards, terminated, truncated, next_obs, "
           "ids, obs, global_reward, step, vehicles, episode_over).")
      .def("metrics", &NativeEnv::Metrics,
           "The episode's mtc.v1.EpisodeMetrics as a dict (snake_case, every field).")
      .def("close", &NativeEnv::Close)
      .def_property_readonly("obs_dim", &NativeEnv::obs_dim)
      .def_property_readonly("action_limit", &NativeEnv::action_limit)
      .def_property_readonly("steps", &NativeEnv::steps)
      .def_property_readonly("horizon", &NativeEnv::horizon)
      .def_property_readonly("running", &NativeEnv::running)
      .def_property_readonly("episode_over", &NativeEnv::episode_over)
      .def_property_readonly("agents", &NativeEnv::agents)
      .def_property_readonly("scenario_id", &NativeEnv::scenario_id)
      .def_property_readonly("rules", &NativeEnv::rules)
      .def_property_readonly("observation", &NativeEnv::observation)
      .def_property_readonly("learning_reward", &NativeEnv::learning_reward)
      .def_property_readonly("speed_mode", &NativeEnv::speed_mode);

  py::class_<NativePolicy>(m, "NativePolicy")
      .def(py::init<const std::string&>(), py::arg("path"))
      .def("act", &NativePolicy::Act, py::arg("obs"),
           "Deterministic actions (n,) for observations (n, obs_dim): the worker's inference.")
      .def_property_readonly("obs_dim", &NativePolicy::obs_dim)
      .def_property_readonly("act_dim", &NativePolicy::act_dim)
      .def_property_readonly("action_scale", &NativePolicy::action_scale)
      .def_property_readonly("version", &NativePolicy::version)
      .def_property_readonly("rules", &NativePolicy::rules)
      .def_property_readonly("observation", &NativePolicy::observation)
      .def_property_readonly("learning_reward", &NativePolicy::learning_reward)
      .def_property_readonly("path", &NativePolicy::path);

  m.def(
      "observation_dim",
      [](const std::string& kind) {
        auto k = mtc::worker::ParseObservation(kind, "observation");
        if (!k.ok()) Raise(k.status(), "");
        return mtc::worker::ObservationDim(*k);
      },
      py::arg("kind"));
}
