// Worker throughput beside the plain `sumo` binary on the same scenario and
// horizon, in one run, repetitions interleaved: env steps per second at 0 %
// and 100 % RV (observation + inference + speed commands for every RV), with
// a per-step cost breakdown. Build the scenario with make_scenario.sh or use a
// catalog scenario (mtc-scenarios build).
//
// Configurations (--configs, comma-separated):
//   sumo    the plain sumo binary, same options, --end = horizon
//   w0      worker, 0 % RV, NoTL rules (lights off, no right of way)
//   w100    worker, 100 % RV, NoTL rules, the (untrained) policy drives:
//           the traffic differs from the plain run (more vehicles stay in the
//           network), so SUMO's own step is slower there
//   libsumo libsumo alone: the same simulation stepped in this process, no
//           worker code (SUMO's own cost when embedded)
//   shadow  worker, 100 % RV under the plain run's rules (signals, SUMO's
//           checks): every RV is observed, the policy acts for all of them,
//           and a speed command per RV is sent - but it is SUMO's "release"
//           (setSpeed -1), so SUMO keeps driving and the traffic is the plain
//           run's. The equal-traffic comparison.
// Ratios are taken within one repetition (same machine load), then medians.
// Timed runs are not profiled (no clock read inside a step); the per-phase
// breakdown comes from --profile-runs separate runs with EnvConfig.profile.
#include <fcntl.h>
#include <spawn.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "common/flags.h"
#include "nn/mlp.h"
#include "nn/policy.h"
#include "worker/actions.h"
#include "worker/env.h"
#include "worker/scenario.h"
#include "worker/sumo_sim.h"

extern char** environ;

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

// CPU time of this process (s): less disturbed by other load on a shared machine.
double CpuNow() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

// The clock of Env's step profile (steady wall clock, s).
double PhaseNow() { return std::chrono::duration<double>(Clock::now().time_since_epoch()).count(); }

// What a thread CPU clock read costs (s): the clock the breakdown used before.
double ThreadCpuReadCost() {
  const int n = 20000;
  timespec ts;
  const auto t0 = Clock::now();
  long sink = 0;
  for (int i = 0; i < n; ++i) {
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    sink += ts.tv_nsec;
  }
  const double s = Since(t0) / n;
  return sink == -1 ? 0 : s;
}

