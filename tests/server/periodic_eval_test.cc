// A train job's periodic evaluation (server/periodic_eval.h) on plain data:
// which snapshot is evaluated when, TL's reference once per job, and safe
// model selection of the best snapshot from hand-made results. The Server
// side (assignments, events, the "best" artifact) is server_test.cc's.
#include "server/periodic_eval.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

namespace {

using mtc::server::PeriodicEval;
using mtc::server::ResolvedScenario;

mtc::v1::TrainSpec Spec() {
  mtc::v1::TrainSpec s;
  s.set_seed(7);
  s.add_penetrations(1.0);
  return s;
}

std::vector<ResolvedScenario> Scenarios() {
  return {{"i1", "/c/i1", mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION},
          {"r1", "/c/r1", mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT}};
}

std::string Snapshot(uint64_t updates) {
  char name[64];
  std::snprintf(name, sizeof(name), "/a/snapshots/policy-%010llu.pb",
                static_cast<unsigned long long>(updates));
  return name;
}

// One episode per scenario of `method` with the figures given.
void Add(std::vector<mtc::v1::EpisodeMetrics>* results, const std::string& method,
         double throughput_e3, double wait_s, double collisions) {
  for (const auto& s : Scenarios()) {
    mtc::v1::EpisodeMetrics m;
    m.set_method(method);
    m.set_scenario_id(s.id);
    m.set_category(s.category);
    m.set_penetration(method == "tl@periodic" ? 0.0 : 1.0);
    m.set_seed(7);
    m.set_throughput_rate(throughput_e3 / 1e3);
    m.set_avg_wait_s(wait_s);
    m.set_collisions_per_1000(collisions);
    results->push_back(m);
  }
}

TEST(PeriodicEval, EvaluatesTheNewestSnapshotOnceAndPlansTlOnce) {
  PeriodicEval p;
  EXPECT_FALSE(p.Offer(Snapshot(100)));  // off: no evaluation set
  p.set_scenarios(Scenarios());
  ASSERT_TRUE(p.on());
  EXPECT_FALSE(p.Due());
  EXPECT_TRUE(p.Offer(Snapshot(100)));
  EXPECT_FALSE(p.Offer(Snapshot(100)));  // the same one again
  ASSERT_TRUE(p.Due());
  ASSERT_TRUE(p.NeedsTl());
  p.Start(Spec(), /*with_tl=*/true);
  EXPECT_EQ(p.updates(), 100u);
  ASSERT_EQ(p.tasks().size(), 4u);  // 2 scenarios x 1 penetration, and TL on each
  EXPECT_EQ(p.tasks()[0].label, "policy@100");
  EXPECT_EQ(p.tasks()[3].label, "tl@periodic");
  EXPECT_FALSE(p.NeedsTl());
  // A newer snapshot while one is in flight waits for it.
  EXPECT_TRUE(p.Offer(Snapshot(200)));
  EXPECT_FALSE(p.Due());
  std::vector<mtc::v1::EpisodeMetrics> results;
  Add(&results, "policy@100", 20, 30, 10);
  Add(&results, "tl@periodic", 22, 20, 8);
  p.Finish(results);
  EXPECT_FALSE(p.in_flight());
  // The next is the newest snapshot, without TL.
  ASSERT_TRUE(p.Due());
  p.Start(Spec(), /*with_tl=*/true);
  EXPECT_EQ(p.updates(), 200u);
  EXPECT_EQ(p.tasks().size(), 2u);
  p.Finish(results);
  EXPECT_FALSE(p.Due());  // 200 evaluated; nothing newer
  // The final policy is evaluated when it is newer than every snapshot.
  p.OfferFinal("/a/policy.pb", 150);
  EXPECT_FALSE(p.Due());
  p.OfferFinal("/a/policy.pb", 250);
  EXPECT_TRUE(p.Due());
}

TEST(PeriodicEval, KeepsTheSafestThenFastestSnapshotAgainstTl) {
  PeriodicEval p;
  p.set_scenarios(Scenarios());
  std::vector<mtc::v1::EpisodeMetrics> results;
  Add(&results, "tl@periodic", 22, 20, 8);
  auto evaluate = [&](uint64_t updates, double thr, double wait, double coll) {
    EXPECT_TRUE(p.Offer(Snapshot(updates)));
    p.Start(Spec(), /*with_tl=*/false);
    Add(&results, "policy@" + std::to_string(updates), thr, wait, coll);
    return p.Finish(results);
  };
  // Less safe than TL: tier 0, yet the best so far (the first).
  auto v = evaluate(100, 25, 15, 12);
  ASSERT_TRUE(v.all.has_value());
  ASSERT_TRUE(v.tl.has_value());
  EXPECT_EQ(v.policy, Snapshot(100));
  EXPECT_EQ(v.tier, 0);
  EXPECT_TRUE(v.better);
  p.Keep(v);
  // More collisions still: not better.
  v = evaluate(200, 30, 10, 14);
  EXPECT_EQ(v.tier, 0);
  EXPECT_FALSE(v.better);
  // As safe as TL though slower: tier 1 beats any tier 0.
  v = evaluate(300, 18, 25, 8);
  EXPECT_EQ(v.tier, 1);
  EXPECT_TRUE(v.better);
  p.Keep(v);
  // Beats TL on all three: tier 2.
  v = evaluate(400, 23, 19, 7);
  EXPECT_EQ(v.tier, 2);
  EXPECT_TRUE(v.better);
  p.Keep(v);
  // Tier 2 again but slower: not better.
  v = evaluate(500, 22.5, 18, 6);
  EXPECT_EQ(v.tier, 2);
  EXPECT_FALSE(v.better);
}

TEST(PeriodicEval, AnEvaluationWithoutASuccessfulEpisodeHasNoVerdict) {
  PeriodicEval p;
  p.set_scenarios(Scenarios());
  ASSERT_TRUE(p.Offer(Snapshot(100)));
  p.Start(Spec(), /*with_tl=*/false);
  std::vector<mtc::v1::EpisodeMetrics> results;
  Add(&results, "policy@100", 20, 30, 10);
  for (auto& m : results) m.set_failed(true);
  const auto v = p.Finish(results);
  EXPECT_FALSE(v.all.has_value());
  EXPECT_FALSE(v.better);
  EXPECT_EQ(v.episodes, 2u);
  EXPECT_FALSE(p.has_best());
  EXPECT_FALSE(p.Due());  // evaluated (and not retried)
}

TEST(PeriodicEval, AResumedJobKeepsItsBestAndWhatItEvaluated) {
  std::vector<mtc::v1::EpisodeMetrics> stored;
  Add(&stored, "tl@periodic", 22, 20, 8);
  Add(&stored, "policy@300", 23, 19, 7);  // tier 2
  PeriodicEval p;
  p.set_scenarios(Scenarios());
  p.Restore(stored);
  EXPECT_TRUE(p.has_best());
  // Snapshots up to 300 were evaluated before the restart.
  EXPECT_TRUE(p.Offer(Snapshot(300)));
  EXPECT_FALSE(p.Due());
  EXPECT_TRUE(p.Offer(Snapshot(400)));
  ASSERT_TRUE(p.Due());
  p.Start(Spec(), /*with_tl=*/false);
  // A snapshot as good as the stored best is not better.
  Add(&stored, "policy@400", 23, 19, 7);
  const auto v = p.Finish(stored);
  EXPECT_EQ(v.tier, 2);
  EXPECT_FALSE(v.better);
}

}  // namespace
