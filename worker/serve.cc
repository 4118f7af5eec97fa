#include "worker/serve.h"

#include <spdlog/spdlog.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <filesystem>
#include <iostream>
#include <memory>
#include <thread>

#include "common/flags.h"
#include "cluster/member_agent.h"
#include "cluster/transfer.h"
#include "nn/policy.h"
#include "worker/actions.h"
#include "worker/rollout.h"
#include "worker/scenario.h"
#include "worker/sumo_sim.h"
#include "worker/train_loop.h"

namespace mtc::worker {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop = true; }

// A scenario dir of an assignment: as given, or relative to the catalog.
std::string ResolveDir(const std::string& dir, const std::string& catalog_dir) {
  std::error_code ec;
  if (fs::path(dir).is_relative() && !catalog_dir.empty() &&
      fs::is_directory(fs::path(catalog_dir) / dir, ec)) {
    return (fs::path(catalog_dir) / dir).string();
  }
  return dir;
}

mtc::v1::WorkerProgress Progress(const cluster::WorkContext& ctx, const std::string& job,
                                 const TrainStats& s) {
  mtc::v1::WorkerProgress p;
  p.set_member_id(ctx.member_id());
  p.set_job_id(job);
  p.set_assignment_id(ctx.assignment_id());
  p.set_transitions(s.transitions);
  p.set_env_steps(s.env_steps);
  p.set_episodes(s.episodes);
  p.set_last_episode_return(s.last_episode_return);
  p.set_collisions(s.last_episode_collisions);
  if (s.episodes > 0) *p.mutable_last_episode() = s.last_episode;
  return p;
}

Status RunTrain(Simulator* sim, const mtc::v1::Assignment& a, cluster::WorkContext& ctx,
                const transport::SocketSecurity& security, cluster::ContentCache& cache) {
  const auto& work = a.train();
  const auto& spec = work.spec();
  TrainConfig c;
  // The scenarios by hash, into the cache (pinned while the assignment runs);
  // an assignment without refs (an older server) names server-local dirs.
  std::vector<cluster::ContentCache::Pin> pins;
  const auto fetch = cluster::ServerFetcher(ctx, a.job_id());
  const auto t0 = std::chrono::steady_clock::now();
  const auto before = cache.stats();
  for (const auto& ref : work.scenarios()) {
    if (ctx.cancelled()) return Status::Ok();
    auto pin = cache.Ensure(ref, fetch);
    if (!pin.ok()) return Status(pin.status().code(), "scenario " + ref.id() + ": " + pin.status().message());
    auto s = LoadScenarioDir(pin->dir());
    if (!s.ok()) return s.status();
    c.scenarios.push_back(std::move(*s));
    pins.push_back(std::move(pin).value());
  }
  if (work.scenarios().empty()) {
    for (const std::string& dir : work.scenario_dirs()) {
      auto s = LoadScenarioDir(dir);
      if (!s.ok()) return s.status();
      c.scenarios.push_back(std::move(*s));
    }
  } else {
    const auto after = cache.stats();
    spdlog::info("content of train job {}: {} scenarios in {:.2f} s: {} hits, {} fetched ({} bytes), "
                 "{} files linked",
                 a.job_id(), c.scenarios.size(),
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(),
                 after.hits - before.hits, after.misses - before.misses,
                 after.bytes_fetched - before.bytes_fetched, after.files_linked - before.files_linked);
  }
  if (spec.penetrations_size() > 0)
    c.penetrations.assign(spec.penetrations().begin(), spec.penetrations().end());
  c.transitions_endpoint = work.learner().transitions();
  c.weights_pub_endpoint = work.learner().weights_pub();
  c.weights_snapshot_endpoint = work.learner().weights_snapshot();
  c.learner_security.keys = security.keys;
  c.learner_security.server_key = work.learner().curve_public_key();
  if (!c.learner_security.server_key.empty() && !security.curve()) {
    return FailedPrecondition("the learner at " + c.transitions_endpoint +
                              " requires CURVE and this worker has no key pair (--curve-secret)");
  }
  if (spec.episode_steps() > 0) c.episode_steps = static_cast<int>(spec.episode_steps());
  c.seed = work.seed();
  c.worker_id = ctx.member_id();
  c.assignment_id = ctx.assignment_id();
  auto env = EnvConfigFromProto(spec.env());
  if (!env.ok()) return env.status();
  c.env = *env;

  TrainLoop loop(sim, c);
  std::atomic<bool> stop{false}, done{false};
  Status result;
  std::thread runner([&] {
    result = loop.Run(&stop);
    done = true;
  });
  uint64_t reported_episodes = 0;
  auto last = std::chrono::steady_clock::now();
  while (!done) {
    if (ctx.cancelled()) stop = true;
    std::this_thread::sleep_for(50ms);
    const TrainStats s = loop.stats();
    if (s.episodes != reported_episodes || std::chrono::steady_clock::now() - last > 1s) {
      (void)ctx.Report(Progress(ctx, a.job_id(), s));  // best effort
      reported_episodes = s.episodes;
      last = std::chrono::steady_clock::now();
    }
  }
  runner.join();
  (void)ctx.Report(Progress(ctx, a.job_id(), loop.stats()));
  // Withdrawn by the server before weights came: not a failure of the worker.
  if (!result.ok() && ctx.cancelled()) return Status::Ok();
  return result;
}

