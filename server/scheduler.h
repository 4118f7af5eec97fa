// Who gets what: the scheduling decisions of the server as functions of
// plain data (the live members, the running job's tasks) to assignments to
// make. No sockets, no store, no clocks: the Server applies the decisions
// (builds the Assignment messages, writes events); tests/server/
// scheduler_test.cc checks them on hand-made members and tasks.
//
// The rules (README "Scheduling"): one job runs at a time, oldest first,
// once its members exist (a train job a learner and a worker, an eval job a
// worker); a train job takes spec.workers workers (all, when 0); an eval job
// spreads its tasks over spec.workers workers, one task per worker at a
// time, a task that failed on a worker going to another while there is
// one; a periodic evaluation runs one episode at a time on an idle worker,
// else on one borrowed from training, which goes back to training when the
// episode is done (it is idle again, and the train job takes idle workers).
// Thread-safe (pure).
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "mtc/v1/cluster.pb.h"
#include "server/job_runs.h"
#include "server/members.h"

namespace mtc::server {

class Scheduler {
 public:
  using Map = Members::Map;

  // Whether a queued job of `kind` ("train" or "eval") can start now: idle
  // members of the roles it needs exist.
  static bool CanStart(const std::string& kind, const Map& members);

  // The idle learner a train job's learner assignment goes to; nullopt when
  // none is idle.
  static std::optional<std::string> PickLearner(const Map& members);

  // How many workers a job wants: `spec_workers`, or every member when 0.
  static size_t WorkersWanted(uint32_t spec_workers, const Map& members);
  // Idle workers to give a training assignment of `job_id`, so that it has
  // `want` (those training it already count), in member order.
  static std::vector<std::string> PickTrainWorkers(const Map& members, const std::string& job_id,
                                                   size_t want);

  // A live worker the task has not failed on.
  static bool WorkerBesides(const EvalTaskState& t, const Map& members);
  // (member, index into `tasks`) pairs: which idle worker runs which
  // pending task of eval job `job_id`, at most `want` members busy with the
  // job in all, in member order; a task that failed on a member goes to
  // another while WorkerBesides.
  static std::vector<std::pair<std::string, size_t>> PickEvalTasks(
      const std::vector<EvalTaskState>& tasks, const Map& members, const std::string& job_id,
      size_t want);

  // The periodic evaluation's next task (index into `tasks`): the first not
  // done, or nullopt while one runs (one episode at a time) or none is left.
  static std::optional<size_t> NextPeriodicTask(const std::vector<EvalTaskState>& tasks);
  // The worker a periodic episode of train job `job_id` runs on: an idle
  // worker, else the last member (in member order) training the job,
  // borrowed (`borrowed` true: its training assignment is replaced).
  struct PeriodicWorker {
    std::string member;
    bool borrowed = false;
  };
  static std::optional<PeriodicWorker> PickPeriodicWorker(const Map& members,
                                                          const std::string& job_id);

  // The tasks `a` (an evaluation assignment) names, back to pending: its
  // member was lost or released it. Returns how many were named.
  static size_t Unassign(std::vector<EvalTaskState>& tasks, const mtc::v1::Assignment& a);
  // Marks the task `key` done; true when every task is done (and there is one).
  static bool MarkDone(std::vector<EvalTaskState>& tasks, const std::string& key);
  static bool AllDone(const std::vector<EvalTaskState>& tasks);
};

}  // namespace mtc::server
