// JobManager's side of periodic evaluation (the decisions are PeriodicEval's,
// server/periodic_eval.h): an evaluation started when one is due, its
// episodes assigned one at a time (an idle worker, else one borrowed from
// training and given back), its verdict told (event, metrics rows) and the
// best snapshot kept as the job's "best" artifact; and the end of training,
// with the final policy evaluated before the job succeeds. One thread, the
// Server's.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstdio>

#include "report/eval_report.h"
#include "server/jobs.h"

namespace mtc::server {

void JobManager::MaybeStartPeriodic() {
  if (!train_ || !train_->periodic.Due()) return;
  auto job = store_->GetJob(train_->job_id);
  if (!job.ok()) return;
  PeriodicEval& periodic = train_->periodic;
  bool with_tl = false;
  if (periodic.NeedsTl()) {
    // TL once, unless a resumed job has its results already.
    bool stored = false;
    for (const auto& m : store_->Results(train_->job_id)) stored |= m.method() == kPeriodicTlMethod;
    with_tl = !stored;
  }
  periodic.Start(job->train(), with_tl);
  log_.Event(train_->job_id, "periodic evaluation of the policy at " +
                                 std::to_string(periodic.updates()) + " updates: " +
                                 std::to_string(periodic.tasks().size()) + " episodes on " +
                                 std::to_string(periodic.scenarios().size()) + " scenarios");
}

void JobManager::SchedulePeriodic() {
  auto& tasks = train_->periodic.tasks();
  if (tasks.empty()) return;
  const auto index = Scheduler::NextPeriodicTask(tasks);
  if (!index) return;
  EvalTaskState& next = tasks[*index];
  if (auto st = AttachContent(&next.task); !st.ok()) {
    log_.Event(train_->job_id,
               "periodic evaluation task " + next.task.task_key() + " given up: " + st.message());
    next.done = true;
    if (Scheduler::AllDone(tasks)) CompletePeriodic();
    return;
  }
  // An idle worker if there is one; else one is borrowed from training (its
  // share of the env steps so far is kept) and given back afterwards.
  const auto pick = Scheduler::PickPeriodicWorker(members_.all(), train_->job_id);
  if (!pick) return;
  Member& chosen = *members_.Find(pick->member);
  if (pick->borrowed) {
    train_->env_steps_done += chosen.env_steps;
    chosen.env_steps = 0;
  }
  auto job = store_->GetJob(train_->job_id);
  if (!job.ok()) return;
  mtc::v1::Assignment a = NewAssignment(train_->job_id);
  auto* ew = a.mutable_eval();
  ew->mutable_spec()->set_horizon_steps(next.task.horizon_steps());
  *ew->mutable_spec()->mutable_env() = job->train().env();
  *ew->add_tasks() = next.task;
  next.member = chosen.id;
  chosen.assignment = a;
}

void JobManager::CompletePeriodic() {
  const PeriodicEval::Verdict v = train_->periodic.Finish(store_->Results(train_->job_id));
  if (!v.all) {
    char msg[300];
    std::snprintf(msg, sizeof(msg),
                  "periodic evaluation at %llu updates: no successful episode (%zu run)",
                  static_cast<unsigned long long>(v.updates), v.episodes);
    log_.Event(train_->job_id, msg);
    return NextPeriodic();
  }
  ReportPeriodic(v.updates, *v.all, v.tl ? &*v.tl : nullptr, v.better ? v.tier : -1);
  if (v.better) {
    // The best snapshot is copied (snapshots are the learner's files) and
    // becomes the "best" artifact, resolvable as job:<id>:best.
    auto best = artifacts_.KeepBest(train_->job_id, v.policy);
    if (!best.ok()) return FinishJob(mtc::v1::JOB_STATE_FAILED, best.status().message());
    if (auto w = store_->PutArtifact(train_->job_id, "best", *best); !w.ok()) {
      log_.StoreFailed("the best artifact of " + train_->job_id, w);
    }
    train_->periodic.Keep(v);
  }
  NextPeriodic();
}

void JobManager::ReportPeriodic(uint64_t updates, const mtc::v1::EvalRow& all,
                            const mtc::v1::EvalRow* tl, int best_tier) {
  char tl_text[96] = "TL not measured";
  if (tl) {
    std::snprintf(tl_text, sizeof(tl_text), "TL %.2f e-3, %.2f s, %.1f /1000",
                  tl->throughput_rate_e3(), tl->avg_wait_s(), tl->collisions_per_1000());
  }
  static const char* kTierText[] = {" (fewest collisions so far; none as safe as TL yet)",
                                    " (best so far: as safe as TL)",
                                    " (best so far: beats TL on all three)"};
  char msg[400];
  std::snprintf(msg, sizeof(msg),
                "periodic evaluation at %llu updates: throughput %.2f e-3, wait %.2f s, "
                "collisions %.1f /1000 (%s) over %u episodes%s",
                static_cast<unsigned long long>(updates), all.throughput_rate_e3(),
                all.avg_wait_s(), all.collisions_per_1000(), tl_text, all.episodes(),
                best_tier >= 0 ? kTierText[best_tier] : "");
  mtc::v1::JobEvent e;
  e.set_updates(updates);
  log_.Event(train_->job_id, msg, e);
  for (const auto* r : {&all, tl}) {
    if (!r) continue;
    log_.MetricsRow(
        train_->job_id,
        {{"kind", "eval"},
         {"unix_ms", std::to_string(transport::NowUnixMs())},
         {"wall_s",
          CsvNum(std::chrono::duration<double>(std::chrono::steady_clock::now() - train_->started)
                  .count())},
         {"updates", std::to_string(updates)},
         {"env_steps", std::to_string(JobEnvSteps())},
         {"scenario_id", "held-out"},
         {"penetration", CsvNum(r->penetration())},
         {"throughput_e3", CsvNum(r->throughput_rate_e3())},
         {"avg_wait_s", CsvNum(r->avg_wait_s())},
         {"collisions_per_1000", CsvNum(r->collisions_per_1000())},
         {"rv_collisions_per_1000", CsvNum(r->rv_collisions_per_1000())},
         {"method", r == &all ? "policy" : "tl"}});
  }
}

void JobManager::NextPeriodic() {
  if (!train_) return;
  MaybeStartPeriodic();
  if (train_->final_eval && !train_->periodic.in_flight()) {
    FinishJob(mtc::v1::JOB_STATE_SUCCEEDED, "");
  }
}

void JobManager::TrainingDone() {
  const auto final_policy = artifacts_.FinalPolicy(train_->job_id);
  const bool has_policy = final_policy.has_value();
  const std::string policy = final_policy.value_or("");
  if (has_policy) {
    if (auto w = store_->PutArtifact(train_->job_id, "policy", policy); !w.ok()) {
      log_.StoreFailed("the policy artifact of " + train_->job_id, w);
    }
  }
  train_->learner.clear();
  train_->learner_ready = false;
  // A train job's result is its final policy: training that ended without
  // one stored (its upload refused or lost) is no success.
  if (!has_policy) {
    return FinishJob(mtc::v1::JOB_STATE_FAILED,
                     "training ended but its final policy (artifact policy.pb) is not stored on "
                     "the server");
  }
  if (!train_->periodic.on()) return FinishJob(mtc::v1::JOB_STATE_SUCCEEDED, "");
  // Training workers stop; an evaluation episode in flight goes on.
  for (auto& [id, m] : members_.all()) {
    if (m.assignment && m.assignment->job_id() == train_->job_id && m.assignment->has_train()) {
      train_->env_steps_done += m.env_steps;
      m.env_steps = 0;
      m.assignment.reset();
    }
  }
  train_->final_eval = true;
  train_->periodic.OfferFinal(policy, train_->updates);
  log_.Event(train_->job_id, "training finished after " + std::to_string(train_->updates) +
                                 " updates: evaluating the final policy");
  NextPeriodic();
}

}  // namespace mtc::server
