#include "scenarios/report.h"

#include <gtest/gtest.h>

#include "tests/scenarios/test_util.h"

namespace mtc::scenarios {
namespace {

mtc::v1::Scenario Make(const std::string& topo, uint32_t demand, mtc::v1::TopologyCategory cat,
                       uint32_t legs, uint32_t in, uint32_t out, const std::string& country,
                       const std::string& label = "") {
  mtc::v1::Scenario s;
  s.set_id(topo + "-" + std::to_string(demand));
  s.set_topology_id(topo);
  s.set_demand_veh_h(demand);
  s.set_split(topo == "t3" ? mtc::v1::SPLIT_TEST : mtc::v1::SPLIT_TRAIN);
  auto* st = s.mutable_stats();
  st->set_category(cat);
  st->set_legs(legs);
  st->set_incoming_lanes(in);
  st->set_outgoing_lanes(out);
  st->set_country(country);
  st->set_source_category(label);
  return s;
}

mtc::v1::ScenarioCatalog Sample() {
  mtc::v1::ScenarioCatalog c;
  for (uint32_t d : {400, 5000}) {
    *c.add_scenarios() = Make("t1", d, mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION, 4, 8, 6, "FR");
    *c.add_scenarios() =
        Make("t2", d, mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT, 5, 5, 5, "ES", "intersection");
    *c.add_scenarios() = Make("t3", d, mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT, 3, 2, 9, "FR");
  }
  return c;
}

TEST(Report, FiguresCountTopologiesOnce) {
  BenchmarkFigures f = ComputeFigures(Sample());
  EXPECT_EQ(f.scenarios, 6u);
  EXPECT_EQ(f.topologies, 3u);
  EXPECT_EQ(f.test_scenarios, 2u);
  EXPECT_EQ(f.test_topologies, 1u);
  EXPECT_EQ(f.topologies_by_category["roundabout"], 2u);
  EXPECT_EQ(f.min_incoming, 2u);
  EXPECT_EQ(f.max_incoming, 8u);
  EXPECT_EQ(f.min_outgoing, 5u);
  EXPECT_EQ(f.max_outgoing, 9u);
  EXPECT_EQ(f.min_legs, 3u);
  EXPECT_EQ(f.max_legs, 5u);
  EXPECT_EQ(f.min_demand, 400u);
  EXPECT_EQ(f.max_demand, 5000u);
  EXPECT_EQ(f.countries, 2u);
  EXPECT_EQ(f.legs["roundabout"][5], 1u);
  ASSERT_EQ(f.disagreements.size(), 1u);
  EXPECT_EQ(f.disagreements["t2"].second, "intersection");
  std::string md = FiguresMarkdown(f, "ours");
  EXPECT_NE(md.find("| ours | 6 | Yes | Both | [2,8] | [5,9] | [3,5] | [400,5000] | 2 |"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("| t2 | roundabout | intersection |"), std::string::npos);
}

TEST(Report, PlotWritesAPng) {
  testing::TempDir dir;
  ASSERT_TRUE(PlotFigures(ComputeFigures(Sample()), dir / "fig.png").ok());
  std::string png = testing::ReadText(dir / "fig.png");
  ASSERT_GT(png.size(), 1000u);
  EXPECT_EQ(png.substr(1, 3), "PNG");
  EXPECT_NE(testing::ReadText(dir / "fig-legs.dat").find("5 0 1"), std::string::npos);
}

}  // namespace
}  // namespace mtc::scenarios
