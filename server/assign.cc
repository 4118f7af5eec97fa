// Assignments: the Scheduler's decisions (server/scheduler.h) made into
// Assignment messages on the members, for the running train job (budget
// watch, learner, workers) and eval job (one task per worker). Same thread
// rules as the rest of Server.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <filesystem>

#include "server/jobs.h"

namespace mtc::server {

using Clock = std::chrono::steady_clock;
namespace fs = std::filesystem;

mtc::v1::Assignment JobManager::NewAssignment(const std::string& job_id) {
  mtc::v1::Assignment a;
  a.set_job_id(job_id);
  a.set_assignment_id(members_.NewAssignmentId());
  a.set_incarnation(members_.incarnation());
  return a;
}

void JobManager::ScheduleTrain() {
  auto job = store_->GetJob(train_->job_id);
  if (!job.ok()) return;
  const auto& spec = job->train();
  const double elapsed = std::chrono::duration<double>(Clock::now() - train_->started).count();
  WatchTrainBudget(spec, elapsed);
  if (train_->final_eval) return SchedulePeriodic();
  if (train_->finishing) return;
  if (train_->learner.empty()) return AssignLearner(spec, elapsed);
  if (!train_->learner_ready) return;
  SchedulePeriodic();
  if (!train_) return;
  AssignTrainWorkers(spec);
}

void JobManager::WatchTrainBudget(const mtc::v1::TrainSpec& spec, double elapsed) {
  // Budgets the server watches (the learner enforces updates and wall time
  // itself): env steps, and wall time as a backstop.
  bool over = (spec.max_env_steps() > 0 && JobEnvSteps() >= spec.max_env_steps()) ||
              (spec.max_wall_s() > 0 && elapsed > spec.max_wall_s() + 120);
  if (!over || train_->finishing || train_->learner.empty()) return;
  train_->finishing = true;
  log_.Event(train_->job_id, "budget reached: asking the learner to finish");
  // Withdrawing the learner's assignment makes it write its final
  // checkpoint and policy and release; the release completes the job.
  for (auto& [id, m] : members_.all()) {
    if (m.assignment && m.assignment->job_id() == train_->job_id) {
      if (m.assignment->has_learn()) {
        train_->finishing_assignment = m.assignment->assignment_id();
        train_->finishing_learner = id;
      }
      m.assignment.reset();
    }
  }
}

void JobManager::AssignLearner(const mtc::v1::TrainSpec& spec, double elapsed) {
  const auto id = Scheduler::PickLearner(members_.all());
  if (!id) return;
  Member& m = *members_.Find(*id);
  mtc::v1::Assignment a = NewAssignment(train_->job_id);
  auto* learn = a.mutable_learn();
  *learn->mutable_spec() = spec;
  learn->set_leases_enforced(true);
  learn->set_artifact_dir(artifacts_.Dir(train_->job_id));
  learn->set_storage_key(home_id_ + "-" + train_->job_id);
  for (const auto& [key, name] : options_.allowed_members) learn->add_curve_allowed_members(key);
  if (spec.max_wall_s() > 0) learn->set_max_wall_s_left(std::max(1.0, spec.max_wall_s() - elapsed));
  if (auto ckpt = artifacts_.Path(train_->job_id, "checkpoint")) {
    learn->set_checkpoint_path(*ckpt);
    // The learner may be on another host: the checkpoint by hash.
    auto ref = content_.File("checkpoint", ContentId(*ckpt), *ckpt);
    if (ref.ok()) {
      *learn->mutable_checkpoint() = std::move(ref).value();
    } else {
      spdlog::warn("checkpoint of {} not offered: {}", train_->job_id, ref.status().ToString());
    }
  }
  m.assignment = a;
  train_->learner = *id;
  train_->learner_ready = false;
  log_.Event(train_->job_id, "learner " + *id + " assigned" +
                                 (learn->checkpoint_path().empty()
                                      ? ""
                                      : " (resuming from " + learn->checkpoint_path() + ")"));
}

void JobManager::AssignTrainWorkers(const mtc::v1::TrainSpec& spec) {
  const size_t want = Scheduler::WorkersWanted(spec.workers(), members_.all());
  for (const auto& id : Scheduler::PickTrainWorkers(members_.all(), train_->job_id, want)) {
    Member& m = *members_.Find(id);
    mtc::v1::Assignment a = NewAssignment(train_->job_id);
    auto* tw = a.mutable_train();
    *tw->mutable_spec() = spec;
    for (const auto& s : train_->scenarios) tw->add_scenario_dirs(s.dir);
    for (const auto& r : train_->scenario_refs) *tw->add_scenarios() = r;
    *tw->mutable_learner() = train_->endpoints;
    tw->set_seed(spec.seed() * 1000ULL + (++train_->worker_seq));
    m.assignment = a;
    m.assigned_at = Clock::now();
    m.env_steps = 0;
    m.episodes = 0;
    m.transitions = 0;
    log_.Event(train_->job_id, "worker " + id + " assigned " +
                                   std::to_string(train_->scenarios.size()) + " scenarios");
  }
}

void JobManager::ScheduleEval() {
  if (Scheduler::AllDone(eval_->tasks)) return CompleteEval();
  auto job = store_->GetJob(eval_->job_id);
  if (!job.ok()) return;
  const size_t want = Scheduler::WorkersWanted(job->eval().workers(), members_.all());
  for (const auto& [id, index] :
       Scheduler::PickEvalTasks(eval_->tasks, members_.all(), eval_->job_id, want)) {
    EvalTaskState& next = eval_->tasks[index];
    mtc::v1::Assignment a = NewAssignment(eval_->job_id);
    auto* ew = a.mutable_eval();
    *ew->mutable_spec() = job->eval();
    if (auto st = AttachContent(&next.task); !st.ok()) {
      return FinishJob(mtc::v1::JOB_STATE_FAILED,
                       "evaluation task " + next.task.task_key() + ": " + st.message());
    }
    *ew->add_tasks() = next.task;
    next.member = id;
    members_.Find(id)->assignment = a;
  }
}

std::string JobManager::ContentId(const std::string& path) const {
  const fs::path rel = fs::path(path).lexically_relative(options_.home);
  if (!rel.empty() && rel.native().rfind("..", 0) != 0) return rel.string();
  return fs::path(path).filename().string();
}

Status JobManager::AttachContent(mtc::v1::EvalTask* task) {
  // Described at every assignment (a stat per file; hashed only when the
  // file changed), so a retried task names the file as it is now.
  if (!task->scenario_dir().empty()) {
    auto ref = content_.Scenario(task->scenario_id(), task->scenario_dir());
    if (!ref.ok()) return ref.status();
    *task->mutable_scenario() = std::move(ref).value();
  }
  if (!task->policy_path().empty()) {
    auto ref = content_.File("policy", ContentId(task->policy_path()), task->policy_path());
    if (!ref.ok()) return ref.status();
    *task->mutable_policy() = std::move(ref).value();
  }
  return Status::Ok();
}

}  // namespace mtc::server