double ChildrenCpu() {
  rusage ru;
  getrusage(RUSAGE_CHILDREN, &ru);
  return ru.ru_utime.tv_sec + ru.ru_stime.tv_sec +
         1e-6 * (ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Figures of one run of one configuration.
struct Run {
  double wall_s = 0, cpu_s = 0;  // start + all steps
  double vehicle_steps = 0;      // sum over steps of vehicles in the network after the step
  double rv_steps = 0;
  double arrived = 0, collisions = 0;
  double inference_s = 0;
  mtc::worker::StepProfile profile;
};

// Runs the sumo binary to `steps`. With `summary_path`, SUMO also writes its
// summary there (used once, untimed, to count the plain run's vehicles).
bool RunSumoBinary(const std::string& binary, const mtc::worker::SimLaunch& launch, int steps,
                   const std::string& summary_path, Run* out) {
  std::vector<std::string> args = mtc::worker::LibsumoSimulator::CommandLine(launch);
  args[0] = binary;
  args.insert(args.end(), {"--end", std::to_string(steps * launch.step_length_s)});
  if (!summary_path.empty()) args.insert(args.end(), {"--summary-output", summary_path});
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 2, "/dev/null", O_WRONLY, 0);
  const auto t0 = Clock::now();
  const double c0 = ChildrenCpu();
  pid_t pid;
  const int rc = posix_spawn(&pid, binary.c_str(), &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  if (rc != 0) return false;
  int status = 0;
  waitpid(pid, &status, 0);
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) return false;
  out->wall_s = Since(t0);
  out->cpu_s = ChildrenCpu() - c0;
  return true;
}

// Reads attribute `name` of a summary <step .../> line (0 when absent).
double Attr(const std::string& line, const std::string& name) {
  const std::string key = " " + name + "=\"";
  const size_t p = line.find(key);
  return p == std::string::npos ? 0.0 : std::atof(line.c_str() + p + key.size());
}

// Vehicle-steps, arrivals and collisions of the plain run from SUMO's summary.
bool ReadSummary(const std::string& path, Run* out) {
  std::ifstream in(path);
  if (!in) return false;
  std::string line;
  double arrived = 0, collisions = 0;
  int n = 0;
  while (std::getline(in, line)) {
    if (line.find("<step ") == std::string::npos) continue;
    out->vehicle_steps += Attr(line, "running");
    arrived = Attr(line, "arrived");
    collisions = Attr(line, "collisions");  // cumulative
    ++n;
  }
  out->arrived = arrived;
  out->collisions = collisions;
  return n > 0;
}

// Forwards to the real simulator, except that a speed command becomes SUMO's
// release (setSpeed -1: SUMO drives again). Same libsumo call, same cost.
class ShadowSimulator final : public mtc::worker::Simulator {
 public:
  explicit ShadowSimulator(mtc::worker::Simulator* inner) : inner_(inner) {}
  mtc::Status Start(const mtc::worker::SimLaunch& l) override { return inner_->Start(l); }
  void Close() override { inner_->Close(); }
  bool loaded() const override { return inner_->loaded(); }
  mtc::Status Step(mtc::worker::StepEvents* e) override { return inner_->Step(e); }
  double time_s() const override { return inner_->time_s(); }
  mtc::Status GetVehicles(std::vector<mtc::worker::VehicleState>* out) override {
    return inner_->GetVehicles(out);
  }
  int PendingCount() override { return inner_->PendingCount(); }
  void SetReadLanes(bool on) override { inner_->SetReadLanes(on); }
  mtc::Status VehicleLane(const std::string& v, std::string* lane, double* pos) override {
    return inner_->VehicleLane(v, lane, pos);
  }
  mtc::StatusOr<std::vector<std::string>> Route(const std::string& v) override {
    return inner_->Route(v);
  }
  mtc::Status DefineVehicleType(const std::string& id) override {
    return inner_->DefineVehicleType(id);
  }
  mtc::Status SetVehicleType(const std::string& v, const std::string& t) override {
    return inner_->SetVehicleType(v, t);
  }
  mtc::Status SetSpeedMode(const std::string& v, int mode) override {
    return inner_->SetSpeedMode(v, mode);
  }
  mtc::StatusOr<double> AllowedSpeed(const std::string& v) override {
    return inner_->AllowedSpeed(v);
  }
  mtc::Status SetSpeed(const std::string& v, double) override { return inner_->SetSpeed(v, -1); }
  mtc::Status HoldLightsGreen() override { return inner_->HoldLightsGreen(); }

 private:
  mtc::worker::Simulator* inner_;
};

// The rule set and observation the policy was trained with (a policy file
// records them; a random-init actor takes the defaults: mtc, the paper's 60).
mtc::worker::EnvConfig g_env;

Run RunWorker(mtc::worker::Simulator* sim, const mtc::worker::ScenarioInfo& scenario,
              double penetration, mtc::worker::TrafficRules rules, uint64_t seed, int steps,
              mtc::worker::ActionSource* actions, bool profile) {
  mtc::worker::EnvConfig config = g_env;
  config.profile = profile;
  mtc::worker::Env env(sim, config);
  mtc::worker::EpisodeSpec spec;
  spec.penetration = penetration;
  spec.seed = seed;
  spec.max_steps = steps;
  spec.rules = rules;
  Run r;
  const auto t0 = Clock::now();
  const double c0 = CpuNow();
  mtc::Status st = env.Reset(scenario, spec);
  MTC_CHECK(st.ok(), st.ToString());
  Eigen::MatrixXf act;
  while (!env.episode_over()) {
    const double ti = profile ? PhaseNow() : 0.0;
    if (env.rv_count() > 0) {
      actions->Act(env.observations(), &act);
    } else {
      act.resize(1, 0);
    }
    if (profile) r.inference_s += PhaseNow() - ti;
    st = env.Step(act, nullptr);
    MTC_CHECK(st.ok(), st.ToString());
    r.rv_steps += env.rv_count();
    r.vehicle_steps += env.vehicles_in_network();
  }
  r.wall_s = Since(t0);
  r.cpu_s = CpuNow() - c0;
  r.profile = env.profile();
  r.arrived = static_cast<double>(env.sums().arrived);
  r.collisions = static_cast<double>(env.sums().collisions);
  env.Close();
  return r;
}

// The plain run's simulation through libsumo, nothing else per step.
Run RunLibsumo(mtc::worker::Simulator* sim, const mtc::worker::SimLaunch& launch, int steps,
               bool profile) {
  Run r;
  const auto t0 = Clock::now();
  const double c0 = CpuNow();
  mtc::Status st = sim->Start(launch);
  MTC_CHECK(st.ok(), st.ToString());
  mtc::worker::StepEvents events;
  for (int i = 0; i < steps; ++i) {
    const double ts = profile ? PhaseNow() : 0.0;
    st = sim->Step(&events);
    MTC_CHECK(st.ok(), st.ToString());
    if (profile) r.profile.sim_step_s += PhaseNow() - ts;
  }
  r.wall_s = Since(t0);
  r.cpu_s = CpuNow() - c0;
  sim->Close();
  return r;
}

std::vector<std::string> Split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream in(s);
  std::string item;
  while (std::getline(in, item, ',')) {
    if (!item.empty()) out.push_back(item);
  }
  return out;
}