// A task's content (scenario, policy) in the cache; the scenario dir and
// the policy file to use. Old-style tasks (no refs) keep their paths.
struct TaskContent {
  std::vector<cluster::ContentCache::Pin> pins;
  std::string scenario_dir, policy_path;
};
StatusOr<TaskContent> EnsureTask(const mtc::v1::EvalTask& task, const std::string& job_id,
                                 const std::string& catalog_dir, cluster::WorkContext& ctx,
                                 cluster::ContentCache& cache) {
  TaskContent out;
  const auto t0 = std::chrono::steady_clock::now();
  out.scenario_dir = ResolveDir(task.scenario_dir(), catalog_dir);
  out.policy_path = task.policy_path();
  const auto fetch = cluster::ServerFetcher(ctx, job_id);
  // What each ref cost: "hit", "fetched N bytes" or "linked".
  std::string how;
  auto ensure = [&](const mtc::v1::ContentRef& ref) -> StatusOr<cluster::ContentCache::Pin> {
    const auto before = cache.stats();
    auto pin = cache.Ensure(ref, fetch);
    if (!pin.ok()) {
      return Status(pin.status().code(), ref.kind() + " " + ref.id() + ": " + pin.status().message());
    }
    const auto after = cache.stats();
    how += ", " + ref.kind() + " " +
           (after.hits > before.hits
                ? std::string("hit")
                : "fetched " + std::to_string(after.bytes_fetched - before.bytes_fetched) +
                      " bytes" +
                      (after.files_linked > before.files_linked
                           ? " (" + std::to_string(after.files_linked - before.files_linked) +
                                 " files linked)"
                           : std::string()));
    return pin;
  };
  if (task.has_scenario()) {
    auto pin = ensure(task.scenario());
    if (!pin.ok()) return pin.status();
    out.scenario_dir = pin->dir();
    out.pins.push_back(std::move(pin).value());
  }
  if (task.has_policy()) {
    auto pin = ensure(task.policy());
    if (!pin.ok()) return pin.status();
    out.policy_path = pin->file(task.policy().files(0).name());
    out.pins.push_back(std::move(pin).value());
  }
  spdlog::info("content of task {}: {:.1f} ms{}", task.task_key(),
               std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0)
                   .count(),
               how);
  return out;
}

mtc::v1::EpisodeMetrics RunTask(Simulator* sim, const mtc::v1::EvalTask& task,
                                const TaskContent& content, cluster::WorkContext& ctx) {
  mtc::v1::EpisodeMetrics failed;
  failed.set_scenario_id(task.scenario_id());
  failed.set_method(task.method());
  failed.set_penetration(task.penetration());
  failed.set_seed(task.seed());
  failed.set_policy_ref(task.policy_path());
  failed.set_failed(true);
  auto fail = [&](const Status& st) {
    failed.set_error(st.ToString());
    return failed;
  };
  auto scenario = LoadScenarioDir(content.scenario_dir);
  if (!scenario.ok()) return fail(scenario.status());
  EvalRequest req;
  req.method = task.method();
  req.penetration = task.penetration();
  req.seed = task.seed();
  req.steps = task.horizon_steps() > 0 ? static_cast<int>(task.horizon_steps()) : 3000;
  req.policy_ref = content.policy_path;
  auto setup = PrepareEval(&req, task.env(), /*deterministic=*/true);
  if (!setup.ok()) return fail(setup.status());
  std::unique_ptr<ActionSource> actions = std::move(setup->actions);
  const EnvConfig* env = &setup->env;
  mtc::v1::EpisodeMetrics m =
      RunEvalEpisode(sim, *env, *scenario, req, actions.get(), [&] { return ctx.cancelled(); });
  if (m.scenario_id().empty()) m.set_scenario_id(task.scenario_id());
  return m;
}

