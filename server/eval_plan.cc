#include "server/eval_plan.h"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <set>

namespace mtc::server {

bool IsBaseline(const std::string& m) {
  return m == "notl" || m == "tl" || m == "random" || m == "full-throttle" ||
         m == "shielded-full-throttle";
}

std::string PenetrationKey(double p) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2f", p);
  return buf;
}

bool IsPeriodicKey(const std::string& key) { return key.rfind(kPeriodicPrefix, 0) == 0; }
bool IsPeriodicTlKey(const std::string& key) { return key.rfind(kPeriodicTlPrefix, 0) == 0; }

uint64_t PeriodicUpdates(const std::string& key) {
  if (!IsPeriodicKey(key)) return 0;
  return std::strtoull(key.c_str() + sizeof(kPeriodicPrefix) - 1, nullptr, 10);
}

uint64_t SnapshotUpdates(const std::string& path) {
  const std::string name = std::filesystem::path(path).filename().string();
  if (name.rfind("policy-", 0) != 0) return 0;
  return std::strtoull(name.c_str() + 7, nullptr, 10);
}

mtc::v1::ScenarioSelector PeriodicSelector(const mtc::v1::TrainSpec& spec) {
  mtc::v1::ScenarioSelector sel = spec.eval_scenarios();
  if (sel.ids_size() == 0 && sel.split().empty()) sel.set_split("test");
  return sel;
}

std::vector<ResolvedScenario> Spread(std::vector<ResolvedScenario> all, size_t max) {
  if (all.size() <= max) return all;
  std::vector<ResolvedScenario> out;
  for (size_t i = 0; i < max; ++i) out.push_back(all[i * all.size() / max]);
  return out;
}

namespace {
uint32_t Horizon(const mtc::v1::TrainSpec& spec) {
  return spec.episode_steps() ? spec.episode_steps() : 1000;
}
}  // namespace

std::vector<PlannedTask> PeriodicTasks(const mtc::v1::TrainSpec& spec,
                                       const std::vector<ResolvedScenario>& scenarios,
                                       uint64_t updates, const std::string& policy) {
  // Distinct penetrations in the spec's order (a key per penetration).
  std::vector<double> pens;
  std::set<std::string> seen;
  for (double p : spec.penetrations()) {
    if (seen.insert(PenetrationKey(p)).second) pens.push_back(p);
  }
  if (pens.empty()) pens = {1.0};
  const std::string u = std::to_string(updates);
  std::vector<PlannedTask> out;
  for (const auto& s : scenarios) {
    for (double p : pens) {
      PlannedTask t;
      t.task.set_scenario_id(s.id);
      t.task.set_scenario_dir(s.dir);
      t.task.set_method("policy");
      t.task.set_penetration(p);
      t.task.set_seed(spec.seed());
      t.task.set_horizon_steps(Horizon(spec));
      t.task.set_policy_path(policy);
      *t.task.mutable_env() = spec.env();
      t.task.set_task_key(std::string(kPeriodicPrefix) + u + "|" + s.id + "|" + PenetrationKey(p) +
                          "|" + std::to_string(spec.seed()));
      t.label = "policy@" + u;
      out.push_back(std::move(t));
    }
  }
  return out;
}

std::vector<PlannedTask> PeriodicTlTasks(const mtc::v1::TrainSpec& spec,
                                         const std::vector<ResolvedScenario>& scenarios) {
  std::vector<PlannedTask> out;
  for (const auto& s : scenarios) {
    PlannedTask t;
    t.task.set_scenario_id(s.id);
    t.task.set_scenario_dir(s.dir);
    t.task.set_method("tl");
    t.task.set_penetration(0);
    t.task.set_seed(spec.seed());
    t.task.set_horizon_steps(Horizon(spec));
    *t.task.mutable_env() = spec.env();
    t.task.set_task_key(std::string(kPeriodicTlPrefix) + s.id + "|" + std::to_string(spec.seed()));
    t.label = kPeriodicTlMethod;
    out.push_back(std::move(t));
  }
  return out;
}

TrainProgress TrainProgressOf(const mtc::v1::TrainSpec& spec, uint64_t updates, uint64_t env_steps,
                              double elapsed_s, double updates_per_s) {
  TrainProgress out;
  if (spec.max_updates() > 0) {
    out.progress = std::max(out.progress, double(updates) / double(spec.max_updates()));
    if (updates_per_s > 0 && updates < spec.max_updates()) {
      out.eta_s = (double(spec.max_updates()) - double(updates)) / updates_per_s;
    }
  }
  if (spec.max_env_steps() > 0) {
    out.progress = std::max(out.progress, double(env_steps) / double(spec.max_env_steps()));
  }
  if (spec.max_wall_s() > 0) {
    out.progress = std::max(out.progress, elapsed_s / spec.max_wall_s());
    const double left = spec.max_wall_s() - elapsed_s;
    out.eta_s = out.eta_s > 0 ? std::min(out.eta_s, left) : left;
  }
  out.progress = std::clamp(out.progress, 0.0, 1.0);
  out.eta_s = std::max(0.0, out.eta_s);
  return out;
}

std::vector<PlannedTask> EvalJobTasks(const mtc::v1::EvalSpec& spec,
                                      const std::vector<ResolvedScenario>& scenarios,
                                      const std::vector<std::string>& policy_paths,
                                      const mtc::v1::EnvConfig& env) {
  const uint32_t repeats = spec.repeats() ? spec.repeats() : 5;
  const uint32_t horizon = spec.horizon_steps() ? spec.horizon_steps() : 3000;
  std::vector<double> pens(spec.penetrations().begin(), spec.penetrations().end());
  if (pens.empty()) pens = {1.0};
  size_t files = 0;
  for (const auto& p : policy_paths) files += !p.empty();
  std::vector<PlannedTask> tasks;
  for (int i = 0; i < spec.methods_size(); ++i) {
    const std::string& method = spec.methods(i);
    const std::string label = IsBaseline(method) ? method : files > 1 ? method : "policy";
    const std::vector<double> ps =
        (method == "notl" || method == "tl") ? std::vector<double>{0.0} : pens;
    for (const auto& s : scenarios) {
      for (double p : ps) {
        for (uint32_t r = 0; r < repeats; ++r) {
          PlannedTask t;
          t.task.set_scenario_id(s.id);
          t.task.set_scenario_dir(s.dir);
          t.task.set_method(IsBaseline(method) ? method : "policy");
          t.label = label;
          t.task.set_penetration(p);
          t.task.set_seed(spec.seed() + r);
          t.task.set_horizon_steps(horizon);
          t.task.set_policy_path(policy_paths[static_cast<size_t>(i)]);
          *t.task.mutable_env() = env;
          t.task.set_task_key(s.id + "|" + method + "|" + PenetrationKey(p) + "|" +
                              std::to_string(spec.seed() + r));
          tasks.push_back(std::move(t));
        }
      }
    }
  }
  return tasks;
}

}  // namespace mtc::server