// What the command line asks for, and the actor every worker configuration
// runs.
struct Bench {
  mtc::worker::ScenarioInfo scenario;
  int steps = 0, runs = 0, profile_runs = 0;
  uint64_t seed = 0;
  std::vector<std::string> configs;
  std::string sumo;  // the plain sumo binary
  std::string actor_desc;
  std::shared_ptr<const mtc::nn::Policy> policy;

  bool has(const std::string& c) const {
    return std::find(configs.begin(), configs.end(), c) != configs.end();
  }
};

void AddFlags(mtc::Flags* f) {
  f->Add("scenario", "", "scenario directory (catalog scenario or make_scenario.sh output)");
  f->Add("steps", "3000", "horizon (steps)");
  f->Add("runs", "5", "repetitions of every configuration (medians reported)");
  f->Add("seed", "1", "seed");
  f->Add("profile-runs", "3",
         "extra profiled runs of every configuration for the per-phase breakdown (medians)");
  f->Add("sumo", MTC_SUMO_BINARY, "plain sumo binary");
  f->Add("configs", "sumo,libsumo,w0,w100,shadow",
         "configurations to run (sumo,libsumo,w0,w100,shadow)");
  f->Add("hidden", "256", "hidden layer width of the (random-init) actor, two layers (paper: 256)");
  f->Add("policy", "", "policy file to use instead of a random-init actor");
  f->Add("save-policy", "", "write the actor used to this policy file (for mtc-worker rollout)");
  f->Add("safety", "",
         "safety layer of the RVs: off or shield (default: off, or what --policy records)")
      .Choices({"off", "shield"});
}

// The actor's weights: --policy (whose rules, observation and safety set
// g_env) or a random-init actor; --save-policy writes them. An exit code on
// failure.
std::optional<int> LoadActor(const mtc::Flags& f, uint64_t seed, mtc::v1::PolicyWeights* weights,
                             std::string* actor_desc) {
  if (!f.Get("policy").empty()) {
    auto w = mtc::nn::LoadPolicyFile(f.Get("policy"));
    if (!w.ok()) {
      std::cerr << w.status().ToString() << "\n";
      return 1;
    }
    *weights = *w;
    *actor_desc = f.Get("policy");
    if (!weights->rules().empty()) {
      auto rules = mtc::worker::ParseRuleSet(weights->rules(), "policy rules");
      if (!rules.ok()) {
        std::cerr << rules.status().ToString() << "\n";
        return 1;
      }
      mtc::worker::ApplyRuleSet(*rules, &g_env);
    }
    if (!weights->observation().empty()) {
      auto obs = mtc::worker::ParseObservation(weights->observation(), "policy observation");
      if (!obs.ok()) {
        std::cerr << obs.status().ToString() << "\n";
        return 1;
      }
      g_env.observation_kind = *obs;
    }
    if (weights->safety() == "shield") g_env.safety = mtc::worker::SafetyMode::kShield;
    *actor_desc += " (rules " + std::string(mtc::worker::RuleSetName(g_env.rules)) +
                   ", observation " + mtc::worker::ObservationName(g_env.observation_kind) + ")";
  } else {
    const int h = static_cast<int>(f.GetInt("hidden"));
    mtc::nn::Mlp actor({60, h, h, 2});
    std::mt19937_64 rng(seed);
    actor.InitUniform(&rng);
    *weights = mtc::nn::ToPolicyWeights(actor, 1, 10.0f, 60, 1);
    *actor_desc = "random-init 60-" + std::to_string(h) + "-" + std::to_string(h) + "-2";
  }
  if (!f.Get("save-policy").empty()) {
    const mtc::Status st = mtc::nn::SavePolicyFile(f.Get("save-policy"), *weights);
    if (!st.ok()) {
      std::cerr << st.ToString() << "\n";
      return 1;
    }
  }
  return std::nullopt;
}

