#include "worker/serve.h"

#include <spdlog/spdlog.h>

#include <csignal>
#include <iostream>
#include <thread>

#include "common/flags.h"
#include "common/member_agent.h"
#include "nn/policy.h"
#include "worker/actions.h"
#include "worker/rollout.h"
#include "worker/scenario.h"
#include "worker/sumo_sim.h"
#include "worker/train_loop.h"

namespace mtc::worker {
namespace {

using namespace std::chrono_literals;

std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop = true; }

// One training assignment: the TrainLoop runs on its own thread (it owns the
// simulation and the data sockets); this thread owns the cluster socket,
// reports progress and turns a withdrawn assignment into a stop.
Status RunTrain(Simulator* sim, const mtc::v1::Assignment& a, cluster::WorkContext& ctx) {
  const auto& work = a.train();
  TrainConfig config;
  for (const auto& dir : work.scenario_dirs()) {
    auto s = LoadScenarioDir(dir);
    if (!s.ok()) return s.status();
    config.scenarios.push_back(std::move(s).value());
  }
  if (config.scenarios.empty()) return InvalidArgument("training assignment without scenarios");
  config.penetrations.assign(work.spec().penetrations().begin(), work.spec().penetrations().end());
  if (config.penetrations.empty()) config.penetrations = {1.0};
  config.transitions_endpoint = work.learner().transitions();
  config.weights_pub_endpoint = work.learner().weights_pub();
  config.weights_snapshot_endpoint = work.learner().weights_snapshot();
  config.episode_steps = work.spec().episode_steps() ? static_cast<int>(work.spec().episode_steps()) : 1000;
  config.seed = work.seed();
  config.worker_id = ctx.member_id();
  config.env = EnvConfigFromProto(work.spec().env());

  std::atomic<bool> stop{false}, done{false};
  Status result;
  TrainLoop loop(sim, config);
  std::thread runner([&] {
    result = loop.Run(&stop);
    done = true;
  });
  uint64_t reported_episodes = 0;
  auto last_report = std::chrono::steady_clock::now();
  while (!done) {
    std::this_thread::sleep_for(50ms);
    if (ctx.cancelled()) stop = true;
    TrainStats s = loop.stats();
    auto now = std::chrono::steady_clock::now();
    if (s.episodes != reported_episodes || now - last_report > 2s) {
      mtc::v1::WorkerProgress p;
      p.set_member_id(ctx.member_id());
      p.set_job_id(a.job_id());
      p.set_env_steps(s.env_steps);
      p.set_episodes(s.episodes);
      p.set_last_episode_return(s.last_episode_return);
      p.set_collisions(s.collisions);
      (void)ctx.Report(p);  // best effort: the server may be restarting
      reported_episodes = s.episodes;
      last_report = now;
    }
  }
  runner.join();
  TrainStats s = loop.stats();
  spdlog::info("train assignment {} ended: {} episodes, {} env steps, {} batches sent, {} dropped",
               a.assignment_id(), s.episodes, s.env_steps, s.batches_sent,
               s.batches_dropped_queue + s.batches_dropped_socket);
  if (ctx.cancelled() && result.code() == StatusCode::kUnavailable) return Status::Ok();
  return result;
}

Status RunEval(Simulator* sim, const mtc::v1::Assignment& a, cluster::WorkContext& ctx) {
  for (const auto& task : a.eval().tasks()) {
    if (ctx.cancelled()) return Cancelled("assignment withdrawn");
    mtc::v1::EvalResult r;
    r.set_member_id(ctx.member_id());
    r.set_job_id(a.job_id());
    r.set_task_key(task.task_key());
    auto scenario = LoadScenarioDir(task.scenario_dir());
    mtc::v1::EpisodeMetrics& m = *r.mutable_metrics();
    if (!scenario.ok()) {
      // A broken scenario is a result (a failed episode), not a lost worker.
      m.set_scenario_id(task.scenario_id());
      m.set_method(task.method());
      m.set_penetration(task.penetration());
      m.set_seed(task.seed());
      m.set_failed(true);
      m.set_error(scenario.status().ToString());
    } else {
      EvalRequest req;
      req.method = task.method();
      req.penetration = task.penetration();
      req.seed = task.seed();
      req.steps = static_cast<int>(task.horizon_steps() ? task.horizon_steps() : 3000);
      std::unique_ptr<ActionSource> actions;
      if (req.method == "random") {
        actions = std::make_unique<RandomActions>(req.seed ^ 0x72616e64ull);
      } else if (req.method == "policy") {
        auto weights = nn::LoadPolicyFile(task.policy_path());
        if (!weights.ok()) return weights.status();
        auto policy = nn::Policy::FromWeights(*weights);
        if (!policy.ok()) return policy.status();
        req.policy_ref = task.policy_path() + "@v" + std::to_string(policy->version());
        actions = std::make_unique<PolicyActions>(
            std::make_shared<const nn::Policy>(std::move(*policy)), true, req.seed);
      }
      m = RunEvalEpisode(sim, EnvConfigFromProto(task.env()), *scenario, req, actions.get());
      if (m.scenario_id().empty()) m.set_scenario_id(task.scenario_id());
    }
    MTC_RETURN_IF_ERROR(ctx.Report(r));
  }
  return Status::Ok();
}

}  // namespace

EnvConfig EnvConfigFromProto(const mtc::v1::EnvConfig& p) {
  EnvConfig c;
  if (p.step_length_s() > 0) c.step_length_s = p.step_length_s();
  if (p.collision_stoptime_s() > 0) c.collision_stoptime_s = p.collision_stoptime_s();
  if (p.reward_alpha() != 0) c.reward.alpha = p.reward_alpha();
  if (p.reward_beta() != 0) c.reward.beta = p.reward_beta();
  if (p.reward_gamma() != 0) c.reward.gamma = p.reward_gamma();
  if (p.wait_low_s() > 0) c.reward.wait_low_s = p.wait_low_s();
  if (p.wait_high_s() > 0) c.reward.wait_high_s = p.wait_high_s();
  return c;
}

int ServeMain(int argc, char** argv) {
  Flags f("mtc-worker serve", "mtc-worker serve --server ENDPOINT [--member-id ID]",
          "Joins an mtc-server cluster as a rollout worker and runs its assignments until "
          "SIGINT/SIGTERM.");
  f.Add("server", "tcp://127.0.0.1:7701", "cluster API endpoint of mtc-server");
  f.Add("member-id", "", "member id (default host:pid:worker)");
  if (auto rc = f.Parse(argc, argv, 2)) return *rc;
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  zmq::context_t ctx;
  cluster::MemberOptions opt;
  opt.server = f.Get("server");
  opt.role = mtc::v1::MEMBER_ROLE_WORKER;
  opt.member_id = f.Get("member-id");
  cluster::MemberAgent agent(ctx, opt);
  LibsumoSimulator sim;
  auto st = agent.Run(
      [&](const mtc::v1::Assignment& a, cluster::WorkContext& wc) -> Status {
        if (a.has_train()) return RunTrain(&sim, a, wc);
        if (a.has_eval()) return RunEval(&sim, a, wc);
        return InvalidArgument("a worker cannot run assignment " + a.assignment_id());
      },
      &g_stop);
  if (!st.ok()) {
    std::cerr << "mtc-worker serve: " << st.ToString() << "\n";
    return 1;
  }
  return 0;
}

}  // namespace mtc::worker
