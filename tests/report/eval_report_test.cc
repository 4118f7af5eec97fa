#include "report/eval_report.h"

#include "common/proto_json.h"

#include <gtest/gtest.h>

#include <cmath>

namespace {

mtc::v1::EpisodeMetrics Ep(const std::string& scenario, mtc::v1::TopologyCategory cat,
                           const std::string& method, double pen, double thr, double wait,
                           double col, bool failed = false) {
  mtc::v1::EpisodeMetrics e;
  e.set_scenario_id(scenario);
  e.set_category(cat);
  e.set_method(method);
  e.set_penetration(pen);
  e.set_throughput_rate(thr);
  e.set_avg_wait_s(wait);
  e.set_collisions_per_1000(col);
  e.set_failed(failed);
  return e;
}

TEST(EvalReport, MeansPerMethodPenetrationAndSubset) {
  using mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION;
  using mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT;
  std::vector<mtc::v1::EpisodeMetrics> eps = {
      Ep("i1", TOPOLOGY_CATEGORY_INTERSECTION, "tl", 0, 0.010, 100, 0),
      Ep("r1", TOPOLOGY_CATEGORY_ROUNDABOUT, "tl", 0, 0.020, 300, 2),
      Ep("i1", TOPOLOGY_CATEGORY_INTERSECTION, "policy", 1.0, 0.004, 50, 1),
      Ep("r1", TOPOLOGY_CATEGORY_ROUNDABOUT, "policy", 1.0, 0.999, 999, 9, /*failed=*/true),
      Ep("i1", TOPOLOGY_CATEGORY_INTERSECTION, "notl", 0, 0.001, 500, 4),
  };
  auto rows = mtc::AggregateRows(eps);
  // notl: all + intersection; tl: all + int + rb; policy: all + int + rb
  // (the failed episode left out of the means, its cell counted 0/1).
  ASSERT_EQ(rows.size(), 8u);
  EXPECT_EQ(rows[0].method(), "notl");
  EXPECT_EQ(rows[2].method(), "tl");
  EXPECT_EQ(rows[2].subset(), "all");
  EXPECT_NEAR(rows[2].throughput_rate_e3(), 15.0, 1e-9);
  EXPECT_NEAR(rows[2].avg_wait_s(), 200.0, 1e-9);
  EXPECT_NEAR(rows[2].collisions_per_1000(), 1.0, 1e-9);
  EXPECT_EQ(rows[2].episodes(), 2u);
  EXPECT_EQ(rows[4].subset(), "roundabout");
  EXPECT_NEAR(rows[4].avg_wait_s(), 300.0, 1e-9);
  EXPECT_EQ(rows[5].method(), "policy");
  EXPECT_EQ(rows[5].episodes(), 1u);
  EXPECT_EQ(rows[5].episodes_failed(), 1u);
  EXPECT_NEAR(rows[5].throughput_rate_e3(), 4.0, 1e-9);
  EXPECT_EQ(rows[7].subset(), "roundabout");
  EXPECT_EQ(rows[7].episodes(), 0u);
  EXPECT_EQ(rows[7].episodes_failed(), 1u);

  mtc::v1::EvalReport report;
  for (auto& e : eps) *report.add_episodes() = e;
  mtc::FillRows(&report);
  std::string md = mtc::FormatMarkdown(report, true);
  EXPECT_NE(
      md.find(
          "| tl | 0 | 2/2 | 15.00 | 200.00 | 1.0 | 0.0 | 10.00 | 100.00 | 0.0 | 0.0 | 20.00 | 300.00 "
          "| 2.0 | 0.0 |"),
      std::string::npos)
      << md;
  EXPECT_NE(md.find("failed"), std::string::npos);
  std::string csv = mtc::FormatCsv(report);
  EXPECT_NE(csv.find("policy,1.00,intersection,4.0000,50.000,1.000,1"), std::string::npos) << csv;
}

// A partial evaluation (one of its two policy episodes failed) shows
// episodes n/N in every table: Markdown, CSV, JSON; a partial report says so.
TEST(EvalReport, RvInvolvedCollisionsBesideEveryCollisionCount) {
  using mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION;
  using mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT;
  std::vector<mtc::v1::EpisodeMetrics> eps = {
      Ep("i1", TOPOLOGY_CATEGORY_INTERSECTION, "policy", 0.5, 0.010, 10, 4),
      Ep("r1", TOPOLOGY_CATEGORY_ROUNDABOUT, "policy", 0.5, 0.020, 20, 6),
  };
  eps[0].set_rv_collisions_per_1000(1.0);  // 3 of the 4 between humans
  eps[1].set_rv_collisions_per_1000(3.0);
  eps[1].set_collisions(2);
  eps[1].set_collisions_junction_foe(1);
  eps[1].set_collisions_same_lane(1);
  eps[1].set_collisions_rv_hv(1);
  eps[1].set_collisions_hv_hv(1);
  eps[1].set_safety("shield");
  eps[1].set_shield_interventions(17);
  auto rows = mtc::AggregateRows(eps);
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_NEAR(rows[0].rv_collisions_per_1000(), 2.0, 1e-9);  // all
  EXPECT_NEAR(rows[0].collisions_per_1000(), 5.0, 1e-9);
  EXPECT_NEAR(rows[1].rv_collisions_per_1000(), 1.0, 1e-9);  // intersection
  EXPECT_NEAR(rows[2].rv_collisions_per_1000(), 3.0, 1e-9);  // roundabout
  mtc::v1::EvalReport report;
  for (auto& e : eps) *report.add_episodes() = e;
  mtc::FillRows(&report);
  const std::string md = mtc::FormatMarkdown(report, true);
  EXPECT_NE(md.find("All: RV coll/1000"), std::string::npos) << md;
  EXPECT_NE(md.find("| 5.0 | 2.0 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| 3.0 | 1/1/0/0/0 | 0/1/1 | shield |"), std::string::npos) << md;
  const std::string csv = mtc::FormatCsv(report);
  EXPECT_NE(csv.find(",rv_collisions_per_1000,rv_collisions_per_1000_ci95\n"), std::string::npos);
  EXPECT_NE(csv.find("policy,0.50,all,15.0000,15.000,5.000,2,1,0.0000,0.000,0.000,2,2.000,0.000\n"),
            std::string::npos)
      << csv;
  const std::string ecsv = mtc::FormatEpisodesCsv(report);
  EXPECT_NE(ecsv.find(",3.000,1,1,0,0,0,0,1,1,0,shield,17\n"), std::string::npos) << ecsv;
  // The paired comparison takes it too.
  bool has = false;
  for (const auto& m : mtc::TableMetrics()) has = has || m.name == "rv_collisions_per_1000";
  EXPECT_TRUE(has);
}

TEST(EvalReport, PartialJobShowsEpisodesDoneOfRun) {
  using mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION;
  mtc::v1::EvalReport report;
  *report.add_episodes() = Ep("i1", TOPOLOGY_CATEGORY_INTERSECTION, "policy", 1.0, 0.004, 50, 1);
  *report.add_episodes() =
      Ep("i2", TOPOLOGY_CATEGORY_INTERSECTION, "policy", 1.0, 0.9, 900, 9, /*failed=*/true);
  *report.add_episodes() = Ep("i1", TOPOLOGY_CATEGORY_INTERSECTION, "tl", 0, 0.01, 100, 0);
  mtc::FillRows(&report);
  const std::string md = mtc::FormatMarkdown(report, false);
  EXPECT_NE(md.find("| policy | 100 | 1/2 | 4.00 | 50.00 | 1.0 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| tl | 0 | 1/1 |"), std::string::npos) << md;
  EXPECT_EQ(md.find("Partial"), std::string::npos) << md;
  const std::string csv = mtc::FormatCsv(report);
  EXPECT_NE(csv.find(",episodes_total,"), std::string::npos) << csv;
  // episodes 1 of episodes_total 2
  EXPECT_NE(csv.find("policy,1.00,all,4.0000,50.000,1.000,1,1,0.0000,0.000,0.000,2,"),
            std::string::npos)
      << csv;
  const std::string json = mtc::ToJson(report, {.proto_names = true, .all_fields = true});
  EXPECT_NE(json.find("\"episodes_failed\": 1"), std::string::npos) << json;
  report.set_partial(true);
  report.set_partial_reason("job j-1 is still running: 3 of 9 episodes complete");
  EXPECT_EQ(mtc::FormatMarkdown(report, false)
                .rfind("**Partial result**: job j-1 is still running: 3 of 9 episodes complete", 0),
            0u);
}

mtc::v1::EpisodeMetrics Seeded(const std::string& scenario, const std::string& method, double pen,
                               uint64_t seed, double wait, bool failed = false) {
  auto e =
      Ep(scenario, mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION, method, pen, 0.01, wait, 1.0, failed);
  e.set_seed(seed);
  return e;
}

// Paired differences over the same scenario x seed: the policy (100 % RV)
// against TL (0 % RV, its only penetration). Differences 1, 2, 3 s of wait:
// mean 2, sd 1, t(2) = 4.303: ci95 = 4.303 / sqrt(3) = 2.484; the interval
// [-0.48, 4.48] holds zero: not established, though the mean is 2 s.
TEST(PairedComparison, MeanAndPairedIntervalOverTheSameEpisodes) {
  std::vector<mtc::v1::EpisodeMetrics> eps = {
      Seeded("i1", "tl", 0, 1, 10), Seeded("i1", "tl", 0, 2, 20), Seeded("i2", "tl", 0, 1, 30),
      Seeded("i1", "policy", 1, 1, 11), Seeded("i1", "policy", 1, 2, 22),
      Seeded("i2", "policy", 1, 1, 33),
      // no TL partner (seed 3), and a failed one: both unpaired
      Seeded("i2", "policy", 1, 3, 99), Seeded("i2", "policy", 1, 2, 99, /*failed=*/true)};
  const auto metrics = mtc::TableMetrics();
  auto cells = mtc::PairedComparison(eps, "tl", metrics);
  ASSERT_TRUE(cells.ok()) << cells.status().ToString();
  ASSERT_EQ(cells->size(), 2u);  // policy: all, intersection
  const auto& all = (*cells)[0];
  EXPECT_EQ(all.method, "policy");
  EXPECT_EQ(all.subset, "all");
  EXPECT_EQ(all.pairs, 3u);
  EXPECT_EQ(all.unpaired, 1u);  // the failed one is no episode of the cell
  ASSERT_EQ(all.metrics.size(), 4u);  // thr, wait, coll/1000, RV coll/1000
  const auto& wait = all.metrics[1];
  EXPECT_NEAR(wait.mean, 2.0, 1e-9);
  EXPECT_NEAR(wait.ci95, 4.303 / std::sqrt(3.0), 1e-9);
  EXPECT_FALSE(wait.established());
  // Throughput identical in every pair: difference 0, nothing established.
  EXPECT_NEAR(all.metrics[0].mean, 0.0, 1e-12);
  EXPECT_FALSE(all.metrics[0].established());
  const std::string md = mtc::FormatPairedMarkdown(*cells, "tl", metrics);
  EXPECT_NE(md.find("| policy | 100 | all | 3 (1 unpaired) | +0.00 ± 0.00 not established | "
                    "+2.00 ± 2.48 not established |"),
            std::string::npos)
      << md;
  const std::string csv = mtc::FormatPairedCsv(*cells, "tl", metrics);
  EXPECT_NE(csv.find("avg_wait_s_diff,avg_wait_s_ci95,avg_wait_s_established"), std::string::npos);
  EXPECT_NE(csv.find("policy,1.00,all,tl,3,1,"), std::string::npos) << csv;
  const std::string json = mtc::FormatPairedJson(*cells, "tl", metrics);
  EXPECT_NE(json.find("\"avg_wait_s\": {\"diff\": 2.000000, \"ci95\": 2.484"), std::string::npos)
      << json;
}

// A consistent difference is established; the comparison takes any metric
// (an accessor), and pairs at the cell's penetration when the reference ran it.
TEST(PairedComparison, EstablishedWhenTheIntervalExcludesZeroForAnyMetric) {
  std::vector<mtc::v1::EpisodeMetrics> eps;
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    for (double pen : {0.5, 1.0}) {
      auto a = Seeded("i1", "full-throttle", pen, seed, 10);
      a.set_teleports(static_cast<uint32_t>(seed));
      auto b = Seeded("i1", "policy", pen, seed, 10 - pen - 0.1 * static_cast<double>(seed % 2));
      b.set_teleports(static_cast<uint32_t>(seed));
      eps.push_back(a);
      eps.push_back(b);
    }
  }
  std::vector<mtc::EpisodeMetric> metrics = mtc::TableMetrics();
  metrics.push_back({"teleports", "teleports", 0, [](const mtc::v1::EpisodeMetrics& e) {
                       return static_cast<double>(e.teleports());
                     }});
  auto cells = mtc::PairedComparison(eps, "full-throttle", metrics);
  ASSERT_TRUE(cells.ok());
  ASSERT_EQ(cells->size(), 4u);  // policy at 50 % and 100 %: all, intersection
  const auto& half = (*cells)[0];
  EXPECT_DOUBLE_EQ(half.penetration, 0.5);
  EXPECT_EQ(half.pairs, 4u);
  EXPECT_EQ(half.unpaired, 0u);
  EXPECT_NEAR(half.metrics[1].mean, -0.55, 1e-9);  // paired at 50 %, not at 100 %
  EXPECT_TRUE(half.metrics[1].established());
  EXPECT_NEAR((*cells)[2].metrics[1].mean, -1.05, 1e-9);
  ASSERT_EQ(half.metrics.size(), 5u);  // the table's four and teleports
  EXPECT_EQ(half.metrics[4].pairs, 4u);
  EXPECT_NEAR(half.metrics[4].mean, 0.0, 1e-12);
  EXPECT_FALSE(half.metrics[4].established());
}