// Setup: flags, scenario, configurations, actor. An exit code on failure.
std::optional<int> Setup(int argc, char** argv, Bench* b) {
  mtc::Flags f("bench_worker", "bench_worker --scenario DIR [--steps 3000] [--runs 5]",
               "Env steps/s of the worker at 0 % and 100 % RV beside the plain sumo binary.");
  AddFlags(&f);
  if (auto rc = f.Parse(argc, argv)) return *rc;
  auto scenario = mtc::worker::LoadScenarioDir(f.Get("scenario"));
  if (!scenario.ok()) {
    std::cerr << scenario.status().ToString() << "\n";
    return 1;
  }
  b->scenario = *scenario;
  if (f.Get("safety") == "shield") g_env.safety = mtc::worker::SafetyMode::kShield;
  b->steps = static_cast<int>(f.GetInt("steps"));
  b->runs = static_cast<int>(f.GetInt("runs"));
  b->seed = static_cast<uint64_t>(f.GetInt("seed"));
  b->profile_runs = static_cast<int>(f.GetInt("profile-runs"));
  b->configs = Split(f.Get("configs"));
  b->sumo = f.Get("sumo");
  for (const auto& c : b->configs) {
    if (c != "sumo" && c != "libsumo" && c != "w0" && c != "w100" && c != "shadow") {
      std::cerr << "--configs: unknown configuration '" << c << "'\n";
      return 2;
    }
  }
  mtc::v1::PolicyWeights weights;
  if (auto rc = LoadActor(f, b->seed, &weights, &b->actor_desc)) return rc;
  if (weights.obs_dim() != 0 &&
      weights.obs_dim() != static_cast<uint32_t>(mtc::worker::ObservationDim(g_env.observation_kind))) {
    std::cerr << b->actor_desc << ": the policy reads " << weights.obs_dim()
              << " floats, observation '" << mtc::worker::ObservationName(g_env.observation_kind)
              << "' has " << mtc::worker::ObservationDim(g_env.observation_kind) << "\n";
    return 1;
  }
  auto policy = mtc::nn::Policy::FromWeights(weights);
  if (!policy.ok()) {
    std::cerr << policy.status().ToString() << "\n";
    return 1;
  }
  b->policy = std::make_shared<const mtc::nn::Policy>(std::move(*policy));
  return std::nullopt;
}

// Runs: every configuration, timed and profiled, on one simulator.
class Runner {
 public:
  explicit Runner(const Bench& b) : b_(b), shadow_sim_(&sim_) {
    launch_.net_path = b.scenario.net_path;
    launch_.route_path = b.scenario.route_path;
    launch_.seed = b.seed;
  }

  // The plain run's traffic (vehicles in the network per step), untimed.
  bool PlainTraffic() {
    if (!b_.has("sumo")) return true;
    char tmpl[] = "/tmp/bench_worker_summary_XXXXXX";
    const int fd = mkstemp(tmpl);
    if (fd < 0) {
      std::cerr << "cannot create a temporary summary file\n";
      return false;
    }
    close(fd);
    Run ignored;
    const bool ok = RunSumoBinary(b_.sumo, launch_, b_.steps, tmpl, &ignored) &&
                    ReadSummary(tmpl, &plain_traffic);
    std::remove(tmpl);
    if (!ok) {
      std::cerr << "sumo binary failed (summary run): " << b_.sumo << "\n";
      return false;
    }
    return true;
  }

