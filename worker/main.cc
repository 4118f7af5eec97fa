// mtc-worker: rollout worker. Subcommands:
//   rollout  one evaluation episode, metrics as JSON on stdout
//   train    episodes with the learner's policy, transitions to the learner
#include <google/protobuf/util/json_util.h>

#include <cstdio>
#include <iostream>
#include <memory>
#include <string>

#include "common/flags.h"
#include "common/log.h"
#include "nn/policy.h"
#include "worker/actions.h"
#include "worker/rollout.h"
#include "worker/scenario.h"
#include "worker/sumo_sim.h"

namespace {

using mtc::Flags;

void AddEnvFlags(Flags* f) {
  f->Add("step-length", "1", "simulation step length (s)");
  f->Add("collision-stoptime", "10", "collided vehicles stand still this long before removal (s)");
  f->Add("collision-action", "remove", "SUMO --collision.action after the stop: remove|teleport|warn|none");
  f->Add("time-to-teleport", "300", "SUMO --time-to-teleport (s; <0 disables)");
  f->Add("alpha", "1", "reward weight of throughput");
  f->Add("beta", "2", "reward weight of collisions");
  f->Add("gamma", "5", "reward weight of waiting");
  f->Add("wait-low", "20", "W_l (s)");
  f->Add("wait-high", "30", "W_h (s)");
}

mtc::worker::EnvConfig EnvConfigFromFlags(const Flags& f) {
  mtc::worker::EnvConfig c;
  c.step_length_s = f.GetDouble("step-length");
  c.collision_stoptime_s = f.GetDouble("collision-stoptime");
  c.collision_action = f.Get("collision-action");
  c.time_to_teleport_s = f.GetDouble("time-to-teleport");
  c.reward.alpha = f.GetDouble("alpha");
  c.reward.beta = f.GetDouble("beta");
  c.reward.gamma = f.GetDouble("gamma");
  c.reward.wait_low_s = f.GetDouble("wait-low");
  c.reward.wait_high_s = f.GetDouble("wait-high");
  return c;
}

int Rollout(int argc, char** argv) {
  Flags f("mtc-worker rollout",
          "mtc-worker rollout --scenario DIR --policy FILE|notl|tl|random [options]",
          "Runs one evaluation episode and prints its mtc.v1.EpisodeMetrics as JSON.");
  f.Add("scenario", "", "scenario directory (scenario.json, or one *.net.xml + one *.rou.xml)");
  f.Add("policy", "notl", "policy file (binary mtc.v1.PolicyWeights) or a baseline: notl|tl|random");
  f.Add("penetration", "1", "RV share P_rv for policy/random");
  f.Add("steps", "3000", "horizon (steps)");
  f.Add("seed", "0", "seed (SUMO and RV assignment)");
  f.AddBool("stochastic", false, "sample policy actions instead of the deterministic mean");
  AddEnvFlags(&f);
  if (auto rc = f.Parse(argc, argv, 2)) return *rc;
  if (f.Get("scenario").empty()) {
    std::cerr << "mtc-worker rollout: --scenario is required\n";
    return 2;
  }
  auto scenario = mtc::worker::LoadScenarioDir(f.Get("scenario"));
  if (!scenario.ok()) {
    std::cerr << "mtc-worker rollout: " << scenario.status().ToString() << "\n";
    return 1;
  }
  mtc::worker::EvalRequest req;
  req.seed = static_cast<uint64_t>(f.GetInt("seed"));
  req.steps = static_cast<int>(f.GetInt("steps"));
  req.penetration = f.GetDouble("penetration");
  const std::string policy = f.Get("policy");
  std::unique_ptr<mtc::worker::ActionSource> actions;
  if (policy == "notl" || policy == "tl") {
    req.method = policy;
  } else if (policy == "random") {
    req.method = "random";
    actions = std::make_unique<mtc::worker::RandomActions>(req.seed ^ 0x72616e64ull);
  } else {
    req.method = "policy";
    req.policy_ref = policy;
    auto weights = mtc::nn::LoadPolicyFile(policy);
    if (!weights.ok()) {
      std::cerr << "mtc-worker rollout: " << weights.status().ToString() << "\n";
      return 1;
    }
    auto p = mtc::nn::Policy::FromWeights(*weights);
    if (!p.ok()) {
      std::cerr << "mtc-worker rollout: " << policy << ": " << p.status().ToString() << "\n";
      return 1;
    }
    req.policy_ref = policy + "@v" + std::to_string(p->version());
    actions = std::make_unique<mtc::worker::PolicyActions>(
        std::make_shared<const mtc::nn::Policy>(std::move(*p)), !f.GetBool("stochastic"), req.seed);
  }
  if (req.penetration < 0 || req.penetration > 1) {
    std::cerr << "mtc-worker rollout: --penetration must be in [0, 1]\n";
    return 2;
  }
  mtc::worker::LibsumoSimulator sim;
  const mtc::v1::EpisodeMetrics m =
      mtc::worker::RunEvalEpisode(&sim, EnvConfigFromFlags(f), *scenario, req, actions.get());
  std::string json;
  google::protobuf::util::JsonPrintOptions opts;
  opts.always_print_primitive_fields = true;
  opts.preserve_proto_field_names = true;
  (void)google::protobuf::util::MessageToJsonString(m, &json, opts);
  std::cout << json << std::endl;
  if (m.failed()) {
    std::cerr << "mtc-worker rollout: episode failed: " << m.error() << "\n";
    return 1;
  }
  return 0;
}

int Usage(int rc) {
  (rc == 0 ? std::cout : std::cerr)
      << "usage: mtc-worker rollout|train [options]\n\n"
         "  rollout  one evaluation episode (policy or baseline), metrics as JSON\n"
         "  train    training episodes against a learner\n"
         "Run `mtc-worker <subcommand> --help` for its options.\n";
  return rc;
}

}  // namespace

int TrainMain(int argc, char** argv);  // train_main.cc

int main(int argc, char** argv) {
  if (argc < 2) return Usage(2);
  const std::string sub = argv[1];
  if (sub == "rollout") return Rollout(argc, argv);
  if (sub == "train") return TrainMain(argc, argv);
  if (sub == "--help" || sub == "-h" || sub == "--version") {
    Flags f("mtc-worker", "mtc-worker rollout|train [options]",
            "Rollout worker: one libsumo simulation per process.\n"
            "  rollout  one evaluation episode (policy or baseline), metrics as JSON\n"
            "  train    training episodes against a learner (transitions out, weights in)\n"
            "Run `mtc-worker <subcommand> --help` for its options.");
    if (auto rc = f.Parse(argc, argv, 1)) return *rc;
    return 0;
  }
  std::cerr << "mtc-worker: unknown subcommand '" << sub << "'\n";
  return Usage(2);
}
