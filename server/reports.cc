// What members report for the running job, after the Server checked and
// answered each report (server/cluster_api.cc): the learner's readiness,
// artifacts and metrics, workers' training progress, stored evaluation
// results, and releases. One thread, the Server's.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstdio>

#include "report/eval_report.h"
#include "server/jobs.h"

namespace mtc::server {

using Clock = std::chrono::steady_clock;

void JobManager::LearnerReady(TrainRun& train, const mtc::v1::LearnerReady& r) {
  train.endpoints = r.endpoints();
  train.learner_ready = true;
  log_.Event(r.job_id(),
             "learner " + r.member_id() + " ready at " + Printable(r.endpoints().transitions()) +
                 (r.resumed_from().empty()
                      ? std::string(" (fresh)")
                      : " (resumed at update " + std::to_string(r.resumed_from_updates()) +
                            " from " + Printable(r.resumed_from()) + ")"));
  FollowLearner(train, r.endpoints());
}

void JobManager::LearnerProgress(TrainRun& train, const mtc::v1::LearnerProgress& p,
                                 const std::string& checkpoint, const std::string& policy_file,
                                 const std::string& snapshot) {
  LearnerArtifacts(train, checkpoint, policy_file, snapshot);
  LearnerMetrics(train, p);
}

void JobManager::WorkerProgress(TrainRun& train, Member& m, const mtc::v1::WorkerProgress& p) {
  m.env_steps = p.env_steps();
  m.transitions = p.transitions();
  // Periodic reports only move the step count; an event per finished episode.
  if (p.episodes() == m.episodes) return;
  m.episodes = p.episodes();
  WorkerEpisode(train, p);
}

bool JobManager::ResultStored(const std::string& job_id, const std::string& task_key,
                              const mtc::v1::EpisodeMetrics& metrics) {
  TrainRun* train = TrainOf(job_id);
  if (train && (IsPeriodicKey(task_key) || IsPeriodicTlKey(task_key))) {
    return Scheduler::MarkDone(train->periodic.tasks(), task_key);
  }
  if (EvalRun* eval = EvalOf(job_id)) EvalTaskDone(*eval, task_key, metrics);
  return false;
}

void JobManager::Released(Member& m, const mtc::v1::Release& r) {
  TrainRun* train = TrainOf(r.job_id());
  EvalRun* eval = EvalOf(r.job_id());
  if (train && train->IsFinishingReport(r.member_id(), r.assignment_id())) {
    // The learner wrapped up after the server's budget was reached.
    if (r.failed()) return FinishJob(mtc::v1::JOB_STATE_FAILED, "learner failed: " + r.reason());
    return TrainingDone();
  }
  if (!m.assignment || m.assignment->assignment_id() != r.assignment_id()) return;  // stale
  mtc::v1::Assignment a = *m.assignment;
  m.assignment.reset();
  if (a.has_learn() && train) return LearnerReleased(*train, r);
  if (a.has_train() && train) return TrainWorkerReleased(*train, m, a, r);
  if (a.has_eval() && train) return PeriodicTaskReleased(*train, a, r);
  if (a.has_eval() && eval) return EvalTaskReleased(*eval, a, r);
}

void JobManager::LearnerArtifacts(TrainRun& train, const std::string& checkpoint,
                              const std::string& policy_file, const std::string& snapshot) {
  for (auto [name, path] :
       {std::pair{"checkpoint", &checkpoint}, std::pair{"policy", &policy_file}}) {
    if (path->empty()) continue;
    if (auto st = store_->PutArtifact(train.job_id, name, *path); !st.ok()) {
      log_.StoreFailed(std::string("the ") + name + " artifact of " + train.job_id, st);
    }
  }
  if (train.periodic.Offer(snapshot)) MaybeStartPeriodic();
}

void JobManager::LearnerMetrics(TrainRun& train, const mtc::v1::LearnerProgress& p) {
  train.updates = p.metrics().updates();
  train.updates_per_s = p.metrics().updates_per_s();
  auto job = store_->GetJob(p.job_id());
  if (!job.ok()) return;
  const double elapsed = std::chrono::duration<double>(Clock::now() - train.started).count();
  const auto tp = TrainProgressOf(job->train(), train.updates, JobEnvSteps(), elapsed,
                                  train.updates_per_s);
  job->set_progress(tp.progress);
  if (auto st = store_->UpdateJob(*job); !st.ok()) log_.StoreFailed("progress of " + p.job_id(), st);
  const auto& lm = p.metrics();
  mtc::v1::JobEvent e;
  e.set_updates(train.updates);
  e.set_env_steps(JobEnvSteps());
  e.set_updates_per_s(train.updates_per_s);
  e.set_eta_s(std::max(0.0, tp.eta_s));
  e.set_progress(tp.progress);
  e.set_episode_return(lm.mean_reward());
  char msg[256];
  std::snprintf(msg, sizeof(msg),
                "updates %llu, env steps %llu, %.1f updates/s, replay %llu, critic loss "
                "%.4g, alpha %.3g, mean Q %.3g, lag %.2f, stale batches %llu",
                static_cast<unsigned long long>(train.updates),
                static_cast<unsigned long long>(JobEnvSteps()), train.updates_per_s,
                static_cast<unsigned long long>(lm.replay_size()), lm.critic_loss(), lm.alpha(),
                lm.mean_q(), lm.mean_policy_lag(),
                static_cast<unsigned long long>(lm.stale_batches()));
  log_.Event(p.job_id(), msg, e);
  log_.MetricsRow(p.job_id(), {{"kind", "learner"},
                               {"unix_ms", std::to_string(transport::NowUnixMs())},
                               {"wall_s", CsvNum(elapsed)},
                               {"updates", std::to_string(train.updates)},
                               {"env_steps", std::to_string(JobEnvSteps())},
                               {"updates_per_s", CsvNum(train.updates_per_s)},
                               {"critic_loss", CsvNum(lm.critic_loss())},
                               {"actor_loss", CsvNum(lm.actor_loss())},
                               {"alpha", CsvNum(lm.alpha())},
                               {"mean_q", CsvNum(lm.mean_q())},
                               {"policy_lag", CsvNum(lm.mean_policy_lag())},
                               {"replay_size", std::to_string(lm.replay_size())},
                               {"dropped", std::to_string(lm.dropped())}});
}

void JobManager::WorkerEpisode(const TrainRun& train, const mtc::v1::WorkerProgress& p) {
  mtc::v1::JobEvent e;
  e.set_env_steps(JobEnvSteps());
  e.set_updates(train.updates);
  e.set_episode_return(p.last_episode_return());
  e.set_collisions(p.collisions());
  char msg[200];
  std::snprintf(msg, sizeof(msg), "worker %s: episode %llu done, return %.2f, collisions %u",
                p.member_id().c_str(), static_cast<unsigned long long>(p.episodes()),
                p.last_episode_return(), p.collisions());
  log_.Event(p.job_id(), msg, e);
  std::map<std::string, std::string> row{
      {"kind", "episode"},
      {"unix_ms", std::to_string(transport::NowUnixMs())},
      {"wall_s", CsvNum(std::chrono::duration<double>(Clock::now() - train.started).count())},
      {"updates", std::to_string(train.updates)},
      {"env_steps", std::to_string(JobEnvSteps())},
      {"worker", CsvText(p.member_id())},
      {"return", CsvNum(p.last_episode_return())},
      {"collisions", std::to_string(p.collisions())},
      {"method", "train"}};
  // The episode's figures only for a scenario of this job (the id is the
  // worker's word; the category is the server's own).
  const ResolvedScenario* scen = nullptr;
  if (p.has_last_episode()) {
    for (const auto& s : train.scenarios) {
      if (s.id == p.last_episode().scenario_id()) scen = &s;
    }
    if (!scen) {
      spdlog::debug("WorkerProgress from {}: scenario '{}' is not of {}: no episode figures",
                    p.member_id(), Printable(p.last_episode().scenario_id()), p.job_id());
    }
  }
  if (scen) {
    const auto& em = p.last_episode();
    row["scenario_id"] = CsvText(scen->id);
    row["category"] = CategoryName(scen->category);
    if (em.demand_veh_h() > 0) row["demand_veh_h"] = std::to_string(em.demand_veh_h());
    row["penetration"] = CsvNum(em.penetration());
    row["steps"] = std::to_string(em.steps());
    if (em.steps() > 0) row["return_per_step"] = CsvNum(p.last_episode_return() / em.steps());
    row["throughput_e3"] = CsvNum(em.throughput_rate() * 1e3);
    row["avg_wait_s"] = CsvNum(em.avg_wait_s());
    row["collisions_per_1000"] = CsvNum(em.collisions_per_1000());
    row["rv_collisions_per_1000"] = CsvNum(em.rv_collisions_per_1000());
    row["arrivals"] = std::to_string(em.arrived());
  }
  log_.MetricsRow(p.job_id(), row);
}

mtc::v1::EpisodeMetrics JobManager::TaskMetrics(const mtc::v1::EvalTask& task,
                                            const mtc::v1::EvalResult& r) {
  mtc::v1::EpisodeMetrics metrics = r.metrics();
  // What was run is the task's, not the report's.
  metrics.set_scenario_id(task.scenario_id());
  metrics.set_penetration(task.penetration());
  metrics.set_seed(task.seed());
  metrics.set_method(task.method());
  if (IsPeriodicKey(r.task_key())) {
    metrics.set_method("policy@" + std::to_string(PeriodicUpdates(r.task_key())));
  } else if (IsPeriodicTlKey(r.task_key())) {
    metrics.set_method(kPeriodicTlMethod);
  } else if (EvalRun* eval = EvalOf(r.job_id())) {
    for (const auto& t : eval->tasks) {
      if (t.task.task_key() == r.task_key() && !t.label.empty()) metrics.set_method(t.label);
    }
  }
  return metrics;
}

void JobManager::EvalTaskDone(EvalRun& eval, const std::string& task_key,
                          const mtc::v1::EpisodeMetrics& metrics) {
  Scheduler::MarkDone(eval.tasks, task_key);
  size_t done = 0;
  for (const auto& t : eval.tasks) done += t.done;
  auto job = store_->GetJob(eval.job_id);
  if (job.ok()) {
    job->set_progress(double(done) / eval.tasks.size());
    if (auto w = store_->UpdateJob(*job); !w.ok()) log_.StoreFailed("progress of " + eval.job_id, w);
  }
  mtc::v1::JobEvent e;
  e.set_progress(double(done) / eval.tasks.size());
  e.set_collisions(metrics.collisions());
  char msg[300];
  std::snprintf(msg, sizeof(msg), "%zu/%zu episodes: %s %s rv=%.0f%% seed %llu: %s", done,
                eval.tasks.size(), metrics.scenario_id().c_str(), metrics.method().c_str(),
                metrics.penetration() * 100, static_cast<unsigned long long>(metrics.seed()),
                metrics.failed() ? ("failed: " + Printable(metrics.error())).c_str() : "ok");
  log_.Event(eval.job_id, msg, e);
}

void JobManager::LearnerReleased(TrainRun& train, const mtc::v1::Release& r) {
  train.learner.clear();
  train.learner_ready = false;
  if (!r.failed()) {
    TrainingDone();
  } else if (++train.learner_restarts > options_.max_learner_restarts) {
    FinishJob(mtc::v1::JOB_STATE_FAILED, "learner failed: " + r.reason());
  } else {
    log_.Event(r.job_id(), "learner failed (" + r.reason() + "); restarting from last checkpoint");
  }
}

void JobManager::TrainWorkerReleased(TrainRun& train, Member& m, const mtc::v1::Assignment& a,
                                 const mtc::v1::Release& r) {
  train.env_steps_done += m.env_steps;
  m.env_steps = 0;
  if (!r.failed()) return;
  log_.Event(r.job_id(), "worker " + r.member_id() + " failed: " + r.reason());
  size_t pool = std::max<size_t>(1, a.train().spec().workers());
  if (++train.worker_failures > options_.max_task_attempts * pool) {
    FinishJob(mtc::v1::JOB_STATE_FAILED, "workers keep failing: " + r.reason());
  }
}

// A periodic evaluation task: retried, then given up (the training job goes
// on; the evaluation reports the episodes it has).
void JobManager::PeriodicTaskReleased(TrainRun& train, const mtc::v1::Assignment& a,
                                  const mtc::v1::Release& r) {
  auto& tasks = train.periodic.tasks();
  bool all_done = !tasks.empty();
  for (auto& t : tasks) {
    for (const auto& at : a.eval().tasks()) {
      if (t.task.task_key() != at.task_key()) continue;
      t.member.clear();
      if (r.failed() && !t.done && ++t.attempts >= options_.max_task_attempts) {
        log_.Event(r.job_id(),
                   "periodic evaluation task " + t.task.task_key() + " given up: " + r.reason());
        t.done = true;
      }
    }
    all_done &= t.done;
  }
  if (all_done) CompletePeriodic();
}

void JobManager::EvalTaskReleased(EvalRun& eval, const mtc::v1::Assignment& a,
                              const mtc::v1::Release& r) {
  for (auto& t : eval.tasks) {
    for (const auto& at : a.eval().tasks()) {
      if (t.task.task_key() != at.task_key()) continue;
      t.member.clear();
      if (r.failed()) {
        t.failed_on.insert(r.member_id());
        log_.Event(r.job_id(), "task " + t.task.task_key() + " failed on " + r.member_id() +
                                   ": " + Printable(r.reason(), 400));
      }
      // A task whose result the server could not store (its own disk
      // full) is run again without counting against the task.
      const bool ours = !log_.store_error().empty();
      // A member that could not get the task's content (its cache full
      // or read-only: UNAVAILABLE) does not use up an attempt while a
      // live worker the task has not failed on remains: it goes there.
      const bool member_side = r.reason().rfind("UNAVAILABLE:", 0) == 0 &&
                               Scheduler::WorkerBesides(t, members_.all());
      if (r.failed() && !t.done && !ours && !member_side &&
          ++t.attempts >= options_.max_task_attempts) {
        FinishJob(mtc::v1::JOB_STATE_FAILED,
                  "evaluation task " + t.task.task_key() + " failed: " + r.reason());
        return;
      }
    }
  }
}

}  // namespace mtc::server
