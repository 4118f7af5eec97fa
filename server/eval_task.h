// The running state of one evaluation task (of an eval job or of a train
// job's periodic evaluation). Plain data.
#pragma once

#include <cstdint>
#include <set>
#include <string>
#include <vector>

#include "mtc/v1/cluster.pb.h"
#include "server/eval_plan.h"

namespace mtc::server {

// One evaluation task (of an eval job or of a periodic evaluation).
struct EvalTaskState {
  mtc::v1::EvalTask task;
  std::string member;  // running on, empty when pending
  uint32_t attempts = 0;
  bool done = false;
  std::string label;  // the method as the results name it
  std::set<std::string> failed_on;  // members whose attempt failed: others go first
};

// Appends planned tasks as pending task states.
inline void AddTasks(std::vector<PlannedTask> planned, std::vector<EvalTaskState>* tasks) {
  for (auto& p : planned) {
    EvalTaskState t;
    t.task = std::move(p.task);
    t.label = std::move(p.label);
    tasks->push_back(std::move(t));
  }
}

}  // namespace mtc::server
