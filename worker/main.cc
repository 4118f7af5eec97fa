// mtc-worker: rollout worker. Subcommands:
//   rollout  one evaluation episode, metrics as JSON on stdout
//   train    episodes with the learner's policy, transitions to the learner
#include "common/proto_json.h"
#include <unistd.h>

#include <algorithm>
#include <fcntl.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "common/file_util.h"
#include "common/flags.h"
#include "common/log.h"
#include "nn/policy.h"
#include "worker/actions.h"
#include "worker/rollout.h"
#include "worker/scenario.h"
#include "worker/serve.h"
#include "worker/sumo_sim.h"
#include "worker/train_loop.h"

namespace {

using mtc::Flags;

void AddEnvFlags(Flags* f) {
  f->Add("rules", "",
         "rule set: mtc (one speed mode, 7, for every vehicle of every method; per-agent "
         "learning signal) or paper (the authors' code: speed mode 39 for RVs and HVs, human "
         "noise, global reward). Default: mtc, or the rules a --policy file records")
      .Choices({"mtc", "paper"});
  f->Add("observation", "",
         "paper (60 floats) or conflict (88: + ego and conflict features). Default: paper, or "
         "what a --policy file records")
      .Choices({"paper", "conflict"});
  f->Add("safety", "",
         "safety layer of the RVs: off, or shield (stop before a junction movement a foe "
         "reaches within the margin; worker/shield.h). Default: off, or what a --policy file "
         "records")
      .Choices({"off", "shield"});
  f->Add("shield-margin", "", "the shield's time gap at a conflict area (s, >= 0; default 2; merges twice it)");
  f->Add("speed-mode", "", "override the rule set's speed mode of every vehicle (0..127)");
  f->Add("human-noise", "", "1: upstream's +/-10 m/s^2 human noise each step (paper: on)");
  f->Add("step-length", "1", "simulation step length (s)");
  f->Add("collision-stoptime", "10", "collided vehicles stand still this long before removal (s)");
  f->Add("collision-action", "remove", "SUMO --collision.action after the stop")
      .Choices({"remove", "teleport", "warn", "none"});
  f->Add("time-to-teleport", "300", "SUMO --time-to-teleport (s; <0 disables)");
  f->Add("car-follow-model", "IDM", "car-following model of all vehicles (the paper: IDM)");
  f->Add("alpha", "1", "reward weight of throughput");
  f->Add("beta", "2", "reward weight of collisions");
  f->Add("gamma", "5", "reward weight of waiting");
  f->Add("wait-low", "20", "W_l (s)");
  f->Add("wait-high", "30", "W_h (s)");
}

// The env flags as the job contract's EnvConfig, so that the CLI and the
// service validate them with one function (EnvConfigFromProto).
mtc::v1::EnvConfig EnvProtoFromFlags(const Flags& f) {
  mtc::v1::EnvConfig p;
  p.set_rules(f.Get("rules"));
  p.set_observation(f.Get("observation"));
  p.set_safety(f.Get("safety"));
  if (!f.Get("shield-margin").empty()) p.set_shield_margin_s(f.GetDouble("shield-margin"));
  if (!f.Get("speed-mode").empty()) {
    const int64_t v = f.GetInt("speed-mode");
    if (v < 0 || v > 127) {
      std::cerr << "--speed-mode: a SUMO speed mode is 0..127, got " << v << "\n";
      std::exit(2);
    }
    p.set_speed_mode(static_cast<int32_t>(v));
  }
  if (!f.Get("human-noise").empty()) p.set_human_speed_noise(f.GetInt("human-noise") != 0);
  p.set_step_length_s(f.GetDouble("step-length"));
  p.set_collision_stoptime_s(f.GetDouble("collision-stoptime"));
  p.set_reward_alpha(f.GetDouble("alpha"));
  p.set_reward_beta(f.GetDouble("beta"));
  p.set_reward_gamma(f.GetDouble("gamma"));
  p.set_wait_low_s(f.GetDouble("wait-low"));
  p.set_wait_high_s(f.GetDouble("wait-high"));
  return p;
}

// Knobs the contract does not carry (SUMO options of the CLI only).
void ApplySumoFlags(const Flags& f, mtc::worker::EnvConfig* c) {
  c->collision_action = f.Get("collision-action");
  c->time_to_teleport_s = f.GetDouble("time-to-teleport");
  c->car_follow_model = f.Get("car-follow-model");
}

void AddRolloutFlags(Flags* f) {
  f->Add("scenario", "", "scenario directory (scenario.json, or one *.net.xml + one *.rou.xml)")
      .Required();
  f->Add("policy", "notl",
         "policy file (binary mtc.v1.PolicyWeights) or a baseline: "
         "notl|tl|random|full-throttle|shielded-full-throttle");
  f->Add("penetration", "1", "RV share P_rv for policy/random");
  f->Add("steps", "3000", "horizon (steps)");
  f->Add("seed", "0", "seed (SUMO and RV assignment)");
  f->AddBool("stochastic", false, "sample policy actions instead of the deterministic mean");
  f->AddBool("gui", false,
             "watch the episode in sumo-gui (mtc-worker-gui over libtraci; needs a display): RVs "
             "red, HVs grey");
  f->Add("gui-delay", "100", "--gui: milliseconds between steps");
  f->Add("screenshot", "", "--gui: write a PNG of the view at --screenshot-step");
  f->Add("screenshot-step", "", "--gui: the step of the screenshot (default: the last)");
  f->Add("force-safety", "",
         "ablations only: run the --policy file under this safety layer whatever it was "
         "trained with (a warning names both; the service never does this)")
      .Choices({"off", "shield"});
  f->Add("fcd-output", "", "SUMO --fcd-output FILE: every vehicle's position each step");
  f->Add("tripinfo-output", "", "SUMO --tripinfo-output FILE: one record per finished trip");
  f->Add("summary-output", "", "SUMO --summary-output FILE: network totals each step");
  AddEnvFlags(f);
}

// The --gui flags: without libtraci, --gui runs the same command in
// mtc-worker-gui; in mtc-worker-gui, stdout is set aside for the JSON
// (*json_fd). An exit code when the rollout ends here.
std::optional<int> SetUpGui(const Flags& f, int argc, char** argv, int* json_fd) {
#ifndef MTC_SUMO_GUI
  (void)json_fd;
  if (f.GetBool("gui")) {
    // The same command in mtc-worker-gui (next to this binary), which links
    // libtraci and drives sumo-gui instead of in-process libsumo.
    char self[4096];
    const ssize_t n = readlink("/proc/self/exe", self, sizeof(self) - 1);
    std::string gui = n > 0 ? std::string(self, static_cast<size_t>(n)) : std::string(argv[0]);
    gui = gui.substr(0, gui.find_last_of('/') + 1) + "mtc-worker-gui";
    std::vector<char*> args(argv, argv + argc);
    args[0] = gui.data();
    args.push_back(nullptr);
    execv(gui.c_str(), args.data());
    std::cerr << "mtc-worker rollout --gui: cannot run " << gui << ": " << std::strerror(errno)
              << " (it is built where libtracicpp is installed: Debian's sumo package)\n";
    return 1;
  }
  if (!f.Get("screenshot").empty() || f.IsSet("gui-delay") || !f.Get("screenshot-step").empty()) {
    std::cerr << "mtc-worker rollout: --screenshot, --screenshot-step and --gui-delay need --gui\n";
    return 2;
  }
#else
  (void)argc;
  (void)argv;
  if (!f.GetBool("gui") && f.Get("screenshot").empty()) {
    std::cerr << "mtc-worker-gui: runs `mtc-worker rollout --gui`; use mtc-worker otherwise\n";
    return 2;
  }
  // libtraci copies what sumo-gui prints to stdout, where the metrics JSON
  // goes: stdout is stderr for the run, the JSON goes to the saved stdout.
  std::cout.flush();
  *json_fd = fcntl(STDOUT_FILENO, F_DUPFD_CLOEXEC, 3);
  if (*json_fd < 0 || dup2(STDERR_FILENO, STDOUT_FILENO) < 0) {
    std::cerr << "mtc-worker-gui: cannot set up stdout: " << std::strerror(errno) << "\n";
    return 1;
  }
#endif
  return std::nullopt;
}

// The episode asked for: seed, horizon, penetration, method (a baseline or
// a policy file). An exit code for a bad flag.
std::optional<int> RolloutRequest(const Flags& f, mtc::worker::EvalRequest* req) {
  req->seed = static_cast<uint64_t>(f.GetInt("seed"));
  req->steps = static_cast<int>(f.GetInt("steps"));
  req->penetration = f.GetDouble("penetration");
  const std::string policy = f.Get("policy");
  req->method = (policy == "notl" || policy == "tl" || policy == "random" ||
                 policy == "full-throttle" || policy == "shielded-full-throttle")
                    ? policy
                    : "policy";
  if (req->method == "policy") req->policy_ref = policy;
  req->force_safety = f.Get("force-safety");
  if (req->penetration < 0 || req->penetration > 1) {
    std::cerr << "mtc-worker rollout: --penetration must be in [0, 1]\n";
    return 2;
  }
  return std::nullopt;
}

void AddSumoOutputs(const Flags& f, mtc::worker::EnvConfig* env_config) {
  for (const char* out : {"fcd-output", "tripinfo-output", "summary-output"}) {
    if (!f.Get(out).empty()) {
      env_config->extra_sumo_args.push_back(std::string("--") + out);
      env_config->extra_sumo_args.push_back(f.Get(out));
    }
  }
}

#ifdef MTC_SUMO_GUI
// sumo-gui's delay and, for --screenshot, a view settings file (its path in
// *settings_path, removed by the caller) that takes the snapshot. An exit
// code when it cannot be set up.
std::optional<int> AddGuiArgs(const Flags& f, const mtc::worker::ScenarioInfo& scenario,
                              const mtc::worker::EvalRequest& req,
                              mtc::worker::EnvConfig* env_config, std::string* settings_path) {
  env_config->extra_sumo_args.insert(
      env_config->extra_sumo_args.end(),
      {"--delay", std::to_string(static_cast<int64_t>(f.GetDouble("gui-delay")))});
  if (f.Get("screenshot").empty()) return std::nullopt;
  // sumo-gui takes the snapshot itself: a view settings file naming it.
  const int64_t step =
      f.Get("screenshot-step").empty() ? req.steps - 1 : f.GetInt("screenshot-step");
  if (step < 0 || step >= req.steps) {
    std::cerr << "mtc-worker rollout: --screenshot-step " << step << " is outside the episode (0.."
              << req.steps - 1 << ")\n";
    return 2;
  }
  std::error_code ec;
  std::string png;
  for (char c : std::filesystem::absolute(f.Get("screenshot"), ec).string()) {
    png += c == '&' ? "&amp;" : c == '"' ? "&quot;" : c == '<' ? "&lt;" : std::string(1, c);
  }
  const char* tmpdir = std::getenv("TMPDIR");
  std::string tmpl = std::string(tmpdir && *tmpdir ? tmpdir : "/tmp") + "/mtc-gui-XXXXXX.xml";
  const int sfd = mkstemps(tmpl.data(), 4);  // O_EXCL, mode 0600
  if (sfd < 0) {
    std::cerr << "mtc-worker rollout: " << tmpl << ": " << std::strerror(errno) << "\n";
    return 1;
  }
  *settings_path = tmpl;
  // Centred on the control zone, zoomed so that it fills about a third of the view.
  const double zoom = scenario.zone_radius_m > 0
                          ? std::clamp(45000.0 / scenario.zone_radius_m, 100.0, 2000.0)
                          : 100.0;
  std::ostringstream xml;
  xml << "<viewsettings>\n  <scheme name=\"real world\"/>\n"
      << "  <delay value=\"" << f.GetDouble("gui-delay") << "\"/>\n"
      << "  <viewport zoom=\"" << zoom << "\" x=\"" << scenario.zone_x << "\" y=\""
      << scenario.zone_y << "\"/>\n"
      << "  <snapshot file=\"" << png << "\" time=\""
      << static_cast<double>(step) * env_config->step_length_s << "\"/>\n</viewsettings>\n";
  const std::string text = xml.str();
  const int wrc = mtc::WriteAll(sfd, text.data(), text.size());
  ::close(sfd);
  if (wrc != 0) {
    std::cerr << "mtc-worker rollout: " << *settings_path << ": " << std::strerror(errno) << "\n";
    std::remove(settings_path->c_str());
    return 1;
  }
  env_config->extra_sumo_args.insert(env_config->extra_sumo_args.end(),
                                     {"--window-size", "1000,800"});
  env_config->extra_sumo_args.insert(env_config->extra_sumo_args.end(),
                                     {"--gui-settings-file", *settings_path});
  return std::nullopt;
}
#endif

// The metrics as one JSON line on stdout (mtc-worker-gui: the saved stdout).
std::optional<int> PrintMetrics(const mtc::v1::EpisodeMetrics& m, int json_fd) {
  const std::string json =
      mtc::ToJson(
          m, {.pretty = false, .proto_names = true, .all_fields = true, .int64_as_numbers = true}) +
      "\n";
#ifdef MTC_SUMO_GUI
  if (mtc::WriteAll(json_fd, json.data(), json.size()) != 0) {
    std::cerr << "mtc-worker rollout: stdout: " << std::strerror(errno) << "\n";
    return 1;
  }
  ::close(json_fd);
#else
  (void)json_fd;
  std::cout << json << std::flush;
#endif
  return std::nullopt;
}

// Phases: flags, --gui, the request and its EnvConfig, the episode, its JSON.
int Rollout(int argc, char** argv) {
  Flags f("mtc-worker rollout",
          "mtc-worker rollout --scenario DIR --policy FILE|notl|tl|random|full-throttle|"
          "shielded-full-throttle [options]",
          "Runs one evaluation episode and prints its mtc.v1.EpisodeMetrics as JSON.");
  AddRolloutFlags(&f);
  if (auto rc = f.Parse(argc, argv, 2)) return *rc;
  int json_fd = -1;
  if (auto rc = SetUpGui(f, argc, argv, &json_fd)) return *rc;
  const mtc::v1::EnvConfig env_proto = EnvProtoFromFlags(f);
  if (auto checked = mtc::worker::EnvConfigFromProto(env_proto); !checked.ok()) {
    std::cerr << "mtc-worker rollout: " << checked.status().ToString() << "\n";  // usage first
    return 2;
  }
  auto scenario = mtc::worker::LoadScenarioDir(f.Get("scenario"));
  if (!scenario.ok()) {
    std::cerr << "mtc-worker rollout: " << scenario.status().ToString() << "\n";
    return 1;
  }
  mtc::worker::EvalRequest req;
  if (auto rc = RolloutRequest(f, &req)) return *rc;
  auto setup = mtc::worker::PrepareEval(&req, env_proto, !f.GetBool("stochastic"));
  if (!setup.ok()) {
    std::cerr << "mtc-worker rollout: " << setup.status().ToString() << "\n";
    return 1;
  }
  std::unique_ptr<mtc::worker::ActionSource> actions = std::move(setup->actions);
  mtc::worker::EnvConfig env_config = setup->env;
  ApplySumoFlags(f, &env_config);
  AddSumoOutputs(f, &env_config);
  std::string settings_path;
#ifdef MTC_SUMO_GUI
  if (auto rc = AddGuiArgs(f, *scenario, req, &env_config, &settings_path)) return *rc;
#endif
  mtc::worker::LibsumoSimulator sim;
  const mtc::v1::EpisodeMetrics m =
      mtc::worker::RunEvalEpisode(&sim, env_config, *scenario, req, actions.get());
  if (auto rc = PrintMetrics(m, json_fd)) return *rc;
  if (!settings_path.empty()) std::remove(settings_path.c_str());
  if (m.failed()) {
    std::cerr << "mtc-worker rollout: episode failed: " << m.error() << "\n";
    return 1;
  }
  return 0;
}

std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop = true; }

