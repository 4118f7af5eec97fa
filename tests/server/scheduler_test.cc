// The scheduler's decisions (server/scheduler.h) on plain data: members and
// tasks made by hand, no sockets, no store, no clocks. The Server applies
// these decisions; server_test.cc and the e2e tests check it does over real
// sockets.
#include "server/scheduler.h"

#include <gtest/gtest.h>

#include <string>
#include <utility>
#include <vector>

namespace {

using mtc::server::EvalTaskState;
using mtc::server::Member;
using mtc::server::Members;
using mtc::server::Scheduler;
using Picks = std::vector<std::pair<std::string, size_t>>;

void Add(Members::Map& m, const std::string& id,
         mtc::v1::MemberRole role = mtc::v1::MEMBER_ROLE_WORKER) {
  Member member;
  member.id = id;
  member.role = role;
  m[id] = member;
}

mtc::v1::Assignment TrainAssignment(const std::string& job) {
  mtc::v1::Assignment a;
  a.set_job_id(job);
  a.set_assignment_id("a-train-" + job);
  a.mutable_train();
  return a;
}

mtc::v1::Assignment LearnAssignment(const std::string& job) {
  mtc::v1::Assignment a;
  a.set_job_id(job);
  a.mutable_learn();
  return a;
}

mtc::v1::Assignment EvalAssignment(const std::string& job, const EvalTaskState& t) {
  mtc::v1::Assignment a;
  a.set_job_id(job);
  *a.mutable_eval()->add_tasks() = t.task;
  return a;
}

std::vector<EvalTaskState> Tasks(size_t n, const std::string& prefix = "s|tl|1.00|") {
  std::vector<EvalTaskState> tasks(n);
  for (size_t i = 0; i < n; ++i) tasks[i].task.set_task_key(prefix + std::to_string(i));
  return tasks;
}

// What the Server does with a pick: the task runs on the member.
void Apply(const Picks& picks, const std::string& job, std::vector<EvalTaskState>& tasks,
           Members::Map& members) {
  for (const auto& [id, i] : picks) {
    tasks[i].member = id;
    members[id].assignment = EvalAssignment(job, tasks[i]);
  }
}

// What the Server does when a member releases (or loses) its eval task.
void Release(const std::string& id, std::vector<EvalTaskState>& tasks, Members::Map& members,
             bool done) {
  const mtc::v1::Assignment a = *members[id].assignment;
  members[id].assignment.reset();
  EXPECT_EQ(Scheduler::Unassign(tasks, a), 1u);
  if (done) Scheduler::MarkDone(tasks, a.eval().tasks(0).task_key());
}

TEST(Scheduler, ATrainJobAndAnEvalJobShareTwoWorkers) {
  Members::Map members;
  Add(members, "l1", mtc::v1::MEMBER_ROLE_LEARNER);
  Add(members, "w1");
  Add(members, "w2");
  // The train job takes the learner and, with spec.workers 0, every worker.
  ASSERT_TRUE(Scheduler::CanStart("train", members));
  EXPECT_EQ(Scheduler::PickLearner(members), "l1");
  members["l1"].assignment = LearnAssignment("t");
  EXPECT_EQ(Scheduler::PickLearner(members), std::nullopt);
  const size_t want = Scheduler::WorkersWanted(0, members);
  EXPECT_EQ(want, 3u);
  EXPECT_EQ(Scheduler::PickTrainWorkers(members, "t", 1), std::vector<std::string>{"w1"});
  const auto train_workers = Scheduler::PickTrainWorkers(members, "t", want);
  ASSERT_EQ(train_workers, (std::vector<std::string>{"w1", "w2"}));
  for (const auto& id : train_workers) members[id].assignment = TrainAssignment("t");
  EXPECT_TRUE(Scheduler::PickTrainWorkers(members, "t", want).empty());
  // While they train, the eval job cannot start: no idle worker.
  EXPECT_FALSE(Scheduler::CanStart("eval", members));
  // The train job ends (its assignments withdrawn): the eval job gets both.
  for (auto& [id, m] : members) m.assignment.reset();
  ASSERT_TRUE(Scheduler::CanStart("eval", members));
  auto tasks = Tasks(3);
  // spec.workers 1: one of the two.
  EXPECT_EQ(Scheduler::PickEvalTasks(tasks, members, "e", 1), (Picks{{"w1", 0}}));
  const Picks first = Scheduler::PickEvalTasks(tasks, members, "e", 3);
  ASSERT_EQ(first, (Picks{{"w1", 0}, {"w2", 1}}));  // one task per worker, the learner none
  Apply(first, "e", tasks, members);
  EXPECT_TRUE(Scheduler::PickEvalTasks(tasks, members, "e", 3).empty());
  // w1 finishes its task and takes the last one.
  Release("w1", tasks, members, /*done=*/true);
  EXPECT_EQ(Scheduler::PickEvalTasks(tasks, members, "e", 3), (Picks{{"w1", 2}}));
  Apply({{"w1", 2}}, "e", tasks, members);
  Release("w2", tasks, members, true);
  EXPECT_FALSE(Scheduler::AllDone(tasks));
  EXPECT_TRUE(Scheduler::PickEvalTasks(tasks, members, "e", 3).empty());  // nothing pending
  Release("w1", tasks, members, true);
  EXPECT_TRUE(Scheduler::AllDone(tasks));
}

TEST(Scheduler, StartsAJobOnlyWhenItsMembersAreIdle) {
  Members::Map members;
  EXPECT_FALSE(Scheduler::CanStart("eval", members));
  Add(members, "w1");
  EXPECT_TRUE(Scheduler::CanStart("eval", members));
  EXPECT_FALSE(Scheduler::CanStart("train", members));  // no learner
  Add(members, "l1", mtc::v1::MEMBER_ROLE_LEARNER);
  EXPECT_TRUE(Scheduler::CanStart("train", members));
  members["l1"].assignment = LearnAssignment("t0");
  EXPECT_FALSE(Scheduler::CanStart("train", members));  // the learner is busy
}

TEST(Scheduler, APeriodicEvaluationBorrowsOneWorkerAndGivesItBack) {
  Members::Map members;
  Add(members, "l1", mtc::v1::MEMBER_ROLE_LEARNER);
  Add(members, "w1");
  Add(members, "w2");
  members["l1"].assignment = LearnAssignment("t");
  for (const char* id : {"w1", "w2"}) members[id].assignment = TrainAssignment("t");
  auto periodic = Tasks(2, "periodic|100|s|1.00|");
  ASSERT_EQ(Scheduler::NextPeriodicTask(periodic), 0u);
  // No idle worker: the last one training the job is borrowed.
  const auto pick = Scheduler::PickPeriodicWorker(members, "t");
  ASSERT_TRUE(pick.has_value());
  EXPECT_EQ(pick->member, "w2");
  EXPECT_TRUE(pick->borrowed);
  Apply({{"w2", 0}}, "t", periodic, members);
  // One episode at a time; training keeps w1 and does not take w2 back yet.
  EXPECT_EQ(Scheduler::NextPeriodicTask(periodic), std::nullopt);
  EXPECT_TRUE(Scheduler::PickTrainWorkers(members, "t", 2).empty());
  // The episode is done: w2 is idle and goes back to training.
  Release("w2", periodic, members, true);
  EXPECT_EQ(Scheduler::PickTrainWorkers(members, "t", 2), std::vector<std::string>{"w2"});
  // The next episode: an idle worker goes before a borrowed one.
  EXPECT_EQ(Scheduler::NextPeriodicTask(periodic), 1u);
  const auto idle = Scheduler::PickPeriodicWorker(members, "t");
  ASSERT_TRUE(idle.has_value());
  EXPECT_EQ(idle->member, "w2");
  EXPECT_FALSE(idle->borrowed);
  // With nobody to borrow (no worker training this job) there is no pick.
  members["w2"].assignment = TrainAssignment("other");
  members["w1"].assignment = TrainAssignment("other");
  EXPECT_EQ(Scheduler::PickPeriodicWorker(members, "t"), std::nullopt);
}

TEST(Scheduler, TheTaskOfAMemberLostMidTaskGoesToAnotherWorker) {
  Members::Map members;
  Add(members, "w1");
  Add(members, "w2");
  auto tasks = Tasks(2);
  Apply(Scheduler::PickEvalTasks(tasks, members, "e", 2), "e", tasks, members);
  ASSERT_EQ(tasks[0].member, "w1");
  ASSERT_EQ(tasks[1].member, "w2");
  // w1 is lost mid-task (declared dead: out of the registry).
  const mtc::v1::Assignment lost = *members["w1"].assignment;
  members.erase("w1");
  EXPECT_EQ(Scheduler::Unassign(tasks, lost), 1u);
  EXPECT_TRUE(tasks[0].member.empty());
  EXPECT_FALSE(tasks[0].done);
  EXPECT_TRUE(Scheduler::PickEvalTasks(tasks, members, "e", 2).empty());  // w2 is busy
  // A new worker registers and takes the lost task.
  Add(members, "w3");
  EXPECT_EQ(Scheduler::PickEvalTasks(tasks, members, "e", 2), (Picks{{"w3", 0}}));
  // A training worker lost mid-assignment is replaced the same way.
  Members::Map train;
  Add(train, "w1");
  Add(train, "w2");
  for (const auto& id : Scheduler::PickTrainWorkers(train, "t", 2)) {
    train[id].assignment = TrainAssignment("t");
  }
  train.erase("w1");
  EXPECT_TRUE(Scheduler::PickTrainWorkers(train, "t", 2).empty());
  Add(train, "w4");
  EXPECT_EQ(Scheduler::PickTrainWorkers(train, "t", 2), std::vector<std::string>{"w4"});
}

TEST(Scheduler, AFailedTaskFailsOverToAnotherWorker) {
  Members::Map members;
  Add(members, "w1");
  Add(members, "w2");
  auto tasks = Tasks(2);
  tasks[0].failed_on.insert("w1");
  // w1 takes the other task; the one that failed on it goes to w2.
  EXPECT_TRUE(Scheduler::WorkerBesides(tasks[0], members));
  EXPECT_EQ(Scheduler::PickEvalTasks(tasks, members, "e", 2), (Picks{{"w1", 1}, {"w2", 0}}));
  // Alone, w1 does not take it again while w2 is there (busy or not) ...
  auto one = Tasks(1);
  one[0].failed_on.insert("w1");
  members["w2"].assignment = TrainAssignment("other");
  EXPECT_TRUE(Scheduler::PickEvalTasks(one, members, "e", 2).empty());
  // ... but when no worker it has not failed on is left, it is retried there.
  members.erase("w2");
  EXPECT_FALSE(Scheduler::WorkerBesides(one[0], members));
  EXPECT_EQ(Scheduler::PickEvalTasks(one, members, "e", 2), (Picks{{"w1", 0}}));
  // Failed on every worker: the first idle one retries it.
  Add(members, "w2");
  one[0].failed_on.insert("w2");
  EXPECT_EQ(Scheduler::PickEvalTasks(one, members, "e", 2), (Picks{{"w1", 0}}));
}

TEST(Scheduler, MarkDoneSaysWhenEveryTaskIsDone) {
  std::vector<EvalTaskState> none;
  EXPECT_FALSE(Scheduler::MarkDone(none, "x"));
  EXPECT_TRUE(Scheduler::AllDone(none));
  auto tasks = Tasks(2);
  EXPECT_FALSE(Scheduler::MarkDone(tasks, tasks[0].task.task_key()));
  EXPECT_FALSE(Scheduler::MarkDone(tasks, "not a key"));
  EXPECT_TRUE(Scheduler::MarkDone(tasks, tasks[1].task.task_key()));
}

}  // namespace