  // Timed runs (no profiling), repetitions interleaved.
  bool Timed() {
    for (int rep = 0; rep < b_.runs; ++rep) {
      std::string line = "run " + std::to_string(rep + 1) + ":";
      for (const std::string& c : b_.configs) {
        Run r;
        if (!RunConfig(c, /*profile=*/false, &r)) return false;
        all[c].push_back(r);
        char buf[96];
        std::snprintf(buf, sizeof(buf), " %s %.0f steps/s", c.c_str(), b_.steps / r.wall_s);
        line += buf;
      }
      std::fprintf(stderr, "%s\n", line.c_str());
    }
    return true;
  }

  // Profiled runs, for the breakdown only.
  bool Profiled() {
    for (int rep = 0; rep < b_.profile_runs; ++rep) {
      for (const std::string& c : b_.configs) {
        if (c == "sumo") continue;
        Run r;
        if (!RunConfig(c, /*profile=*/true, &r)) return false;
        prof[c].push_back(r);
      }
    }
    return true;
  }

  Run plain_traffic;
  std::map<std::string, std::vector<Run>> all, prof;  // timed, profiled runs by config

 private:
  // One run of configuration c; `profile`: with the per-phase breakdown
  // (clock reads in every step: slower, so timed runs go without it).
  bool RunConfig(const std::string& c, bool profile, Run* r) {
    if (c == "sumo") {
      if (!RunSumoBinary(b_.sumo, launch_, b_.steps, "", r)) {
        std::cerr << "sumo binary failed: " << b_.sumo << "\n";
        return false;
      }
    } else if (c == "libsumo") {
      *r = RunLibsumo(&sim_, launch_, b_.steps, profile);
    } else {
      mtc::worker::PolicyActions actions(b_.policy, /*deterministic=*/false, b_.seed);
      if (c == "w0") {
        *r = RunWorker(&sim_, b_.scenario, 0.0, mtc::worker::TrafficRules::kNoRightOfWay, b_.seed,
                       b_.steps, &actions, profile);
      } else if (c == "w100") {
        *r = RunWorker(&sim_, b_.scenario, 1.0, mtc::worker::TrafficRules::kNoRightOfWay, b_.seed,
                       b_.steps, &actions, profile);
      } else {
        *r = RunWorker(&shadow_sim_, b_.scenario, 1.0, mtc::worker::TrafficRules::kSignals, b_.seed,
                       b_.steps, &actions, profile);
      }
    }
    if (c == "sumo" || c == "libsumo") {
      r->vehicle_steps = plain_traffic.vehicle_steps;
      r->arrived = plain_traffic.arrived;
      r->collisions = plain_traffic.collisions;
    }
    return true;
  }

  const Bench& b_;
  mtc::worker::SimLaunch launch_;
  mtc::worker::LibsumoSimulator sim_;
  ShadowSimulator shadow_sim_;
};

// What a profiling clock read costs here (us).
double ClockReadUs() {
  const int n = 20000;
  const auto t0 = Clock::now();
  double sink = 0;
  for (int i = 0; i < n; ++i) sink += PhaseNow();
  const double us = 1e6 * Since(t0) / n;
  if (sink < 0) std::printf("%g", sink);
  return us;
}

double Wall(const Run& r) { return r.wall_s; }
double Cpu(const Run& r) { return r.cpu_s; }
double WallPerVeh(const Run& r) { return r.wall_s / std::max(1.0, r.vehicle_steps); }
double CpuPerVeh(const Run& r) { return r.cpu_s / std::max(1.0, r.vehicle_steps); }

// Report: medians over runs of per-run figures; ratios to sumo within each run.
class Report {
 public:
  Report(const Bench& b, Runner& runs, double clock_read_us, double cpu_clock_read_us)
      : b_(b),
        all_(runs.all),
        prof_(runs.prof),
        plain_(runs.plain_traffic),
        us_(1e6 / b.steps),
        clock_read_us_(clock_read_us),
        cpu_clock_read_us_(cpu_clock_read_us) {}