int Train(int argc, char** argv) {
  Flags f("mtc-worker train",
          "mtc-worker train --scenario DIR [--scenario DIR ...] --transitions EP --weights-pub EP "
          "--weights-snapshot EP [options]",
          "Runs training episodes with the learner's current policy (stochastic actions) and\n"
          "streams transitions to it. Prints its counters as JSON when done.");
  f.AddList("scenario", "", "scenario directories; one drawn per episode").Required();
  f.Add("transitions", "", "learner PULL endpoint").Required();
  f.Add("weights-pub", "", "learner PUB endpoint").Required();
  f.Add("weights-snapshot", "", "learner ROUTER snapshot endpoint").Required();
  f.AddList("penetration", "1", "P_rv; several: one drawn per episode");
  f.Add("episode-steps", "1000", "steps per episode");
  f.Add("episodes", "-1", "episodes to run (-1: no limit)");
  f.Add("max-wall-s", "-1", "stop after this many seconds (-1: no limit)");
  f.Add("seed", "0", "seed (episodes, RV assignment, action sampling)");
  f.Add("worker-id", "", "worker id carried by every batch (default worker-<pid>)");
  f.Add("batch", "512", "transitions per TransitionBatch");
  f.Add("send-queue", "4", "batches queued for sending at most (the simulation waits beyond)");
  f.Add("transition-fraction", "1", "share of the RVs whose transition is sent each step");
  AddEnvFlags(&f);
  if (auto rc = f.Parse(argc, argv, 2)) return *rc;
  mtc::worker::TrainConfig c;
  for (const std::string& dir : f.GetList("scenario")) {
    auto s = mtc::worker::LoadScenarioDir(dir);
    if (!s.ok()) {
      std::cerr << "mtc-worker train: " << s.status().ToString() << "\n";
      return 1;
    }
    c.scenarios.push_back(std::move(*s));
  }
  c.transitions_endpoint = f.Get("transitions");
  c.weights_pub_endpoint = f.Get("weights-pub");
  c.weights_snapshot_endpoint = f.Get("weights-snapshot");
  if (c.scenarios.empty() || c.transitions_endpoint.empty() || c.weights_pub_endpoint.empty() ||
      c.weights_snapshot_endpoint.empty()) {
    std::cerr
        << "mtc-worker train: --scenario, --transitions, --weights-pub and --weights-snapshot "
           "are required\n";
    return 2;
  }
  c.penetrations.clear();
  for (const double v : f.GetNumbers("penetration")) {
    if (v < 0 || v > 1) {
      std::cerr << "mtc-worker train: --penetration: " << v << " is not in [0, 1]\n";
      return 2;
    }
    c.penetrations.push_back(v);
  }
  c.episode_steps = static_cast<int>(f.GetInt("episode-steps"));
  c.max_episodes = f.GetInt("episodes");
  c.max_wall_s = f.GetDouble("max-wall-s");
  c.seed = static_cast<uint64_t>(f.GetInt("seed"));
  c.worker_id =
      f.Get("worker-id").empty() ? "worker-" + std::to_string(getpid()) : f.Get("worker-id");
  c.batch_transitions = static_cast<int>(f.GetInt("batch"));
  c.send_queue_batches = static_cast<int>(f.GetInt("send-queue"));
  auto env = mtc::worker::EnvConfigFromProto(EnvProtoFromFlags(f));
  if (!env.ok()) {
    std::cerr << "mtc-worker train: " << env.status().ToString() << "\n";
    return 2;
  }
  c.env = *env;
  ApplySumoFlags(f, &c.env);
  c.env.transition_fraction = f.GetDouble("transition-fraction");
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  mtc::worker::LibsumoSimulator sim;
  mtc::worker::TrainLoop loop(&sim, c);
  const mtc::Status st = loop.Run(&g_stop);
  const mtc::worker::TrainStats s = loop.stats();
  std::cout << "{\"worker_id\":\"" << c.worker_id << "\",\"episodes\":" << s.episodes
            << ",\"failed_episodes\":" << s.failed_episodes << ",\"env_steps\":" << s.env_steps
            << ",\"transitions\":" << s.transitions << ",\"batches_sent\":" << s.batches_sent
            << ",\"batches_dropped_queue\":" << s.batches_dropped_queue
            << ",\"batches_dropped_socket\":" << s.batches_dropped_socket
            << ",\"send_stalls\":" << s.send_stalls << ",\"paced_s\":" << s.paced_s
            << ",\"weights_applied\":" << s.weights_applied
            << ",\"weights_rejected_invalid\":" << s.weights_rejected_invalid
            << ",\"weights_rejected_stale\":" << s.weights_rejected_stale
            << ",\"policy_version\":" << s.policy_version << ",\"collisions\":" << s.collisions
            << "}" << std::endl;
  if (!st.ok()) {
    std::cerr << "mtc-worker train: " << st.ToString() << "\n";
    return 1;
  }
  return 0;
}