Status RunEval(Simulator* sim, const mtc::v1::Assignment& a, cluster::WorkContext& ctx,
               cluster::ContentCache& cache) {
  for (const auto& task : a.eval().tasks()) {
    if (ctx.cancelled()) return Status::Ok();
    // Content this worker cannot get is not the task's failure: the
    // assignment fails naming why, and the server runs the task elsewhere.
    auto content = EnsureTask(task, a.job_id(), a.eval().catalog_dir(), ctx, cache);
    if (!content.ok()) {
      if (ctx.cancelled()) return Status::Ok();
      return content.status();
    }
    mtc::v1::EvalResult r;
    r.set_member_id(ctx.member_id());
    r.set_job_id(a.job_id());
    r.set_task_key(task.task_key());
    r.set_assignment_id(ctx.assignment_id());
    *r.mutable_metrics() = RunTask(sim, task, *content, ctx);
    if (r.metrics().failed()) {
      spdlog::warn("eval task {} failed: {}", task.task_key(), r.metrics().error());
    }
    if (ctx.cancelled()) return Status::Ok();  // a withdrawn task's result is not wanted
    // The server may be restarting: retry a few times before giving up.
    Status st;
    for (int attempt = 0; attempt < 5; ++attempt) {
      st = ctx.Report(r);
      if (st.ok() || ctx.cancelled()) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(200 << attempt));
    }
    MTC_RETURN_IF_ERROR(st);
  }
  return Status::Ok();
}

}  // namespace

StatusOr<EnvConfig> EnvConfigFromProto(const mtc::v1::EnvConfig& p) {
  EnvConfig c;
  auto rules = ParseRuleSet(p.rules().empty() ? "mtc" : p.rules(), "env.rules");
  if (!rules.ok()) return rules.status();
  ApplyRuleSet(*rules, &c);
  auto obs =
      ParseObservation(p.observation().empty() ? "paper" : p.observation(), "env.observation");
  if (!obs.ok()) return obs.status();
  c.observation_kind = *obs;
  if (!p.learning_reward().empty()) {
    auto lr = ParseLearningReward(p.learning_reward(), "env.learning_reward");
    if (!lr.ok()) return lr.status();
    c.learning.reward = *lr;
  }
  // Optional costs of the learning signal: finite and >= 0 when present.
  auto cost = [](const char* name, bool has, double v, double* out) -> Status {
    if (!has) return Status::Ok();
    if (!(v >= 0) || !std::isfinite(v)) {
      return InvalidArgument(std::string("env.") + name + " must be a finite number >= 0 (got " +
                             std::to_string(v) + ")");
    }
    *out = v;
    return Status::Ok();
  };
  MTC_RETURN_IF_ERROR(cost("step_cost", p.has_step_cost(), p.step_cost(), &c.learning.step_cost));
  MTC_RETURN_IF_ERROR(cost("halt_cost", p.has_halt_cost(), p.halt_cost(), &c.learning.halt_cost));
  MTC_RETURN_IF_ERROR(cost("collision_penalty", p.has_collision_penalty(), p.collision_penalty(),
                           &c.learning.collision_penalty));
  MTC_RETURN_IF_ERROR(
      cost("conflict_cost", p.has_conflict_cost(), p.conflict_cost(), &c.learning.conflict_cost));
  MTC_RETURN_IF_ERROR(cost("zone_halt_cost", p.has_zone_halt_cost(), p.zone_halt_cost(),
                           &c.learning.zone_halt_cost));
  if (p.has_speed_mode()) {
    if (p.speed_mode() < 0 || p.speed_mode() > 127) {
      return InvalidArgument("env.speed_mode: a SUMO speed mode is 0..127, got " +
                             std::to_string(p.speed_mode()));
    }
    c.speed_mode = p.speed_mode();
  }
  if (p.has_transition_fraction()) {
    if (!(p.transition_fraction() >= 0 && p.transition_fraction() <= 1)) {
      return InvalidArgument("env.transition_fraction must be in [0, 1] (got " +
                             std::to_string(p.transition_fraction()) + ")");
    }
    if (p.transition_fraction() > 0) c.transition_fraction = p.transition_fraction();
  }
  auto safety = ParseSafety(p.safety(), "env.safety");
  if (!safety.ok()) return safety.status();
  c.safety = *safety;
  if (p.has_shield_margin_s()) {
    if (!(p.shield_margin_s() >= 0) || !std::isfinite(p.shield_margin_s())) {
      return InvalidArgument("env.shield_margin_s must be a finite number >= 0 (got " +
                             std::to_string(p.shield_margin_s()) + ")");
    }
    c.shield.margin_s = p.shield_margin_s();
    c.shield.merge_margin_s = 2 * p.shield_margin_s();
  }
  if (p.human_speed_noise()) c.human_speed_noise = true;
  if (p.step_length_s() < 0 || p.step_length_s() > 60 || !std::isfinite(p.step_length_s())) {
    return InvalidArgument("env.step_length_s must be in (0, 60] (got " +
                           std::to_string(p.step_length_s()) + ")");
  }
  if (p.step_length_s() > 0) c.step_length_s = p.step_length_s();
  if (p.collision_stoptime_s() > 0) c.collision_stoptime_s = p.collision_stoptime_s();
  if (p.reward_alpha() != 0) c.reward.alpha = p.reward_alpha();
  if (p.reward_beta() != 0) c.reward.beta = p.reward_beta();
  if (p.reward_gamma() != 0) c.reward.gamma = p.reward_gamma();
  if (p.has_wait_low_s()) c.reward.wait_low_s = p.wait_low_s();
  if (p.has_wait_high_s()) c.reward.wait_high_s = p.wait_high_s();
  if (!(c.reward.wait_low_s >= 0) || !(c.reward.wait_high_s > 0) ||
      c.reward.wait_low_s > c.reward.wait_high_s) {
    return InvalidArgument("env: need 0 <= wait_low_s <= wait_high_s and wait_high_s > 0 (got " +
                           std::to_string(c.reward.wait_low_s) + ", " +
                           std::to_string(c.reward.wait_high_s) + ")");
  }
  return c;
}