TEST(PairedComparison, AMethodTheJobDidNotRunIsRefusedNamingThoseItHas) {
  std::vector<mtc::v1::EpisodeMetrics> eps = {Seeded("i1", "tl", 0, 1, 10),
                                              Seeded("i1", "policy", 1, 1, 11)};
  auto cells = mtc::PairedComparison(eps, "notl", mtc::TableMetrics());
  ASSERT_FALSE(cells.ok());
  EXPECT_EQ(cells.status().code(), mtc::StatusCode::kInvalidArgument);
  EXPECT_NE(cells.status().message().find("no method 'notl' (it has: policy, tl)"),
            std::string::npos)
      << cells.status().message();
}

TEST(EvalReport, NinetyFivePercentIntervalOverSeeds) {
  using mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION;
  std::vector<mtc::v1::EpisodeMetrics> eps;
  // Three seeds, two scenarios each: the per-seed means are 10, 12, 14 (x1e-3).
  const double thr[3][2] = {{0.009, 0.011}, {0.012, 0.012}, {0.013, 0.015}};
  for (int seed = 0; seed < 3; ++seed) {
    for (int s = 0; s < 2; ++s) {
      auto e = Ep("i" + std::to_string(s), TOPOLOGY_CATEGORY_INTERSECTION, "policy", 1.0,
                  thr[seed][s], 5.0, 1.0);
      e.set_seed(static_cast<uint64_t>(seed + 1));
      eps.push_back(e);
    }
  }
  auto rows = mtc::AggregateRows(eps);
  ASSERT_EQ(rows.size(), 2u);  // all, intersection
  EXPECT_EQ(rows[0].seeds(), 3u);
  EXPECT_NEAR(rows[0].throughput_rate_e3(), 12.0, 1e-9);
  EXPECT_NEAR(rows[0].throughput_rate_e3_ci95(), 4.303 * 2.0 / std::sqrt(3.0), 1e-6);
  EXPECT_NEAR(rows[0].avg_wait_s_ci95(), 0.0, 1e-12);  // the same wait every seed
  mtc::v1::EvalReport report;
  for (auto& e : eps) *report.add_episodes() = e;
  mtc::FillRows(&report);
  const std::string md = mtc::FormatMarkdown(report, false);
  EXPECT_NE(md.find("| policy | 100 | 6/6 | 12.00 ± 4.97 | 5.00 ± 0.00 | 1.0 ± 0.0 |"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("collisions per 1000 departed vehicles"), std::string::npos);
  EXPECT_NE(mtc::FormatCsv(report).find("policy,1.00,all,12.0000,5.000,1.000,6,3,4.9687,0.000,0.000"),
            std::string::npos)
      << mtc::FormatCsv(report);
  // One seed: no interval.
  eps.resize(2);
  rows = mtc::AggregateRows(eps);
  EXPECT_EQ(rows[0].seeds(), 1u);
  EXPECT_EQ(rows[0].throughput_rate_e3_ci95(), 0.0);
}

TEST(EvalReport, ResultsJsonRoundTripsThroughTheProtobufType) {
  mtc::v1::EvalReport report;
  report.set_job_id("job-7");
  auto e = Ep("i1", mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION, "tl", 0, 0.01, 3.5, 0);
  e.set_seed(12345678901ull);
  e.set_steps(3000);
  *report.add_episodes() = e;
  mtc::FillRows(&report);
  // What `mtc results --format json` prints: proto names, every field, integers as numbers.
  const std::string json = mtc::ToJson(
      report, {.pretty = true, .proto_names = true, .all_fields = true, .int64_as_numbers = true});
  EXPECT_NE(json.find("\"seed\": 12345678901"), std::string::npos) << json;
  EXPECT_NE(json.find("\"avg_wait_s\": 3.5"), std::string::npos) << json;
  EXPECT_NE(json.find("\"collisions\": 0"), std::string::npos) << json;  // zero fields kept
  mtc::v1::EvalReport back;
  ASSERT_TRUE(mtc::FromJson(json, &back, "results").ok());
  EXPECT_EQ(back.SerializeAsString(), report.SerializeAsString());
}

}  // namespace

