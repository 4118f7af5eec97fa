// Topology statistics on networks built by the real netconvert: synthetic
// k-leg intersections and roundabouts (known answers), small real maps, and
// maps without a junction or without roads.
#include "scenarios/topology.h"

#include <gtest/gtest.h>

#include <cmath>
#include <pugixml.hpp>

#include "scenarios/geo.h"
#include "scenarios/import.h"
#include "scenarios/manifest.h"
#include "scenarios/net_reader.h"
#include "scenarios/synthetic.h"
#include "tests/scenarios/test_util.h"

namespace mtc::scenarios {
namespace {

using testing::TempDir;

StatusOr<Network> BuildNet(const MapSource& source, const std::string& net_path) {
  auto tools = FindSumoTools();
  if (!tools.ok()) return tools.status();
  std::string log;
  MTC_RETURN_IF_ERROR(ImportNetwork(*tools, source, net_path, &log));
  return ReadNetwork(net_path);
}

struct Case {
  mtc::v1::TopologyCategory category;
  uint32_t legs, lanes;
};

class SyntheticTopology : public ::testing::TestWithParam<Case> {};

TEST_P(SyntheticTopology, StatsMatchTheGeometry) {
  TempDir dir;
  SyntheticSpec spec;
  spec.category = GetParam().category;
  spec.legs = GetParam().legs;
  spec.lanes = GetParam().lanes;
  auto in = WriteSyntheticSource(spec, dir.path());
  ASSERT_TRUE(in.ok()) << in.status().ToString();
  auto net = BuildNet(in->source, dir / "net.net.xml");
  ASSERT_TRUE(net.ok()) << net.status().ToString();
  TopologyHints hints;
  hints.source_label = CategoryName(spec.category);
  auto a = AnalyzeTopology(*net, hints);
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  const auto& s = a->stats;
  EXPECT_EQ(s.category(), spec.category) << a->zone_kind;
  EXPECT_EQ(s.source_category(), "") << "label agrees, so no disagreement is recorded";
  EXPECT_EQ(s.legs(), spec.legs);
  EXPECT_EQ(s.incoming_lanes(), spec.legs * spec.lanes);
  EXPECT_EQ(s.outgoing_lanes(), spec.legs * spec.lanes);
  if (spec.category == mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT) {
    EXPECT_EQ(static_cast<uint32_t>(s.junction_ids_size()), spec.legs);
    EXPECT_NEAR(s.zone_radius_m(), spec.ring_radius_m, 20.0);
  } else {
    ASSERT_EQ(s.junction_ids_size(), 1);
    EXPECT_EQ(s.junction_ids(0), "c");
    EXPECT_LT(s.zone_radius_m(), 30.0);
  }
  // The zone centre is the junction (netconvert shifts the net to positive
  // coordinates; with an even leg count the junction is in the middle).
  if (spec.legs % 2 == 0) {
    EXPECT_NEAR(s.zone_center_x(), (s.bounds().min_x() + s.bounds().max_x()) / 2, 15.0);
    EXPECT_NEAR(s.zone_center_y(), (s.bounds().min_y() + s.bounds().max_y()) / 2, 15.0);
  }
  EXPECT_FALSE(s.has_signals());
}

INSTANTIATE_TEST_SUITE_P(Shapes, SyntheticTopology,
                         ::testing::Values(Case{mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION, 3, 1},
                                           Case{mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION, 4, 2},
                                           Case{mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION, 6, 1},
                                           Case{mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT, 3, 1},
                                           Case{mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT, 4, 1},
                                           Case{mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT, 6, 2}));

TEST(Topology, SignalsAreDetected) {
  TempDir dir;
  SyntheticSpec spec;
  spec.signals = true;
  auto in = WriteSyntheticSource(spec, dir.path());
  ASSERT_TRUE(in.ok());
  auto net = BuildNet(in->source, dir / "net.net.xml");
  ASSERT_TRUE(net.ok()) << net.status().ToString();
  auto a = AnalyzeTopology(*net, {});
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  EXPECT_TRUE(a->stats.has_signals());
  EXPECT_EQ(a->stats.legs(), 4u);
}

// A real map per category whose label the network confirms.
TEST(Topology, RealMapsAgreeWithTheirLabels) {
  if (!testing::HaveBenchmark()) GTEST_SKIP() << "no benchmark";
  auto rows = ReadManifest(testing::BenchmarkDir() + "/MANIFEST.csv");
  ASSERT_TRUE(rows.ok());
  for (const std::string file : {"test-intersection-map-17-new.osm", "test-roundabout-map-2.osm"}) {
    const ManifestRow* row = nullptr;
    for (const auto& r : *rows)
      if (r.file == file) row = &r;
    ASSERT_NE(row, nullptr) << file;
    TempDir dir;
    auto net = BuildNet({SourceKind::kOsm, {testing::BenchmarkDir() + "/osm/" + file}},
                        dir / "net.net.xml");
    ASSERT_TRUE(net.ok()) << net.status().ToString();
    TopologyHints hints;
    hints.geo_bounds = row->bounds;
    hints.country = row->country;
    hints.source_label = row->source_category;
    auto a = AnalyzeTopology(*net, hints);
    ASSERT_TRUE(a.ok()) << a.status().ToString();
    EXPECT_EQ(CategoryName(a->stats.category()), row->source_category) << file;
    EXPECT_EQ(a->stats.source_category(), "");
    EXPECT_GE(a->stats.legs(), 3u);
    EXPECT_LE(a->stats.legs(), 13u);
    EXPECT_GE(a->stats.incoming_lanes(), a->stats.legs() / 2);
    EXPECT_EQ(a->stats.country(), row->country);
    EXPECT_GT(a->stats.zone_radius_m(), 5.0);
    EXPECT_LT(a->stats.zone_radius_m(), 120.0);
    // Every zone junction is in the network.
    for (const auto& id : a->stats.junction_ids()) EXPECT_TRUE(net->junction_index.count(id)) << id;
  }
}

// A map whose label the network contradicts keeps both: the computed
// category, and the label beside it (the report lists such maps).
TEST(Topology, RealMapWhoseLabelDiffersReportsBoth) {
  if (!testing::HaveBenchmark()) GTEST_SKIP() << "no benchmark at " << testing::BenchmarkDir();
  auto rows = ReadManifest(testing::BenchmarkDir() + "/MANIFEST.csv");
  ASSERT_TRUE(rows.ok());
  // Labelled ambiguous upstream; the network has no ring.
  const std::string file = "train-ambiguous-map_60.osm";
  const ManifestRow* row = nullptr;
  for (const auto& r : *rows)
    if (r.file == file) row = &r;
  ASSERT_NE(row, nullptr) << file;
  EXPECT_EQ(row->source_category, "ambiguous");
  TempDir dir;
  auto net =
      BuildNet({SourceKind::kOsm, {testing::BenchmarkDir() + "/osm/" + file}}, dir / "net.net.xml");
  ASSERT_TRUE(net.ok()) << net.status().ToString();
  TopologyHints hints;
  hints.geo_bounds = row->bounds;
  hints.source_label = row->source_category;
  auto a = AnalyzeTopology(*net, hints);
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  EXPECT_EQ(a->stats.category(), mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION);
  EXPECT_EQ(a->stats.source_category(), "ambiguous");
  // The same network with a label it agrees with records none.
  hints.source_label = "intersection";
  auto agreed = AnalyzeTopology(*net, hints);
  ASSERT_TRUE(agreed.ok());
  EXPECT_EQ(agreed->stats.source_category(), "");
}

// The projection agrees with netconvert's: OSM nodes that kept their id as a
// junction sit where LonLatToNet puts them.
TEST(Geo, MatchesNetconvertProjection) {
  if (!testing::HaveBenchmark()) GTEST_SKIP() << "no benchmark";
  std::string osm = testing::BenchmarkDir() + "/osm/test-roundabout-map-2.osm";
  TempDir dir;
  auto net = BuildNet({SourceKind::kOsm, {osm}}, dir / "net.net.xml");
  ASSERT_TRUE(net.ok()) << net.status().ToString();
  pugi::xml_document doc;
  ASSERT_TRUE(doc.load_file(osm.c_str()));
  int compared = 0;
  for (pugi::xml_node node : doc.child("osm").children("node")) {
    auto it = net->junction_index.find(node.attribute("id").as_string());
    if (it == net->junction_index.end()) continue;
    const NetJunction& j = net->junctions[it->second];
    if (j.type != "dead_end") continue;  // others may be moved by junction joining
    auto p = LonLatToNet(net->location, node.attribute("lon").as_double(),
                         node.attribute("lat").as_double());
    ASSERT_TRUE(p.ok()) << p.status().ToString();
    EXPECT_NEAR(p->x, j.position.x, 0.05) << j.id;
    EXPECT_NEAR(p->y, j.position.y, 0.05) << j.id;
    ++compared;
  }
  EXPECT_GE(compared, 2);
  NetLocation plain;
  plain.proj_parameter = "!";
  EXPECT_FALSE(LonLatToNet(plain, 2.0, 48.0).ok());
}

std::string OsmWithWays(const std::string& ways) {
  return "<?xml version='1.0' encoding='UTF-8'?>\n<osm version='0.6'>\n"
         " <bounds minlat='48.0' minlon='2.0' maxlat='48.01' maxlon='2.01'/>\n"
         " <node id='1' lat='48.000' lon='2.000'/>\n <node id='2' lat='48.005' lon='2.005'/>\n"
         " <node id='3' lat='48.010' lon='2.010'/>\n" +
         ways + "</osm>\n";
}

TEST(Topology, MapWithoutJunctionIsRejected) {
  TempDir dir;
  std::string osm = dir / "road.osm";
  // Two roads meeting end to end: roads, but no junction.
  testing::WriteText(
      osm, OsmWithWays(
               " <way id='10'><nd ref='1'/><nd ref='2'/><tag k='highway' v='residential'/></way>\n"
               " <way id='11'><nd ref='2'/><nd ref='3'/><tag k='highway' v='primary'/></way>\n"));
  auto bounds = ValidateOsm(osm);
  ASSERT_TRUE(bounds.ok()) << bounds.status().ToString();
  ASSERT_TRUE(bounds->has_value());
  EXPECT_DOUBLE_EQ((*bounds)->max_lat(), 48.01);
  auto net = BuildNet({SourceKind::kOsm, {osm}}, dir / "net.net.xml");
  ASSERT_TRUE(net.ok()) << net.status().ToString();
  auto a = AnalyzeTopology(*net, {});
  ASSERT_FALSE(a.ok());
  EXPECT_NE(a.status().message().find("no junction"), std::string::npos) << a.status().message();
}

TEST(Topology, MapWithoutDrivableRoadsIsRejected) {
  TempDir dir;
  std::string osm = dir / "paths.osm";
  testing::WriteText(osm, OsmWithWays(" <way id='10'><nd ref='1'/><nd ref='2'/><nd ref='3'/>"
                                      "<tag k='highway' v='footway'/></way>\n"));
  auto v = ValidateOsm(osm);
  ASSERT_FALSE(v.ok());
  EXPECT_NE(v.status().message().find(osm), std::string::npos);
  EXPECT_NE(v.status().message().find("no drivable roads"), std::string::npos)
      << v.status().message();
  // And an empty network (as netconvert makes of it) fails the analysis too.
  Network empty;
  EXPECT_FALSE(AnalyzeTopology(empty, {}).ok());
}

TEST(Topology, BadOsmFilesNameTheProblem) {
  TempDir dir;
  testing::WriteText(dir / "empty.osm", "");
  auto empty = ValidateOsm(dir / "empty.osm");
  ASSERT_FALSE(empty.ok());
  EXPECT_NE(empty.status().message().find("empty.osm: empty file"), std::string::npos)
      << empty.status().message();
  testing::WriteText(dir / "cut.osm", "<?xml version='1.0'?>\n<osm>\n <node id='1' lat='4");
  auto cut = ValidateOsm(dir / "cut.osm");
  ASSERT_FALSE(cut.ok());
  EXPECT_EQ(cut.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(cut.status().message().find("cut.osm: not well-formed XML"), std::string::npos)
      << cut.status().message();
  EXPECT_NE(cut.status().message().find("line 3"), std::string::npos) << cut.status().message();
  testing::WriteText(dir / "other.osm", "<gpx/>");
  EXPECT_NE(ValidateOsm(dir / "other.osm").status().message().find("not <osm>"), std::string::npos);
  EXPECT_EQ(ValidateOsm(dir / "missing.osm").status().code(), StatusCode::kNotFound);
}

}  // namespace
}  // namespace mtc::scenarios