Status Serve(const std::string& server, const std::string& member_id, const std::atomic<bool>* stop,
             const std::string& health_file, const transport::SocketSecurity& security,
             const WorkerStorage& storage) {
  const std::string home = storage.home.empty() ? cluster::DefaultMemberHome() : storage.home;
  cluster::ContentCache cache((fs::path(home) / "cache").string(), storage.cache_max_bytes);
  spdlog::info("worker home {} (content cache {}, at most {} MB)", home, cache.dir(),
               storage.cache_max_bytes >> 20);
  zmq::context_t ctx;
  cluster::MemberOptions opt;
  opt.server = server;
  opt.role = mtc::v1::MEMBER_ROLE_WORKER;
  opt.member_id = member_id;
  opt.health_file = health_file;
  opt.security = security;
  cluster::MemberAgent agent(ctx, opt);
  LibsumoSimulator sim;
  return agent.Run(
      [&](const mtc::v1::Assignment& a, cluster::WorkContext& wc) -> Status {
        if (a.has_train()) return RunTrain(&sim, a, wc, security, cache);
        if (a.has_eval()) return RunEval(&sim, a, wc, cache);
        return InvalidArgument("a worker cannot run assignment " + a.assignment_id());
      },
      stop);
}

int ServeMain(int argc, char** argv) {
  Flags f("mtc-worker serve", "mtc-worker serve --server ENDPOINT [--member-id ID]",
          "Joins an mtc-server cluster as a rollout worker and runs its training and evaluation\n"
          "assignments until SIGINT/SIGTERM.");
  f.Add("server", "tcp://127.0.0.1:7701", "cluster API endpoint of mtc-server");
  f.Add("member-id", "", "member id (default host:pid:worker:<random>)");
  f.Add("health-file", "", "rewrite this file after every heartbeat the server answers (probes)");
  f.Add("home", "",
        "this member's own directory: the content cache is home/cache (default $MTC_MEMBER_HOME, "
        "else ~/.cache/mtc)");
  f.Add("cache-max-mb", "4096", "soft cap of the content cache (MB; 0: none)");
  transport::AddCurveFlags(f, /*connects=*/true);
  f.EnableConfig();  // --config FILE: these options as `name = value` lines
  if (auto rc = f.Parse(argc, argv, 2)) return *rc;
  WorkerStorage storage;
  storage.home = f.Get("home");
  const int64_t cache_mb = f.GetInt("cache-max-mb");  // exits 2 on bad text
  if (cache_mb < 0) {
    std::cerr << "mtc-worker serve: --cache-max-mb must be >= 0 (got " << cache_mb << ")\n";
    return 2;
  }
  storage.cache_max_bytes = static_cast<uint64_t>(cache_mb) << 20;
  auto curve = transport::CurveFromFlags(f, /*connects=*/true);
  if (!curve.ok()) {
    std::cerr << "mtc-worker serve: " << curve.status().ToString() << "\n";
    return 2;
  }
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  Status st =
      Serve(f.Get("server"), f.Get("member-id"), &g_stop, f.Get("health-file"), *curve, storage);
  if (!st.ok()) {
    std::cerr << "mtc-worker serve: " << st.ToString() << "\n";
    return 1;
  }
  return 0;
}

}  // namespace mtc::worker
