#include "server/scheduler.h"

namespace mtc::server {

namespace {

bool IsIdleWorker(const Member& m) {
  return m.role == mtc::v1::MEMBER_ROLE_WORKER && !m.assignment;
}

bool TrainsJob(const Member& m, const std::string& job_id) {
  return m.assignment && m.assignment->job_id() == job_id && m.assignment->has_train();
}

}  // namespace

bool Scheduler::CanStart(const std::string& kind, const Map& members) {
  size_t learners = 0, workers = 0;
  for (const auto& [id, m] : members) {
    if (m.assignment) continue;
    learners += m.role == mtc::v1::MEMBER_ROLE_LEARNER;
    workers += m.role == mtc::v1::MEMBER_ROLE_WORKER;
  }
  return workers > 0 && (kind != "train" || learners > 0);
}

std::optional<std::string> Scheduler::PickLearner(const Map& members) {
  for (const auto& [id, m] : members) {
    if (m.role == mtc::v1::MEMBER_ROLE_LEARNER && !m.assignment) return id;
  }
  return std::nullopt;
}

size_t Scheduler::WorkersWanted(uint32_t spec_workers, const Map& members) {
  return spec_workers ? spec_workers : members.size();
}

std::vector<std::string> Scheduler::PickTrainWorkers(const Map& members, const std::string& job_id,
                                                     size_t want) {
  size_t have = 0;
  for (const auto& [id, m] : members) have += TrainsJob(m, job_id);
  std::vector<std::string> picked;
  for (const auto& [id, m] : members) {
    if (have >= want) break;
    if (!IsIdleWorker(m)) continue;
    picked.push_back(id);
    ++have;
  }
  return picked;
}

bool Scheduler::WorkerBesides(const EvalTaskState& t, const Map& members) {
  for (const auto& [id, w] : members) {
    if (w.role == mtc::v1::MEMBER_ROLE_WORKER && !t.failed_on.count(id)) return true;
  }
  return false;
}

std::vector<std::pair<std::string, size_t>> Scheduler::PickEvalTasks(
    const std::vector<EvalTaskState>& tasks, const Map& members, const std::string& job_id,
    size_t want) {
  size_t busy = 0;
  for (const auto& [id, m] : members) {
    if (m.assignment && m.assignment->job_id() == job_id) ++busy;
  }
  std::vector<bool> taken(tasks.size());
  for (size_t i = 0; i < tasks.size(); ++i) taken[i] = !tasks[i].member.empty();
  std::vector<std::pair<std::string, size_t>> picked;
  for (const auto& [id, m] : members) {
    if (busy >= want) break;
    if (!IsIdleWorker(m)) continue;
    // A task that failed on this member goes to another one while there is
    // a worker it has not failed on.
    std::optional<size_t> next;
    bool pending = false;
    for (size_t i = 0; i < tasks.size(); ++i) {
      if (tasks[i].done || taken[i]) continue;
      pending = true;
      if (tasks[i].failed_on.count(id) && WorkerBesides(tasks[i], members)) continue;
      next = i;
      break;
    }
    if (!pending) break;
    if (!next) continue;
    taken[*next] = true;
    picked.emplace_back(id, *next);
    ++busy;
  }
  return picked;
}

std::optional<size_t> Scheduler::NextPeriodicTask(const std::vector<EvalTaskState>& tasks) {
  std::optional<size_t> next;
  for (size_t i = 0; i < tasks.size(); ++i) {
    if (!tasks[i].member.empty()) return std::nullopt;  // one episode at a time, on one worker
    if (!tasks[i].done && !next) next = i;
  }
  return next;
}

std::optional<Scheduler::PeriodicWorker> Scheduler::PickPeriodicWorker(const Map& members,
                                                                       const std::string& job_id) {
  for (const auto& [id, m] : members) {
    if (IsIdleWorker(m)) return PeriodicWorker{id, false};
  }
  for (auto it = members.rbegin(); it != members.rend(); ++it) {
    if (TrainsJob(it->second, job_id)) return PeriodicWorker{it->first, true};
  }
  return std::nullopt;
}

size_t Scheduler::Unassign(std::vector<EvalTaskState>& tasks, const mtc::v1::Assignment& a) {
  size_t named = 0;
  for (auto& t : tasks) {
    for (const auto& at : a.eval().tasks()) {
      if (t.task.task_key() != at.task_key()) continue;
      t.member.clear();
      ++named;
    }
  }
  return named;
}

bool Scheduler::MarkDone(std::vector<EvalTaskState>& tasks, const std::string& key) {
  bool all_done = !tasks.empty();
  for (auto& t : tasks) {
    if (t.task.task_key() == key) t.done = true;
    all_done &= t.done;
  }
  return all_done;
}

bool Scheduler::AllDone(const std::vector<EvalTaskState>& tasks) {
  bool all_done = true;
  for (const auto& t : tasks) all_done &= t.done;
  return all_done;
}

}  // namespace mtc::server
