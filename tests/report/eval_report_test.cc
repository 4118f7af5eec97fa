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
  // notl: all + intersection; tl: all + int + rb; policy: all + int (failed left out).
  ASSERT_EQ(rows.size(), 7u);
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
  EXPECT_NEAR(rows[5].throughput_rate_e3(), 4.0, 1e-9);

  mtc::v1::EvalReport report;
  for (auto& e : eps) *report.add_episodes() = e;
  mtc::FillRows(&report);
  std::string md = mtc::FormatMarkdown(report, true);
  EXPECT_NE(
      md.find("| tl | 0 | 15.00 | 200.00 | 1.0 | 10.00 | 100.00 | 0.0 | 20.00 | 300.00 | 2.0 |"),
      std::string::npos)
      << md;
  EXPECT_NE(md.find("failed"), std::string::npos);
  std::string csv = mtc::FormatCsv(report);
  EXPECT_NE(csv.find("policy,1.00,intersection,4.0000,50.000,1.000,1"), std::string::npos) << csv;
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
  EXPECT_NE(md.find("| policy | 100 | 12.00 ± 4.97 | 5.00 ± 0.00 | 1.0 ± 0.0 |"), std::string::npos)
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
