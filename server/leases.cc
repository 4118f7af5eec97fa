// Leases and liveness: the learner's view of its workers' leases, when a
// worker sees its training assignment, workers following a restarted
// learner, and what becomes of the work of a member that is lost (missed
// heartbeats, its process exited). Same thread rules as the rest of Server.
#include <spdlog/spdlog.h>

#include "server/jobs.h"

namespace mtc::server {

using Clock = std::chrono::steady_clock;

void JobManager::UpdateLeases() {
  if (!train_ || train_->learner.empty()) return;
  Member* learner = members_.Find(train_->learner);
  if (!learner || !learner->assignment || !learner->assignment->has_learn()) return;
  auto* learn = learner->assignment->mutable_learn();
  google::protobuf::RepeatedPtrField<mtc::v1::WorkerLease> want;
  for (const auto& [id, m] : members_.all()) {
    if (m.role == mtc::v1::MEMBER_ROLE_WORKER && m.assignment &&
        m.assignment->job_id() == train_->job_id && m.assignment->has_train()) {
      auto* l = want.Add();
      l->set_member_id(id);
      l->set_assignment_id(m.assignment->assignment_id());
    }
  }
  bool same = want.size() == learn->leases_size();
  for (int i = 0; same && i < want.size(); ++i) {
    same = want[i].member_id() == learn->leases(i).member_id() &&
           want[i].assignment_id() == learn->leases(i).assignment_id();
  }
  if (!same) *learn->mutable_leases() = std::move(want);
}

bool JobManager::LeaseVisible(const Member& m) const {
  if (!m.assignment || !m.assignment->has_train() || !train_ ||
      train_->job_id != m.assignment->job_id()) {
    return true;
  }
  const Member* learner = members_.Find(train_->learner);
  return !learner || learner->last_heartbeat > m.assigned_at;
}

void JobManager::FollowLearner(TrainRun& train, const mtc::v1::LearnerEndpoints& endpoints) {
  // Workers of an earlier learner incarnation follow the new endpoints
  // under a new assignment (lease); their step counts so far are kept.
  const auto now = Clock::now();
  for (auto& [id, w] : members_.all()) {
    if (w.role == mtc::v1::MEMBER_ROLE_WORKER && w.assignment &&
        w.assignment->job_id() == train.job_id && w.assignment->has_train()) {
      *w.assignment->mutable_train()->mutable_learner() = endpoints;
      w.assignment->set_assignment_id(members_.NewAssignmentId());
      w.assigned_at = now;
      train.env_steps_done += w.env_steps;
      w.env_steps = w.episodes = w.transitions = 0;
    }
  }
}

void JobManager::ExpireMembers() {
  for (Member& dead : members_.Expire(Clock::now())) {
    spdlog::warn("member {} missed {} heartbeats: declared dead", dead.id, options_.liveness);
    MemberLost(dead, "missed heartbeats");
  }
}

void JobManager::MemberLost(Member& m, const std::string& why) {
  if (!m.assignment) return;
  mtc::v1::Assignment a = *m.assignment;
  m.assignment.reset();
  if (!Running(a.job_id())) return;
  if (a.has_learn() && train_) return LearnerLost(m, a, why);
  if (a.has_train() && train_) {
    train_->env_steps_done += m.env_steps;
    log_.Event(a.job_id(), "worker " + m.id + " lost (" + why + "); assignment " +
                               a.assignment_id() + " had reported " +
                               std::to_string(m.transitions) +
                               " transitions produced; its share goes to another worker");
  } else if (a.has_eval()) {
    Scheduler::Unassign(train_ ? train_->periodic.tasks() : eval_->tasks, a);
    log_.Event(a.job_id(), "worker " + m.id + " lost (" + why + "); its episodes are reassigned");
  }
}

void JobManager::LearnerLost(const Member& m, const mtc::v1::Assignment& a, const std::string& why) {
  train_->learner.clear();
  train_->learner_ready = false;
  if (train_->finishing) {
    bool has_policy = artifacts_.FinalPolicy(a.job_id()).has_value();
    FinishJob(has_policy ? mtc::v1::JOB_STATE_SUCCEEDED : mtc::v1::JOB_STATE_FAILED,
              has_policy ? "learner lost while finishing; last policy kept"
                         : "learner lost while finishing, no policy written");
    return;
  }
  if (++train_->learner_restarts > options_.max_learner_restarts) {
    FinishJob(mtc::v1::JOB_STATE_FAILED, "learner " + m.id + " lost (" + why + ") too often");
    return;
  }
  log_.Event(a.job_id(), "learner " + m.id + " lost (" + why + "); restarting from last checkpoint");
}

}  // namespace mtc::server