int Usage(int rc) {
  (rc == 0 ? std::cout : std::cerr)
      << "usage: mtc-worker rollout|train|serve [options]\n\n"
         "  rollout  one evaluation episode (policy or baseline), metrics as JSON\n"
         "  train    training episodes against a learner\n"
         "  serve    pool member of mtc-server (train and eval assignments)\n"
         "Run `mtc-worker <subcommand> --help` for its options.\n";
  return rc;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) return Usage(2);
  const std::string sub = argv[1];
  if (sub == "rollout") return Rollout(argc, argv);
  if (sub == "train") return Train(argc, argv);
  if (sub == "serve") return mtc::worker::ServeMain(argc, argv);
  if (sub == "--help" || sub == "-h" || sub == "--version") {
    Flags f("mtc-worker", "mtc-worker rollout|train|serve [options]",
            "Rollout worker: one libsumo simulation per process.\n"
            "  rollout  one evaluation episode (policy or baseline), metrics as JSON\n"
            "  train    training episodes against a learner (transitions out, weights in)\n"
            "  serve    pool member of mtc-server (train and eval assignments)\n"
            "Run `mtc-worker <subcommand> --help` for its options.");
    if (auto rc = f.Parse(argc, argv, 1)) return *rc;
    return 0;
  }
  std::cerr << "mtc-worker: unknown subcommand '" << sub << "'\n";
  return Usage(2);
}