  void Print() {
    Table();
    Breakdown();
    Checks();
    Json();
  }

 private:
  template <typename Get>
  double Med(const std::string& c, Get get) {
    std::vector<double> x;
    for (const Run& r : all_[c]) x.push_back(get(r));
    return Median(x);
  }
  template <typename Get>
  double Ratio(const std::string& c, Get get) {
    if (!b_.has("sumo")) return 0.0;
    std::vector<double> x;
    for (size_t i = 0; i < all_[c].size(); ++i) x.push_back(get(all_["sumo"][i]) / get(all_[c][i]));
    return Median(x);
  }
  template <typename Get>
  double Pmed(const std::string& c, Get get) {
    std::vector<double> x;
    for (const Run& r : prof_[c]) x.push_back(get(r));
    return Median(x);
  }

  void Table() {
    const int steps = b_.steps;
    std::printf(
        "scenario %s, %d steps, %d runs (medians), actor %s, stochastic actions, safety %s\n",
        b_.scenario.scenario.id().c_str(), steps, b_.runs, b_.actor_desc.c_str(),
        mtc::worker::SafetyName(g_env.safety));
    std::printf(
        "x sumo = (sumo time) / (worker time) within a run, median over runs; per veh-step: both "
        "times divided by their own vehicle-steps\n");
    std::printf("%-8s %9s %9s %9s %8s %8s %8s %8s | %7s %6s %5s %5s\n", "config", "steps/s",
                "us/step", "CPUus/st", "x sumo", "x CPU", "x/veh", "xCPU/veh", "veh", "RVs", "arr",
                "coll");
    for (const std::string& c : b_.configs) {
      std::printf("%-8s %9.0f %9.1f %9.1f %8.2f %8.2f %8.2f %8.2f | %7.1f %6.1f %5.0f %5.0f\n",
                  c.c_str(), steps / Med(c, Wall), us_ * Med(c, Wall), us_ * Med(c, Cpu),
                  Ratio(c, Wall), Ratio(c, Cpu), Ratio(c, WallPerVeh), Ratio(c, CpuPerVeh),
                  Med(c, [](const Run& r) { return r.vehicle_steps; }) / steps,
                  Med(c, [](const Run& r) { return r.rv_steps; }) / steps,
                  Med(c, [](const Run& r) { return r.arrived; }),
                  Med(c, [](const Run& r) { return r.collisions; }));
    }
  }

  void Breakdown() {
    std::printf(
        "\nper step (us, wall), medians of %d separate profiled run(s) per config (10 steady-clock "
        "reads per worker step at %.3f us each; a thread CPU clock read would cost %.2f us here)\n",
        b_.profile_runs, clock_read_us_, cpu_clock_read_us_);
    std::printf("%-20s %8s %8s %8s %8s %8s %8s %8s | %9s %9s\n", "config", "sumo", "fetch", "neigh",
                "infer", "cmds", "(shield)", "other", "sumo/veh", "total");
    for (const std::string& c : b_.configs) {
      if (c == "sumo" || b_.profile_runs <= 0) continue;
      auto p = [&](auto get) { return us_ * Pmed(c, get); };
      const double sumo_step = p([](const Run& r) { return r.profile.sim_step_s; });
      const double veh = Pmed(c, [](const Run& r) { return r.vehicle_steps; }) / b_.steps;
      std::printf("%-20s %8.1f %8.1f %8.1f %8.1f %8.1f %8.1f %8.1f | %9.2f %9.1f\n", c.c_str(),
                  sumo_step, p([](const Run& r) { return r.profile.fetch_s; }),
                  p([](const Run& r) { return r.profile.observe_s; }),
                  p([](const Run& r) { return r.inference_s; }),
                  p([](const Run& r) { return r.profile.commands_s; }),
                  p([](const Run& r) { return r.profile.shield_s; }),
                  p([](const Run& r) { return r.profile.bookkeeping_s + r.profile.transitions_s; }),
                  sumo_step / std::max(1.0, veh), p([](const Run& r) { return r.wall_s; }));
    }
  }