#include "server/model_selection.h"

namespace mtc::server {
namespace {

mtc::v1::EvalRow Row(double thr, double wait, double coll) {
  mtc::v1::EvalRow r;
  r.set_throughput_rate_e3(thr);
  r.set_avg_wait_s(wait);
  r.set_collisions_per_1000(coll);
  return r;
}

TEST(ModelSelectionTest, TiersAgainstTl) {
  const auto tl = Row(10, 5, 2);
  EXPECT_EQ(SnapshotTier(Row(20, 1, 3), &tl), 0);   // faster, but collides more
  EXPECT_EQ(SnapshotTier(Row(20, 1, 2), &tl), 2);   // beats TL on all three (ties count)
  EXPECT_EQ(SnapshotTier(Row(20, 9, 1), &tl), 1);   // as safe, but waits longer
  EXPECT_EQ(SnapshotTier(Row(8, 1, 1), &tl), 1);    // as safe, but moves less
  EXPECT_EQ(SnapshotTier(Row(20, 1, 0), nullptr), 0);  // TL not measured: never "safe"
}

TEST(ModelSelectionTest, HigherTierThenThroughputThenFewerCollisions) {
  // Nothing yet: anything is better.
  EXPECT_TRUE(BetterSnapshot(0, Row(1, 1, 50), false, -1, 0, 0, 0));
  // Tier 0: fewer collisions win, throughput does not matter.
  EXPECT_TRUE(BetterSnapshot(0, Row(1, 1, 10), true, 0, 30, 1, 20));
  EXPECT_FALSE(BetterSnapshot(0, Row(90, 1, 25), true, 0, 30, 1, 20));
  // A safe snapshot beats any unsafe one, however fast that was.
  EXPECT_TRUE(BetterSnapshot(1, Row(5, 30, 2), true, 0, 90, 0.1, 3));
  EXPECT_FALSE(BetterSnapshot(0, Row(90, 0.1, 3), true, 1, 5, 30, 2));
  // Within a safe tier: throughput, then wait.
  EXPECT_TRUE(BetterSnapshot(1, Row(6, 30, 2), true, 1, 5, 30, 2));
  EXPECT_FALSE(BetterSnapshot(1, Row(4, 1, 0), true, 1, 5, 30, 2));
  EXPECT_TRUE(BetterSnapshot(1, Row(5, 20, 2), true, 1, 5, 30, 2));
  // Beating TL on all three outranks being only as safe.
  EXPECT_TRUE(BetterSnapshot(2, Row(4, 1, 2), true, 1, 50, 30, 0));
}

}  // namespace
}  // namespace mtc::server
