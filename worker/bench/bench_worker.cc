// Worker throughput beside the plain `sumo` binary on the same scenario and
// horizon: env steps per second at 0 % and 100 % RV (observation + inference +
// speed commands for every RV), with a per-step cost breakdown. Prints a
// table and one JSON line. Build the scenario with make_scenario.sh.
#include <fcntl.h>
#include <spawn.h>
#include <sys/resource.h>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <iostream>
#include <memory>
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

// CPU time of this process (s): robust to other load on a shared machine.
double CpuNow() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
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

// Runs the sumo binary to `steps` and returns its wall time (s), or -1;
// *cpu_s gets its CPU time.
double RunSumoBinary(const std::string& binary, const mtc::worker::SimLaunch& launch, int steps,
                     double* cpu_s) {
  std::vector<std::string> args = mtc::worker::LibsumoSimulator::CommandLine(launch);
  args[0] = binary;
  args.insert(args.end(), {"--end", std::to_string(steps * launch.step_length_s)});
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
  if (posix_spawn(&pid, binary.c_str(), &fa, nullptr, argv.data(), environ) != 0) return -1;
  int status = 0;
  waitpid(pid, &status, 0);
  posix_spawn_file_actions_destroy(&fa);
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) return -1;
  *cpu_s = ChildrenCpu() - c0;
  return Since(t0);
}

struct WorkerRun {
  double wall_s = 0;  // Reset + all steps
  double cpu_s = 0;
  double inference_s = 0;
  double mean_rvs = 0, mean_vehicles = 0;
  double collisions = 0, arrived = 0;
  mtc::worker::StepProfile profile;
};