  // The sumo binary's line, the equal-traffic check and the target line.
  void Checks() {
    if (b_.has("sumo")) {
      std::printf("%-20s %8.1f (whole process incl. start; sumo/veh %.2f)\n", "sumo binary",
                  us_ * Med("sumo", Cpu),
                  us_ * Med("sumo", Cpu) / std::max(1.0, plain_.vehicle_steps / b_.steps));
    }
    if (b_.has("sumo") && b_.has("shadow")) {
      const double dv = std::abs(plain_.vehicle_steps - Median([&] {
                                   std::vector<double> v;
                                   for (const Run& r : all_["shadow"]) v.push_back(r.vehicle_steps);
                                   return v;
                                 }()));
      std::printf(
          "\nequal traffic check: shadow vehicle-steps differ from the plain run's by %.0f "
          "(%.2f %%)\n",
          dv, 100.0 * dv / std::max(1.0, plain_.vehicle_steps));
    }
    if (b_.has("sumo")) {
      std::printf("target (100 %% RV >= 0.70 x sumo):");
      if (b_.has("shadow"))
        std::printf(" equal traffic (shadow) %.2f wall, %.2f CPU;", Ratio("shadow", Wall),
                    Ratio("shadow", Cpu));
      if (b_.has("w100"))
        std::printf(
            " policy drives (w100) %.2f wall, %.2f CPU, per vehicle-step %.2f wall, %.2f CPU",
            Ratio("w100", Wall), Ratio("w100", Cpu), Ratio("w100", WallPerVeh),
            Ratio("w100", CpuPerVeh));
      std::printf("\n");
    }
  }

  // One JSON line for scripts.
  void Json() {
    const int steps = b_.steps;
    std::printf("{\"scenario\":\"%s\",\"steps\":%d,\"runs\":%d", b_.scenario.scenario.id().c_str(),
                steps, b_.runs);
    for (const std::string& c : b_.configs) {
      std::printf(",\"%s\":{\"steps_per_s\":%.1f,\"cpu_us_per_step\":%.1f,\"vehicles\":%.2f",
                  c.c_str(), steps / Med(c, Wall), us_ * Med(c, Cpu),
                  Med(c, [](const Run& r) { return r.vehicle_steps; }) / steps);
      if (b_.has("sumo") && c != "sumo") {
        std::printf(",\"ratio\":%.3f,\"cpu_ratio\":%.3f,\"ratio_per_vehicle\":%.3f", Ratio(c, Wall),
                    Ratio(c, Cpu), Ratio(c, WallPerVeh));
      }
      if (c != "sumo" && b_.profile_runs > 0) {
        auto p = [&](auto get) { return us_ * Pmed(c, get); };
        std::printf(
            ",\"us_per_step\":{\"sumo_step\":%.1f,\"fetch\":%.1f,\"neighbours\":%.1f,"
            "\"inference\":%.1f,\"commands\":%.1f}",
            p([](const Run& r) { return r.profile.sim_step_s; }),
            p([](const Run& r) { return r.profile.fetch_s; }),
            p([](const Run& r) { return r.profile.observe_s; }),
            p([](const Run& r) { return r.inference_s; }),
            p([](const Run& r) { return r.profile.commands_s; }));
      }
      std::printf("}");
    }
    std::printf("}\n");
  }

  const Bench& b_;
  std::map<std::string, std::vector<Run>>& all_;
  std::map<std::string, std::vector<Run>>& prof_;
  const Run& plain_;
  const double us_;
  const double clock_read_us_, cpu_clock_read_us_;
};

}  // namespace

// Phases: Setup, the runs (Runner: plain traffic, timed, profiled), the
// clock costs, the Report.
int main(int argc, char** argv) {
  Bench bench;
  if (auto rc = Setup(argc, argv, &bench)) return *rc;
  Runner runs(bench);
  if (!runs.PlainTraffic()) return 1;
  if (!runs.Timed()) return 1;
  if (!runs.Profiled()) return 1;
  // What a profiling clock read costs here, and what the thread CPU clock
  // (a system call on some VMs) would cost instead.
  const double clock_read_us = ClockReadUs();
  const double cpu_clock_read_us = 1e6 * ThreadCpuReadCost();
  Report(bench, runs, clock_read_us, cpu_clock_read_us).Print();
  return 0;
}
