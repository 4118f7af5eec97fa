// OSM roundabouts that netconvert drops (once the non-passenger roads are
// removed, too few roads stay attached for it to keep or guess the ring) are
// given back as <roundabout> elements, so that entering traffic yields to the
// ring. Without that, train-roundabout-map_1 gridlocks at 3000 and 5000 veh/h:
// entries had the right of way, the small ring filled up with vehicles going
// round it, and nobody left.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <pugixml.hpp>

#include "scenarios/build.h"
#include "scenarios/catalog.h"
#include "scenarios/import.h"
#include "scenarios/net_reader.h"
#include "scenarios/sumo_check.h"
#include "tests/scenarios/test_util.h"

namespace mtc::scenarios {
namespace {

using testing::TempDir;

NetEdge Edge(const std::string& id, const std::string& from, const std::string& to) {
  NetEdge e;
  e.id = id;
  e.from = from;
  e.to = to;
  e.lanes.push_back(NetLane{});
  return e;
}

// A 3-edge ring from OSM way 7 (nodes a -> b -> c -> a) with one two-way arm
// (way 8) attached at a.
Network RingNet() {
  Network n;
  n.edges = {Edge("-8", "a", "f"), Edge("7#0", "a", "b"), Edge("7#1", "b", "c"),
             Edge("7#2", "c", "a"), Edge("8", "f", "a")};
  return n;
}

TEST(Roundabout, MissingRingsAreFoundInDrivingOrder) {
  auto rings = MissingRoundabouts(RingNet(), {"7"});
  ASSERT_EQ(rings.size(), 1u);
  EXPECT_EQ(rings[0].edges, (std::vector<std::string>{"7#0", "7#1", "7#2"}));
  EXPECT_EQ(rings[0].nodes, (std::vector<std::string>{"a", "b", "c"}));
  // The arm is a two-way road, not a ring, even when tagged.
  EXPECT_TRUE(MissingRoundabouts(RingNet(), {"8"}).empty());
  EXPECT_TRUE(MissingRoundabouts(RingNet(), {}).empty());
  // A ring of two one-way halves is still a ring.
  Network halves;
  halves.edges = {Edge("9#0", "p", "q"), Edge("9#1", "q", "p")};
  ASSERT_EQ(MissingRoundabouts(halves, {"9"}).size(), 1u);
  EXPECT_EQ(MissingRoundabouts(halves, {"9"})[0].edges.size(), 2u);
}

TEST(Roundabout, KnownOpenOrBranchingRingsAreLeftAlone) {
  Network known = RingNet();
  known.roundabouts.push_back(NetRoundabout{{"a", "b", "c"}, {"7#0", "7#1", "7#2"}});
  EXPECT_TRUE(MissingRoundabouts(known, {"7"}).empty());

  Network open = RingNet();
  open.edges.erase(open.edges.begin() + 2);  // 7#1 removed: the ring is not closed
  EXPECT_TRUE(MissingRoundabouts(open, {"7"}).empty());

  Network branching = RingNet();  // two tagged edges leave b: not one ring
  branching.edges.push_back(Edge("7#3", "b", "a"));
  EXPECT_TRUE(MissingRoundabouts(branching, {"7"}).empty());

  Network walk_only = RingNet();  // a ring no car may use
  for (auto& e : walk_only.edges) e.lanes[0].allows_passenger = false;
  EXPECT_TRUE(MissingRoundabouts(walk_only, {"7"}).empty());
}

// Made for this test: a junction=roundabout ring (8 nodes, radius 25 m) with
// two residential arms and two service roads. netconvert's passenger filter
// removes the service roads and, with them, the roundabout.
std::string TwoArmRoundaboutOsm() {
  const double lat0 = 48.0, lon0 = 2.0;
  const double m_lat = 1 / 111320.0, m_lon = m_lat / std::cos(lat0 * M_PI / 180);
  std::string osm = "<?xml version=\"1.0\"?>\n<osm version=\"0.6\">\n";
  char buf[160];
  std::snprintf(buf, sizeof(buf),
                "  <bounds minlat=\"%.7f\" minlon=\"%.7f\" maxlat=\"%.7f\" maxlon=\"%.7f\"/>\n",
                lat0 - 100 * m_lat, lon0 - 130 * m_lon, lat0 + 100 * m_lat, lon0 + 130 * m_lon);
  osm += buf;
  auto node = [&](int id, double x, double y) {
    std::snprintf(buf, sizeof(buf), "  <node id=\"%d\" lat=\"%.7f\" lon=\"%.7f\"/>\n", id,
                  lat0 + y * m_lat, lon0 + x * m_lon);
    osm += buf;
  };
  for (int k = 0; k < 8; ++k) node(k + 1, 25 * std::cos(k * M_PI / 4), 25 * std::sin(k * M_PI / 4));
  node(101, -120, 0);
  node(102, 120, 0);
  node(103, 0, 80);
  node(104, 0, -80);
  auto way = [&](int id, std::vector<int> refs, const std::string& tags) {
    osm += "  <way id=\"" + std::to_string(id) + "\">";
    for (int r : refs) osm += "<nd ref=\"" + std::to_string(r) + "\"/>";
    osm += tags + "</way>\n";
  };
  way(10, {1, 2, 3, 4, 5, 6, 7, 8, 1},
      "<tag k=\"highway\" v=\"residential\"/><tag k=\"junction\" v=\"roundabout\"/>");
  way(11, {101, 5}, "<tag k=\"highway\" v=\"residential\"/>");
  way(12, {102, 1}, "<tag k=\"highway\" v=\"residential\"/>");
  way(13, {103, 3}, "<tag k=\"highway\" v=\"service\"/><tag k=\"service\" v=\"parking_aisle\"/>");
  way(14, {104, 7}, "<tag k=\"highway\" v=\"service\"/>");
  return osm + "</osm>\n";
}

// Right of way of each connection "from>to" between normal edges.
std::map<std::string, std::string> ConnectionStates(const std::string& net_path) {
  pugi::xml_document doc;
  EXPECT_TRUE(doc.load_file(net_path.c_str())) << net_path;
  std::map<std::string, std::string> states;
  for (pugi::xml_node c : doc.child("net").children("connection")) {
    std::string from = c.attribute("from").as_string();
    if (from.empty() || from[0] == ':') continue;
    states[from + ">" + c.attribute("to").as_string()] = c.attribute("state").as_string();
  }
  return states;
}

TEST(Roundabout, DroppedOsmRoundaboutIsGivenBackAndEntriesYield) {
  TempDir dir;
  testing::WriteText(dir / "two-arm.osm", TwoArmRoundaboutOsm());
  auto ways = OsmRoundaboutWays(dir / "two-arm.osm");
  ASSERT_TRUE(ways.ok()) << ways.status().ToString();
  EXPECT_EQ(*ways, (std::set<std::string>{"10"}));
  auto tools = FindSumoTools();
  ASSERT_TRUE(tools.ok()) << tools.status().ToString();
  std::string log;
  MapSource source{SourceKind::kOsm, {dir / "two-arm.osm"}};
  ASSERT_TRUE(ImportNetwork(*tools, source, dir / "net.net.xml", &log).ok()) << log;
  // netconvert alone lost it (the second pass ran) ...
  EXPECT_NE(log.find("missing from netconvert's output"), std::string::npos) << log;
  auto net = ReadNetwork(dir / "net.net.xml");
  ASSERT_TRUE(net.ok()) << net.status().ToString();
  ASSERT_EQ(net->roundabouts.size(), 1u);
  EXPECT_EQ(net->roundabouts[0].edges.size(), 4u);  // split where the arms attach
  for (const auto& e : net->roundabouts[0].edges) EXPECT_EQ(e.rfind("10#", 0), 0u) << e;
  EXPECT_TRUE(MissingRoundabouts(*net, *ways).empty());
  // ... and now the arms yield to the ring, which keeps going.
  auto states = ConnectionStates(dir / "net.net.xml");
  size_t entries = 0, ring = 0;
  for (const auto& [link, state] : states) {
    const std::string from = link.substr(0, link.find('>'));
    const std::string to = link.substr(link.find('>') + 1);
    if ((from == "11" || from == "12") && to.rfind("10#", 0) == 0) {
      ++entries;
      EXPECT_EQ(state, "m") << link;
    }
    if (from.rfind("10#", 0) == 0 && to.rfind("10#", 0) == 0) {
      ++ring;
      EXPECT_EQ(state, "M") << link;
    }
  }
  EXPECT_EQ(entries, 2u);
  EXPECT_EQ(ring, 4u);
}

// The regression on the real map: every demand level runs 300 steps in sumo
// with vehicles entering and leaving.
TEST(Roundabout, TrainRoundaboutMap1RunsAtEveryDemand) {
  if (!testing::HaveBenchmark()) {
    GTEST_SKIP() << "benchmark maps not found at " << testing::BenchmarkDir()
                 << " (set MTC_BENCHMARK_DIR): train-roundabout-map_1 not checked";
  }
  TempDir out;
  BenchmarkOptions o;
  o.manifest_path = testing::BenchmarkDir() + "/MANIFEST.csv";
  o.osm_dir = testing::BenchmarkDir() + "/osm";
  o.only_regex = "^train-roundabout-map_1$";
  o.build.out_dir = out.path();
  o.build.jobs = 1;
  auto summary = BuildBenchmark(o);
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  ASSERT_TRUE(summary->rejections.empty()) << summary->rejections[0].reason;
  ASSERT_EQ(summary->scenarios, 4u);
  auto net = ReadNetwork(out / "topologies/train-roundabout-map_1/net.net.xml");
  ASSERT_TRUE(net.ok()) << net.status().ToString();
  EXPECT_EQ(net->roundabouts.size(), 1u);
  if (!net->roundabouts.empty()) {
    EXPECT_EQ(net->roundabouts[0].edges.size(), 4u);
  }
  auto catalog = LoadCatalog(out.path());
  ASSERT_TRUE(catalog.ok()) << catalog.status().ToString();
  auto tools = FindSumoTools();
  ASSERT_TRUE(tools.ok()) << tools.status().ToString();
  for (const auto& s : catalog->scenarios()) {
    EXPECT_EQ(s.stats().category(), mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT);
    EXPECT_EQ(s.stats().legs(), 2u);
    EXPECT_NEAR(s.realized_veh_h(), s.demand_veh_h(), 0.05 * s.demand_veh_h()) << s.id();
    auto r = CheckScenario(*tools, out.path(), s, 300, out.path());
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    // Before the fix: 0 left at 3000 and 5000 veh/h. Now well over a hundred.
    EXPECT_GE(r->arrived, s.demand_veh_h() >= 3000 ? 50u : 10u) << s.id();
    EXPECT_EQ(r->teleports, 0u) << s.id();
  }
}

}  // namespace
}  // namespace mtc::scenarios
