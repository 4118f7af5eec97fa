// ValidateSubmit as named phases: each returns the first refusal of its
// part of the spec (code and message are what clients and the security
// tests see).
#include "server/submit_check.h"

#include <google/protobuf/text_format.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "common/observation_layout.h"
#include "mtc/v1/learner.pb.h"

namespace mtc::server {

namespace {

Status CheckPenetrations(const google::protobuf::RepeatedField<double>& ps) {
  for (double p : ps) {
    if (!(p >= 0.0 && p <= 1.0)) {
      return InvalidArgument("penetration " + std::to_string(p) + " is outside [0, 1]");
    }
  }
  return Status::Ok();
}

// Bounds on what a client may ask for (names are printed by `mtc list`).
Status CheckName(const std::string& name) {
  if (name.size() > 200) {
    return InvalidArgument("name is " + std::to_string(name.size()) + " bytes long (at most 200)");
  }
  for (unsigned char c : name) {
    if (c < 0x20 || c == 0x7f) return InvalidArgument("name contains a control character");
  }
  return Status::Ok();
}

// A scenario selector that must resolve; a refusal names `field`.
Status CheckScenarios(const ScenarioResolver& resolver, const mtc::v1::ScenarioSelector& sel,
                      const std::string& field) {
  if (auto sc = resolver(sel); !sc.ok()) {
    return Status(sc.status().code(), field + ": " + sc.status().message());
  }
  return Status::Ok();
}

Status CheckTrainPenetrations(const mtc::v1::TrainSpec& t) {
  bool any_rv = t.penetrations_size() == 0;  // empty: 100 % RV
  for (double p : t.penetrations()) any_rv |= p > 0;
  if (!any_rv) {
    return InvalidArgument(
        "penetrations: at least one must be above 0 (without RVs there is no transition to "
        "learn from, and a budget of updates is never reached)");
  }
  return Status::Ok();
}

Status CheckHidden(const mtc::v1::SacConfig& sac) {
  if (sac.hidden_size() > 8) return InvalidArgument("sac.hidden: at most 8 layers");
  for (uint32_t h : sac.hidden()) {
    if (h == 0 || h > 4096) {
      return InvalidArgument("sac.hidden: layer size " + std::to_string(h) +
                             " is outside [1, 4096]");
    }
  }
  return Status::Ok();
}

// The learner's memory, estimated before anything is started: actor
// (weights + 2 Adam moments), two critics and their targets (+ Adam), the
// replay (two observations, action, reward, done per transition), and
// the batch. Refused above kMaxLearnerBytes, naming the estimate.
Status CheckLearnerMemory(const mtc::v1::TrainSpec& t) {
  const double obs = t.sac().obs_dim() ? t.sac().obs_dim()
                                       : std::max(1, ObservationDimOf(t.env().observation()));
  const double act = t.sac().act_dim() ? t.sac().act_dim() : 1;
  std::vector<double> hidden(t.sac().hidden().begin(), t.sac().hidden().end());
  if (hidden.empty()) hidden = {256, 256};
  auto params = [&](double in, double out) {
    double p = 0, prev = in;
    for (double h : hidden) {
      p += (prev + 1) * h;
      prev = h;
    }
    return p + (prev + 1) * out;
  };
  const double replay = t.sac().replay_capacity() ? double(t.sac().replay_capacity()) : 1e6;
  const double batch = t.sac().batch_size() ? t.sac().batch_size() : 256;
  const double widest = *std::max_element(hidden.begin(), hidden.end());
  const double bytes = 4.0 * (3 * params(obs, 2 * act) + 2 * 5 * params(obs + act, 1) +
                              replay * (2 * obs + act + 3) + 8 * batch * std::max(widest, obs));
  constexpr double kMaxLearnerBytes = 8.0 * (1ull << 30);
  if (bytes > kMaxLearnerBytes) {
    char msg[256];
    std::snprintf(msg, sizeof(msg),
                  "sac: the learner would need about %.1f GiB (networks %s, replay_capacity "
                  "%.0f, batch_size %.0f), more than the %.0f GiB a job may use",
                  bytes / (1ull << 30), "of sac.hidden", replay, batch,
                  kMaxLearnerBytes / (1ull << 30));
    return InvalidArgument(msg);
  }
  if (t.sac().batch_size() > 65536) return InvalidArgument("sac.batch_size: at most 65536");
  if (t.sac().obs_dim() > 4096) return InvalidArgument("sac.obs_dim: at most 4096");
  if (t.sac().act_dim() > 16) return InvalidArgument("sac.act_dim: at most 16");
  return Status::Ok();
}

Status CheckTrainBudgets(const mtc::v1::TrainSpec& t) {
  if (t.workers() > 1024) return InvalidArgument("workers: at most 1024");
  if (t.episode_steps() > 1000000) return InvalidArgument("episode_steps: at most 1000000");
  if (t.max_wall_s() > 30 * 86400.0) {
    return InvalidArgument("max_wall_s: at most 30 days (2592000 s)");
  }
  if (t.max_updates() > (1ull << 40) || t.max_env_steps() > (1ull << 40)) {
    return InvalidArgument("max_updates and max_env_steps must be at most 2^40");
  }
  if (t.max_updates() == 0 && t.max_env_steps() == 0 && t.max_wall_s() <= 0) {
    return InvalidArgument("train spec needs a budget: max_updates, max_env_steps or max_wall_s");
  }
  MTC_RETURN_IF_ERROR(CheckPenetrations(t.penetrations()));
  if (t.max_wall_s() < 0) return InvalidArgument("max_wall_s must not be negative");
  return Status::Ok();
}

Status CheckObservationDim(const mtc::v1::TrainSpec& t) {
  const int dim = ObservationDimOf(t.env().observation());
  if (t.sac().obs_dim() != 0 && t.sac().obs_dim() != static_cast<uint32_t>(dim)) {
    return InvalidArgument("sac.obs_dim " + std::to_string(t.sac().obs_dim()) +
                           " does not match env.observation '" +
                           (t.env().observation().empty() ? "paper" : t.env().observation()) +
                           "' (" + std::to_string(dim) + " floats)");
  }
  return Status::Ok();
}

std::string LayerSizes(const google::protobuf::RepeatedField<uint32_t>& h) {
  std::string out = "[";
  for (uint32_t v : h) {
    if (out.size() > 1) out += ',';
    out += std::to_string(v);
  }
  out += ']';
  return out;
}

// A fine-tune goes on with the checkpoint's networks and SAC settings: the
// observation must be the one they were trained on, and every other sac
// field the spec sets must equal the checkpoint's.
Status CheckFineTune(const mtc::v1::TrainSpec& t, const Artifacts& artifacts) {
  if (t.init_from().empty()) return Status::Ok();
  const int dim = ObservationDimOf(t.env().observation());
  auto cp = artifacts.InitCheckpoint(t.init_from(), nullptr);
  if (!cp.ok()) return cp.status();
  const std::string obs = t.env().observation().empty() ? "paper" : t.env().observation();
  if (cp->config().obs_dim() != static_cast<uint32_t>(dim)) {
    return InvalidArgument("init_from " + t.init_from() + " was trained on " +
                           std::to_string(cp->config().obs_dim()) +
                           "-float observations (its checkpoint's sac.obs_dim), but "
                           "env.observation '" + obs + "' gives " + std::to_string(dim));
  }
  if (t.sac().hidden_size() > 0 &&
      LayerSizes(t.sac().hidden()) != LayerSizes(cp->config().hidden())) {
    return InvalidArgument("sac.hidden " + LayerSizes(t.sac().hidden()) +
                           " differs from init_from " + t.init_from() + "'s " +
                           LayerSizes(cp->config().hidden()));
  }
  const auto* refl = t.sac().GetReflection();
  std::vector<const google::protobuf::FieldDescriptor*> set;
  refl->ListFields(t.sac(), &set);
  for (const auto* f : set) {
    if (f->name() == "hidden" || f->name() == "obs_dim") continue;
    std::string a, b;
    google::protobuf::TextFormat::PrintFieldValueToString(t.sac(), f, -1, &a);
    google::protobuf::TextFormat::PrintFieldValueToString(cp->config(), f, -1, &b);
    if (a != b) {
      return InvalidArgument("sac." + f->name() + " " + a + " differs from init_from " +
                             t.init_from() + "'s " + b +
                             ": a fine-tune takes its SAC settings from the checkpoint");
    }
  }
  return Status::Ok();
}

Status CheckEvalBounds(const mtc::v1::EvalSpec& e) {
  if (e.methods_size() == 0) return InvalidArgument("eval spec needs at least one method");
  if (e.methods_size() > 64) return InvalidArgument("eval spec: at most 64 methods");
  for (const auto& m : e.methods()) {
    if (m.empty()) return InvalidArgument("eval spec has an empty method");
    if (m.size() > 4096) return InvalidArgument("eval spec: a method of more than 4096 bytes");
  }
  MTC_RETURN_IF_ERROR(CheckPenetrations(e.penetrations()));
  if (e.repeats() > 100) return InvalidArgument("repeats must be at most 100");
  if (e.workers() > 1024) return InvalidArgument("workers: at most 1024");
  if (e.horizon_steps() > 1000000) return InvalidArgument("horizon_steps too large");
  return Status::Ok();
}

// A policy runs under the rules, observation and safety layer it was
// trained with: methods[i] resolves, and its record agrees with env.
Status CheckPolicy(const mtc::v1::EvalSpec& e, int i, const Artifacts& artifacts) {
  auto p = artifacts.ResolvePolicy(e.methods(i));
  if (!p.ok()) {
    return Status(p.status().code(), "methods[" + std::to_string(i) + "]: " + p.status().message());
  }
  if (p->path.empty()) return Status::Ok();
  const mtc::v1::PolicyWeights& rec = p->record;
  const std::string obs =
      rec.observation().empty() && rec.obs_dim() == 60 ? "paper" : rec.observation();
  const std::string which = "methods[" + std::to_string(i) + "]: policy " + e.methods(i);
  if (!e.env().observation().empty() && !obs.empty() && obs != e.env().observation()) {
    return InvalidArgument(which + " was trained with observation '" + obs +
                           "', env.observation asks for '" + e.env().observation() + "'");
  }
  const std::string safety = rec.safety().empty() ? "off" : rec.safety();
  if (!e.env().safety().empty() && e.env().safety() != safety) {
    return InvalidArgument(which + " was trained with safety '" + safety +
                           "', env.safety asks for '" + e.env().safety() + "'");
  }
  if (!e.env().rules().empty() && !rec.rules().empty() && rec.rules() != e.env().rules()) {
    return InvalidArgument(which + " was trained with rules '" + rec.rules() +
                           "', env.rules asks for '" + e.env().rules() + "'");
  }
  return Status::Ok();
}

}  // namespace

Status ValidateEnvNames(const mtc::v1::EnvConfig& env) {
  if (!env.rules().empty() && env.rules() != "mtc" && env.rules() != "paper") {
    return InvalidArgument("env.rules: unknown rule set '" + env.rules() + "' (want mtc|paper)");
  }
  if (ObservationDimOf(env.observation()) < 0) {
    return InvalidArgument("env.observation: unknown observation '" + env.observation() +
                           "' (want paper|conflict)");
  }
  if (!env.safety().empty() && env.safety() != "off" && env.safety() != "shield") {
    return InvalidArgument("env.safety: unknown safety layer '" + env.safety() +
                           "' (want off|shield)");
  }
  if (env.has_shield_margin_s() &&
      !(env.shield_margin_s() >= 0 && std::isfinite(env.shield_margin_s()))) {
    return InvalidArgument("env.shield_margin_s must be a finite number >= 0 (got " +
                           std::to_string(env.shield_margin_s()) + ")");
  }
  if (!env.learning_reward().empty() && env.learning_reward() != "global" &&
      env.learning_reward() != "local") {
    return InvalidArgument("env.learning_reward: unknown '" + env.learning_reward() +
                           "' (want global|local)");
  }
  return Status::Ok();
}

Status ValidateTrainSpec(const mtc::v1::TrainSpec& t, const Artifacts& artifacts,
                         const ScenarioResolver& resolver) {
  MTC_RETURN_IF_ERROR(CheckName(t.name()));
  MTC_RETURN_IF_ERROR(CheckTrainPenetrations(t));
  MTC_RETURN_IF_ERROR(CheckHidden(t.sac()));
  MTC_RETURN_IF_ERROR(CheckLearnerMemory(t));
  MTC_RETURN_IF_ERROR(CheckTrainBudgets(t));
  MTC_RETURN_IF_ERROR(ValidateEnvNames(t.env()));
  MTC_RETURN_IF_ERROR(CheckObservationDim(t));
  MTC_RETURN_IF_ERROR(CheckFineTune(t, artifacts));
  MTC_RETURN_IF_ERROR(CheckScenarios(resolver, t.scenarios(), "scenarios"));
  if (t.eval_every_updates() > 0) {
    MTC_RETURN_IF_ERROR(CheckScenarios(resolver, PeriodicSelector(t), "eval_scenarios"));
  }
  return Status::Ok();
}

Status ValidateEvalSpec(const mtc::v1::EvalSpec& e, const Artifacts& artifacts,
                        const ScenarioResolver& resolver) {
  MTC_RETURN_IF_ERROR(CheckName(e.name()));
  MTC_RETURN_IF_ERROR(CheckEvalBounds(e));
  MTC_RETURN_IF_ERROR(ValidateEnvNames(e.env()));
  for (int i = 0; i < e.methods_size(); ++i) MTC_RETURN_IF_ERROR(CheckPolicy(e, i, artifacts));
  mtc::v1::ScenarioSelector sel = e.scenarios();
  if (sel.ids_size() == 0 && sel.split().empty()) sel.set_split("test");
  return CheckScenarios(resolver, sel, "scenarios");
}

Status ValidateSubmit(const mtc::v1::SubmitJob& submit, const Artifacts& artifacts,
                      const ScenarioResolver& resolver) {
  if (submit.has_train()) return ValidateTrainSpec(submit.train(), artifacts, resolver);
  if (submit.has_eval()) return ValidateEvalSpec(submit.eval(), artifacts, resolver);
  return InvalidArgument("SubmitJob carries neither a train nor an eval spec");
}

}  // namespace mtc::server
