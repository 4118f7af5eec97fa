// The evaluation plan's pure functions (server/eval_plan.h): task keys,
// periodic tasks and the train job's progress arithmetic.
#include "server/eval_plan.h"

#include <gtest/gtest.h>

#include <set>

namespace {

using mtc::server::ResolvedScenario;

mtc::v1::TrainSpec Spec() {
  mtc::v1::TrainSpec s;
  s.set_seed(13);
  s.set_episode_steps(500);
  s.add_penetrations(0.6);
  s.add_penetrations(1.0);
  s.add_penetrations(1.0);  // weights 1.0 twice in sampling
  s.mutable_env()->set_observation("conflict");
  return s;
}

std::vector<ResolvedScenario> Scenarios() {
  return {{"i1-3000", "/c/i1-3000", mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION},
          {"r1-3000", "/c/r1-3000", mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT}};
}

TEST(EvalPlan, KeysRoundTrip) {
  EXPECT_EQ(mtc::server::PenetrationKey(0.6), "0.60");
  EXPECT_EQ(mtc::server::PenetrationKey(1.0), "1.00");
  EXPECT_TRUE(mtc::server::IsPeriodicKey("periodic|250000|i1|1.00|13"));
  EXPECT_FALSE(mtc::server::IsPeriodicKey("periodic-tl|i1|13"));
  EXPECT_TRUE(mtc::server::IsPeriodicTlKey("periodic-tl|i1|13"));
  EXPECT_FALSE(mtc::server::IsPeriodicTlKey("i1|tl|0.00|13"));
  EXPECT_EQ(mtc::server::PeriodicUpdates("periodic|250000|i1|1.00|13"), 250000u);
  EXPECT_EQ(mtc::server::PeriodicUpdates("i1|notl|0.00|13"), 0u);
  EXPECT_EQ(mtc::server::SnapshotUpdates("/a/snapshots/policy-0000250000.pb"), 250000u);
  EXPECT_EQ(mtc::server::SnapshotUpdates("/a/policy.pb"), 0u);
  EXPECT_EQ(mtc::server::SnapshotUpdates("/a/best_policy.pb"), 0u);
  EXPECT_TRUE(mtc::server::IsBaseline("full-throttle"));
  EXPECT_FALSE(mtc::server::IsBaseline("policy"));
}

TEST(EvalPlan, PeriodicTasksOnePerScenarioAndDistinctPenetration) {
  auto tasks = mtc::server::PeriodicTasks(Spec(), Scenarios(), 75000, "/a/snapshots/p.pb");
  ASSERT_EQ(tasks.size(), 4u);  // 2 scenarios x {0.6, 1.0}: the duplicate 1.0 is one task
  std::set<std::string> keys;
  for (const auto& t : tasks) {
    keys.insert(t.task.task_key());
    EXPECT_EQ(t.task.method(), "policy");
    EXPECT_EQ(t.task.seed(), 13u);
    EXPECT_EQ(t.task.horizon_steps(), 500u);
    EXPECT_EQ(t.task.policy_path(), "/a/snapshots/p.pb");
    EXPECT_EQ(t.task.env().observation(), "conflict");
    EXPECT_EQ(t.label, "policy@75000");
    EXPECT_EQ(mtc::server::PeriodicUpdates(t.task.task_key()), 75000u);
  }
  EXPECT_EQ(keys.size(), tasks.size());  // unique keys
  EXPECT_TRUE(keys.count("periodic|75000|r1-3000|0.60|13"));
  // No penetration in the spec: 100 % RV.
  mtc::v1::TrainSpec bare;
  auto one = mtc::server::PeriodicTasks(bare, Scenarios(), 1, "p");
  ASSERT_EQ(one.size(), 2u);
  EXPECT_DOUBLE_EQ(one[0].task.penetration(), 1.0);
  EXPECT_EQ(one[0].task.horizon_steps(), 1000u);
}

TEST(EvalPlan, TlReferenceTasks) {
  auto tl = mtc::server::PeriodicTlTasks(Spec(), Scenarios());
  ASSERT_EQ(tl.size(), 2u);
  EXPECT_EQ(tl[0].task.method(), "tl");
  EXPECT_EQ(tl[0].task.penetration(), 0.0);
  EXPECT_EQ(tl[0].task.task_key(), "periodic-tl|i1-3000|13");
  EXPECT_EQ(tl[0].label, mtc::server::kPeriodicTlMethod);
  EXPECT_TRUE(tl[0].task.policy_path().empty());
}

TEST(EvalPlan, SpreadKeepsBothEndsOfTheList) {
  std::vector<ResolvedScenario> all;
  for (int i = 0; i < 20; ++i) all.push_back({"s" + std::to_string(100 + i), "", {}});
  auto few = mtc::server::Spread(all, 8);
  ASSERT_EQ(few.size(), 8u);
  EXPECT_EQ(few.front().id, "s100");
  EXPECT_GE(few.back().id, "s117");
  EXPECT_EQ(mtc::server::Spread(Scenarios(), 8).size(), 2u);
  mtc::v1::TrainSpec s;
  EXPECT_EQ(mtc::server::PeriodicSelector(s).split(), "test");
  s.mutable_eval_scenarios()->add_ids("x");
  EXPECT_TRUE(mtc::server::PeriodicSelector(s).split().empty());
}

TEST(EvalPlan, ProgressIsTheLargestShareOfAnyBudget) {
  mtc::v1::TrainSpec s;
  s.set_max_updates(1000);
  auto p = mtc::server::TrainProgressOf(s, 250, 0, 10, 50);
  EXPECT_DOUBLE_EQ(p.progress, 0.25);
  EXPECT_DOUBLE_EQ(p.eta_s, 15.0);  // 750 updates at 50/s
  s.set_max_wall_s(40);
  p = mtc::server::TrainProgressOf(s, 250, 0, 30, 50);
  EXPECT_DOUBLE_EQ(p.progress, 0.75);  // the wall budget is further along
  EXPECT_DOUBLE_EQ(p.eta_s, 10.0);     // and ends first
  s.set_max_env_steps(100);
  p = mtc::server::TrainProgressOf(s, 250, 500, 30, 50);
  EXPECT_DOUBLE_EQ(p.progress, 1.0);  // clamped
  // Past every budget: no negative ETA.
  mtc::v1::TrainSpec w;
  w.set_max_wall_s(10);
  p = mtc::server::TrainProgressOf(w, 0, 0, 25, 0);
  EXPECT_DOUBLE_EQ(p.progress, 1.0);
  EXPECT_DOUBLE_EQ(p.eta_s, 0.0);
}

}  // namespace