WorkerRun RunWorker(mtc::worker::Simulator* sim, const mtc::worker::ScenarioInfo& scenario,
                    double penetration, uint64_t seed, int steps,
                    mtc::worker::ActionSource* actions, bool cruise) {
  mtc::worker::Env env(sim, mtc::worker::EnvConfig());
  mtc::worker::EpisodeSpec spec;
  spec.penetration = penetration;
  spec.seed = seed;
  spec.max_steps = steps;
  // Cruise runs under the plain run's rules (signals, SUMO's checks) so that
  // the traffic - and with it SUMO's own step cost - matches the plain run.
  if (cruise) spec.rules = mtc::worker::TrafficRules::kSignals;
  WorkerRun r;
  const auto t0 = Clock::now();
  const double c0 = CpuNow();
  mtc::Status st = env.Reset(scenario, spec);
  MTC_CHECK(st.ok(), st.ToString());
  Eigen::MatrixXf act;
  double rv_sum = 0, veh_sum = 0;
  while (!env.episode_over()) {
    const auto ti = Clock::now();
    if (env.rv_count() > 0) {
      actions->Act(env.observations(), &act);
    } else {
      act.resize(1, 0);
    }
    r.inference_s += Since(ti);
    // Cruise: the policy still runs (and is timed) but every RV is commanded
    // to accelerate fully; SUMO's safe-speed and right-of-way checks cap it.
    if (cruise) act.setConstant(10.0f);
    st = env.Step(act, nullptr);
    MTC_CHECK(st.ok(), st.ToString());
    rv_sum += env.rv_count();
    veh_sum += env.vehicles_in_network();
  }
  r.wall_s = Since(t0);
  r.cpu_s = CpuNow() - c0;
  r.profile = env.profile();
  r.mean_rvs = rv_sum / steps;
  r.mean_vehicles = veh_sum / steps;
  r.collisions = static_cast<double>(env.sums().collisions);
  r.arrived = static_cast<double>(env.sums().arrived);
  env.Close();
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  mtc::Flags f("bench_worker", "bench_worker --scenario DIR [--steps 3000] [--runs 5]",
               "Env steps/s of the worker at 0 % and 100 % RV beside the plain sumo binary.");
  f.Add("scenario", "", "scenario directory (see worker/bench/make_scenario.sh)");
  f.Add("steps", "3000", "horizon (steps)");
  f.Add("runs", "5", "runs per configuration (medians reported)");
  f.Add("seed", "1", "seed");
  f.Add("sumo", MTC_SUMO_BINARY, "plain sumo binary");
  f.Add("hidden", "256", "hidden layer width of the (random-init) actor, two layers (paper: 256)");
  f.Add("policy", "", "policy file to use instead of a random-init actor");
  if (auto rc = f.Parse(argc, argv)) return *rc;
  auto scenario = mtc::worker::LoadScenarioDir(f.Get("scenario"));
  if (!scenario.ok()) {
    std::cerr << scenario.status().ToString() << "\n";
    return 1;
  }
  const int steps = static_cast<int>(f.GetInt("steps"));
  const int runs = static_cast<int>(f.GetInt("runs"));
  const uint64_t seed = static_cast<uint64_t>(f.GetInt("seed"));

  mtc::v1::PolicyWeights weights;
  if (!f.Get("policy").empty()) {
    auto w = mtc::nn::LoadPolicyFile(f.Get("policy"));
    if (!w.ok()) {
      std::cerr << w.status().ToString() << "\n";
      return 1;
    }
    weights = *w;
  } else {
    const int h = static_cast<int>(f.GetInt("hidden"));
    mtc::nn::Mlp actor({60, h, h, 2});
    std::mt19937_64 rng(seed);
    actor.InitUniform(&rng);
    weights = mtc::nn::ToPolicyWeights(actor, 1, 10.0f, 60, 1);
  }
  auto policy = mtc::nn::Policy::FromWeights(weights);
  if (!policy.ok()) {
    std::cerr << policy.status().ToString() << "\n";
    return 1;
  }
  auto shared = std::make_shared<const mtc::nn::Policy>(std::move(*policy));

  mtc::worker::SimLaunch launch;
  launch.net_path = scenario->net_path;
  launch.route_path = scenario->route_path;
  launch.seed = seed;
  mtc::worker::LibsumoSimulator sim;
  std::vector<double> sumo_sps, w0_sps, w100_sps, wc_sps;
  std::vector<double> r0, r100, rc, cpu_r0, cpu_r100, cpu_rc;  // per-run ratios to sumo
  std::vector<WorkerRun> w0_runs, w100_runs, wc_runs;
  for (int r = 0; r < runs; ++r) {
    double sumo_cpu = 0;
    const double ts = RunSumoBinary(f.Get("sumo"), launch, steps, &sumo_cpu);
    if (ts <= 0) {
      std::cerr << "sumo binary failed: " << f.Get("sumo") << "\n";
      return 1;
    }
    sumo_sps.push_back(steps / ts);
    mtc::worker::PolicyActions a0(shared, false, seed), a100(shared, false, seed),
        ac(shared, false, seed);
    w0_runs.push_back(RunWorker(&sim, *scenario, 0.0, seed, steps, &a0, false));
    w0_sps.push_back(steps / w0_runs.back().wall_s);
    w100_runs.push_back(RunWorker(&sim, *scenario, 1.0, seed, steps, &a100, false));
    w100_sps.push_back(steps / w100_runs.back().wall_s);
    wc_runs.push_back(RunWorker(&sim, *scenario, 1.0, seed, steps, &ac, true));
    wc_sps.push_back(steps / wc_runs.back().wall_s);
    r0.push_back(w0_sps.back() / sumo_sps.back());
    r100.push_back(w100_sps.back() / sumo_sps.back());
    rc.push_back(wc_sps.back() / sumo_sps.back());
    cpu_r0.push_back(sumo_cpu / w0_runs.back().cpu_s);
    cpu_r100.push_back(sumo_cpu / w100_runs.back().cpu_s);
    cpu_rc.push_back(sumo_cpu / wc_runs.back().cpu_s);
    std::fprintf(stderr,
                 "run %d: steps/s sumo %.0f, worker 0%% %.0f, 100%% %.0f, 100%% cruise %.0f; "
                 "CPU ratios %.2f %.2f %.2f\n",
                 r + 1, sumo_sps.back(), w0_sps.back(), w100_sps.back(), wc_sps.back(),
                 cpu_r0.back(), cpu_r100.back(), cpu_rc.back());
  }
  auto breakdown = [&](const std::vector<WorkerRun>& v) {
    // Per-step microseconds, medians over runs.
    auto med = [&](auto get) {
      std::vector<double> x;
      for (const auto& w : v) x.push_back(1e6 * get(w) / steps);
      return Median(x);
    };
    std::vector<double> out = {
        med([](const WorkerRun& w) { return w.profile.sim_step_s; }),
        med([](const WorkerRun& w) { return w.profile.fetch_s; }),
        med([](const WorkerRun& w) { return w.profile.observe_s; }),
        med([](const WorkerRun& w) { return w.inference_s; }),
        med([](const WorkerRun& w) { return w.profile.commands_s; }),
        med([](const WorkerRun& w) { return w.profile.bookkeeping_s + w.profile.transitions_s; })};
    std::vector<double> rvs, veh;
    for (const auto& w : v) {
      rvs.push_back(w.mean_rvs);
      veh.push_back(w.mean_vehicles);
    }
    out.push_back(Median(rvs));
    out.push_back(Median(veh));
    std::vector<double> col, arr;
    for (const auto& w : v) {
      col.push_back(w.collisions);
      arr.push_back(w.arrived);
    }
    out.push_back(Median(col));
    out.push_back(Median(arr));
    return out;
  };
  const auto b0 = breakdown(w0_runs), b100 = breakdown(w100_runs), bc = breakdown(wc_runs);
  const double ms = Median(sumo_sps), m0 = Median(w0_sps), m100 = Median(w100_sps);
  const double mc = Median(wc_sps);
  std::printf("scenario %s, %d steps, %d runs (medians), actor 60-%s-%s-2\n",
              scenario->scenario.id().c_str(), steps, runs, f.Get("hidden").c_str(),
              f.Get("hidden").c_str());
  // x sumo: median over runs of the ratio within a run (wall time, and CPU
  // time, which other load on a shared machine disturbs less).
  std::printf("%-22s %10s %10s %10s\n", "configuration", "steps/s", "x sumo", "x sumo CPU");
  std::printf("%-22s %10.0f %10.2f %10.2f\n", "sumo binary", ms, 1.0, 1.0);
  std::printf("%-22s %10.0f %10.2f %10.2f\n", "worker 0% RV", m0, Median(r0), Median(cpu_r0));
  std::printf("%-22s %10.0f %10.2f %10.2f   (target >= 0.70)\n", "worker 100% RV", m100,
              Median(r100), Median(cpu_r100));
  std::printf("%-22s %10.0f %10.2f %10.2f   (target >= 0.70)\n", "worker 100% RV cruise", mc,
              Median(rc), Median(cpu_rc));
  std::printf("per step (us)          %8s %8s %8s %8s %8s %8s | %6s %6s %6s %6s\n", "sumo", "fetch",
              "neigh", "infer", "cmds", "other", "RVs", "veh", "coll", "arr");
  for (auto [name, b] : {std::pair{"worker 0% RV", b0}, std::pair{"worker 100% RV", b100},
                         std::pair{"worker 100% RV cruise", bc}}) {
    std::printf("%-22s %8.1f %8.1f %8.1f %8.1f %8.1f %8.1f | %6.1f %6.1f %6.0f %6.0f\n", name, b[0],
                b[1], b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9]);
    const double own = b[1] + b[2] + b[3] + b[4] + b[5];
    std::printf("%-22s worker's own cost %.1f us/step; SUMO step share %.2f\n", "", own,
                b[0] / (b[0] + own));
  }
  std::printf(
      "{\"scenario\":\"%s\",\"steps\":%d,\"runs\":%d,\"sumo_steps_per_s\":%.1f,"
      "\"worker0_steps_per_s\":%.1f,\"worker100_steps_per_s\":%.1f,\"ratio100\":%.3f,"
      "\"worker100_cruise_steps_per_s\":%.1f,\"ratio100_cruise\":%.3f,"
      "\"cpu_ratio0\":%.3f,\"cpu_ratio100\":%.3f,\"cpu_ratio100_cruise\":%.3f,"
      "\"us_per_step_100\":{\"sumo_step\":%.1f,\"fetch\":%.1f,\"neighbours\":%.1f,\"inference\":%."
      "1f,"
      "\"commands\":%.1f,\"other\":%.1f},\"mean_rvs_100\":%.1f}\n",
      scenario->scenario.id().c_str(), steps, runs, ms, m0, m100, Median(r100), mc, Median(rc),
      Median(cpu_r0), Median(cpu_r100), Median(cpu_rc), b100[0], b100[1], b100[2], b100[3], b100[4],
      b100[5], b100[6]);
  return 0;
}
