// The build pipeline end to end with the real SUMO tools: synthetic sets,
// small real maps, incremental rebuilds, atomic failure, bad inputs, and the
// 300-step load check in sumo.
#include "scenarios/build.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <pugixml.hpp>
#include <sstream>

#include "scenarios/catalog.h"
#include "scenarios/demand.h"
#include "common/sha256.h"
#include "scenarios/sumo_check.h"
#include "scenarios/synthetic.h"
#include "scenarios/topology.h"
#include "tests/scenarios/test_util.h"

namespace mtc::scenarios {
namespace {

namespace fs = std::filesystem;
using testing::TempDir;

std::vector<SyntheticSpec> TwoSpecs() {
  SyntheticSpec a;  // 4-leg intersection, train
  SyntheticSpec b;
  b.category = mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT;
  b.split = mtc::v1::SPLIT_TEST;
  return {a, b};
}

BuildOptions Options(const std::string& out, std::vector<uint32_t> demands = {1000, 3000}) {
  BuildOptions o;
  o.out_dir = out;
  o.demands = std::move(demands);
  o.jobs = 2;
  return o;
}

// No temporary directory is left in `out`.
void ExpectNoTemporaries(const std::string& out) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(out, ec)) {
    EXPECT_NE(e.path().filename().string().rfind(".tmp-", 0), 0u) << e.path();
  }
}

TEST(Build, SyntheticSetHasTheContractLayout) {
  TempDir out;
  auto summary = BuildSynthetic(TwoSpecs(), Options(out.path()));
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  EXPECT_EQ(summary->built, 2u);
  EXPECT_EQ(summary->scenarios, 4u);
  EXPECT_TRUE(summary->rejections.empty());
  EXPECT_EQ(summary->train_scenarios, 2u);
  EXPECT_EQ(summary->test_scenarios, 2u);
  ExpectNoTemporaries(out.path());

  auto catalog = LoadCatalog(out.path());
  ASSERT_TRUE(catalog.ok()) << catalog.status().ToString();
  ASSERT_EQ(catalog->scenarios_size(), 4);
  EXPECT_NE(catalog->built_with().find("SUMO 1."), std::string::npos);
  for (const auto& s : catalog->scenarios()) {
    EXPECT_EQ(s.id(), s.topology_id() + "-" + std::to_string(s.demand_veh_h()));
    EXPECT_EQ(s.dir(), "scenarios/" + s.id());
    EXPECT_EQ(s.net_path(), "../../topologies/" + s.topology_id() + "/net.net.xml");
    EXPECT_EQ(s.route_path(), "routes.rou.xml");
    // scenario.json in its own directory equals the catalog entry.
    mtc::v1::Scenario own;
    ASSERT_TRUE(ReadJsonFile(ScenarioDir(out.path(), s) + "/scenario.json", &own).ok());
    EXPECT_EQ(own.SerializeAsString(), s.SerializeAsString()) << s.id();
    // Content hashes are the files' sha256.
    EXPECT_EQ(*Sha256File(NetPath(out.path(), s)), s.net_sha256());
    EXPECT_EQ(*Sha256File(RoutePath(out.path(), s)), s.route_sha256());
    // Realized demand: within 5 % of the level, and it is what the file holds.
    EXPECT_NEAR(s.realized_veh_h(), s.demand_veh_h(), 0.05 * s.demand_veh_h()) << s.id();
    EXPECT_EQ(static_cast<double>(*CountVehicles(RoutePath(out.path(), s))), s.realized_veh_h());
    EXPECT_EQ(s.seed(), ScenarioSeed(s.id()));
    EXPECT_NE(s.netconvert_options().find("--roundabouts.guess"), std::string::npos);
    EXPECT_FALSE(s.sumo_version().empty());
    EXPECT_GT(s.stats().junction_ids_size(), 0);
  }
  // Each topology records how it was built.
  std::string log = testing::ReadText(out / "topologies/synth-roundabout-4leg/build.log");
  EXPECT_NE(log.find("netconvert"), std::string::npos);
  EXPECT_NE(log.find("SUMO 1."), std::string::npos);
  mtc::v1::TopologyBuild topo;
  ASSERT_TRUE(ReadJsonFile(out / "topologies/synth-roundabout-4leg/topology.json", &topo).ok());
  EXPECT_EQ(topo.stats().category(), mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT);
  EXPECT_EQ(topo.scenarios_size(), 2);
}

TEST(Build, IncrementalRebuildSkipsUnchangedInputs) {
  TempDir out;
  auto specs = TwoSpecs();
  auto first = BuildSynthetic(specs, Options(out.path(), {1000}));
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  EXPECT_EQ(first->built, 2u);
  auto route = out / "scenarios/synth-intersection-4leg-1000/routes.rou.xml";
  auto before = fs::last_write_time(route);
  auto second = BuildSynthetic(specs, Options(out.path(), {1000}));
  ASSERT_TRUE(second.ok());
  EXPECT_EQ(second->built, 0u);
  EXPECT_EQ(second->reused, 2u);
  EXPECT_EQ(fs::last_write_time(route), before);
  // A changed input (here: a lane more) rebuilds that topology only.
  specs[1].lanes = 2;
  auto third = BuildSynthetic(specs, Options(out.path(), {1000}));
  ASSERT_TRUE(third.ok());
  EXPECT_EQ(third->built, 1u);
  EXPECT_EQ(third->reused, 1u);
  // Forced: everything again.
  auto opts = Options(out.path(), {1000});
  opts.force = true;
  auto fourth = BuildSynthetic(specs, opts);
  ASSERT_TRUE(fourth.ok());
  EXPECT_EQ(fourth->built, 2u);
}

TEST(Build, BadInputsAreRejectedAndLeaveNothingBehind) {
  TempDir maps, out;
  testing::WriteText(maps / "empty.osm", "");
  testing::WriteText(
      maps / "nonroad.osm",
      "<osm version='0.6'><node id='1' lat='48' lon='2'/><node id='2' lat='48.001' lon='2'/>"
      "<way id='3'><nd ref='1'/><nd ref='2'/><tag k='waterway' v='river'/></way></osm>");
  testing::WriteText(
      maps / "single-road.osm",
      "<osm version='0.6'><node id='1' lat='48' lon='2'/><node id='2' lat='48.002' lon='2'/>"
      "<way id='3'><nd ref='1'/><nd ref='2'/><tag k='highway' v='primary'/></way></osm>");
  std::vector<TopologyInput> inputs;
  for (const char* id : {"empty", "nonroad", "single-road", "missing"}) {
    TopologyInput in;
    in.id = id;
    in.source = {SourceKind::kOsm, {maps / (std::string(id) + ".osm")}};
    inputs.push_back(in);
  }
  if (testing::HaveBenchmark()) {
    TopologyInput in;
    in.id = "truncated-train-intersection-map_81";
    in.source = {SourceKind::kOsm, {testing::BenchmarkDir() + "/bad-input/" + in.id + ".osm"}};
    inputs.push_back(in);
  }
  auto summary = BuildTopologies(inputs, Options(out.path(), {400}));
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  EXPECT_EQ(summary->built, 0u);
  ASSERT_EQ(summary->rejections.size(), inputs.size());
  std::map<std::string, std::string> reason;
  for (const auto& r : summary->rejections) reason[r.topology_id] = r.reason;
  EXPECT_NE(reason["empty"].find("empty.osm: empty file"), std::string::npos) << reason["empty"];
  EXPECT_NE(reason["nonroad"].find("nonroad.osm: no drivable roads"), std::string::npos)
      << reason["nonroad"];
  EXPECT_NE(reason["single-road"].find("single-road.osm: network has no junction"),
            std::string::npos)
      << reason["single-road"];
  EXPECT_NE(reason["missing"].find("missing.osm: no such file"), std::string::npos)
      << reason["missing"];
  if (testing::HaveBenchmark()) {
    const std::string& r = reason["truncated-train-intersection-map_81"];
    EXPECT_NE(r.find("truncated-train-intersection-map_81.osm: not well-formed XML"),
              std::string::npos)
        << r;
    EXPECT_NE(r.find("truncated?"), std::string::npos) << r;
    EXPECT_NE(r.find("line "), std::string::npos) << r;
  }
  // Nothing half-built: no topology, no scenario, no temporary directory
  // (only the catalog's lock file, which stays with the directory).
  EXPECT_EQ(testing::ListDir(out.path()), ".catalog.lock");
  EXPECT_EQ(summary->catalog_path, "");
  // Into a directory that does not exist yet: it is not left behind either.
  auto fresh = BuildTopologies({inputs[0]}, Options(out / "new", {400}));
  ASSERT_TRUE(fresh.ok());
  EXPECT_FALSE(fs::exists(out / "new"));
}

// --split hash: per computed category, a deterministic share goes to test,
// the same on every rebuild; and rebuilds are reproducible.
TEST(Build, HashSplitIsStratifiedAndStable) {
  TempDir out;
  std::vector<SyntheticSpec> specs;
  for (auto category :
       {mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION, mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT}) {
    for (uint32_t legs : {3u, 4u}) {
      SyntheticSpec spec;
      spec.category = category;
      spec.legs = legs;
      spec.split = mtc::v1::SPLIT_UNSPECIFIED;
      specs.push_back(spec);
    }
  }
  auto opts = Options(out.path(), {400});
  opts.split_policy = "hash";
  opts.test_fraction = 0.5;
  auto first = BuildSynthetic(specs, opts);
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  EXPECT_EQ(first->test_scenarios, 2u);
  auto c1 = LoadCatalog(out.path());
  ASSERT_TRUE(c1.ok());
  std::map<std::string, int> test_per_category;
  for (const auto& s : c1->scenarios())
    test_per_category[CategoryName(s.stats().category())] += s.split() == mtc::v1::SPLIT_TEST;
  EXPECT_EQ(test_per_category["intersection"], 1);
  EXPECT_EQ(test_per_category["roundabout"], 1);
  opts.force = true;
  auto second = BuildSynthetic(specs, opts);
  ASSERT_TRUE(second.ok());
  auto c2 = LoadCatalog(out.path());
  ASSERT_TRUE(c2.ok());
  ASSERT_EQ(c1->scenarios_size(), c2->scenarios_size());
  for (int i = 0; i < c1->scenarios_size(); ++i) {
    EXPECT_EQ(c1->scenarios(i).split(), c2->scenarios(i).split());
    // Rebuilt from scratch, the files are byte-identical (fixed seeds, no
    // generator comment with dates and paths).
    EXPECT_EQ(c1->scenarios(i).net_sha256(), c2->scenarios(i).net_sha256())
        << c1->scenarios(i).id();
    EXPECT_EQ(c1->scenarios(i).route_sha256(), c2->scenarios(i).route_sha256())
        << c1->scenarios(i).id();
  }
  EXPECT_EQ(testing::ReadText(RoutePath(out.path(), c2->scenarios(0))).find("generated on"),
            std::string::npos);
  opts.split_policy = "alphabetical";
  EXPECT_FALSE(BuildSynthetic(specs, opts).ok());
}

// An existing .net.xml goes through the same pipeline (netconvert -s).
TEST(Build, ExistingNetworkFileIsAnInput) {
  TempDir out, maps;
  SyntheticSpec spec;
  spec.category = mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT;
  spec.legs = 5;
  auto first = BuildSynthetic({spec}, Options(out.path(), {400}));
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  fs::copy_file(out / ("topologies/" + spec.Id() + "/net.net.xml"), maps / "from-net.net.xml");
  BenchmarkOptions o;
  o.osm_dir = maps.path();
  o.build = Options(maps / "catalog", {400});
  auto summary = BuildBenchmark(o);
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  ASSERT_TRUE(summary->rejections.empty()) << summary->rejections[0].reason;
  auto catalog = LoadCatalog(maps / "catalog");
  ASSERT_TRUE(catalog.ok());
  ASSERT_EQ(catalog->scenarios_size(), 1);
  const auto& s = catalog->scenarios(0);
  EXPECT_EQ(s.id(), "from-net-400");
  EXPECT_EQ(s.stats().category(), mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT);
  EXPECT_EQ(s.stats().legs(), 5u);
  // Not in a manifest: split by hash (a single topology lands in train).
  EXPECT_EQ(s.split(), mtc::v1::SPLIT_TRAIN);
}

TEST(Build, ManifestChecksumMismatchIsRejected) {
  TempDir out;
  auto in = WriteSyntheticSource(SyntheticSpec{}, out / "src");
  ASSERT_TRUE(in.ok());
  in->expected_sha256 = std::string(64, '0');
  auto summary = BuildTopologies({*in}, Options(out / "cat", {400}));
  ASSERT_TRUE(summary.ok());
  ASSERT_EQ(summary->rejections.size(), 1u);
  EXPECT_NE(summary->rejections[0].reason.find("differs from the manifest"), std::string::npos);
}

// The demand check: a level the route file cannot realize within 5 % fails
// with the level and the count named (here: 90 veh/h over one minute can
// only be 1 or 2 vehicles, 33 % off), after the period corrections.
TEST(Demand, RealizedDemandOutsideTheToleranceFails) {
  TempDir dir;
  auto in = WriteSyntheticSource(SyntheticSpec{}, dir / "src");
  ASSERT_TRUE(in.ok()) << in.status().ToString();
  auto tools = FindSumoTools();
  ASSERT_TRUE(tools.ok()) << tools.status().ToString();
  std::string log;
  ASSERT_TRUE(ImportNetwork(*tools, in->source, dir / "net.net.xml", &log).ok()) << log;
  DemandOptions o;
  o.veh_per_hour = 90;
  o.end_s = 60;
  o.seed = 7;
  auto r = GenerateDemand(*tools, dir / "net.net.xml", dir / "routes.rou.xml", o, &log);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(r.status().message().find("at 90 veh/h"), std::string::npos) << r.status().message();
  EXPECT_NE(r.status().message().find("outside 5 % of 90 veh/h"), std::string::npos)
      << r.status().message();
  EXPECT_NE(log.find("attempt 3"), std::string::npos) << log;
}

// No trip leaves by the arm it came in on (those went round the ring or a
// junction's one-way loop and gridlocked small ones), and every other pair of
// arms is used. On a roundabout they are routable, so they must be avoided at
// the sampling, not dropped by duarouter.
TEST(Demand, NoTripLeavesByItsOwnArm) {
  TempDir out;
  SyntheticSpec spec;
  spec.category = mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT;
  auto summary = BuildSynthetic({spec}, Options(out.path(), {1000}));
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  auto catalog = LoadCatalog(out.path());
  ASSERT_TRUE(catalog.ok());
  ASSERT_EQ(catalog->scenarios_size(), 1);
  pugi::xml_document doc;
  ASSERT_TRUE(doc.load_file(RoutePath(out.path(), catalog->scenarios(0)).c_str()));
  std::map<std::string, int> pairs;  // "inK>outJ" -> trips
  for (pugi::xml_node v : doc.child("routes").children("vehicle")) {
    std::istringstream edges(v.child("route").attribute("edges").as_string());
    std::string first, e, last;
    edges >> first;
    while (edges >> e) last = e;
    ASSERT_EQ(first.rfind("in", 0), 0u) << first;
    ASSERT_EQ(last.rfind("out", 0), 0u) << last;
    EXPECT_NE(first.substr(2), last.substr(3)) << v.attribute("id").as_string();
    ++pairs[first + ">" + last];
  }
  EXPECT_EQ(pairs.size(), 12u);  // 4 arms x 3 other arms
  EXPECT_NEAR(catalog->scenarios(0).realized_veh_h(), 1000, 50);
}

// A network with a single way in and out (an arm ending in a one-way loop)
// has no trip between two arms: it keeps the trips that come back out.
TEST(Demand, OneArmNetworkKeepsItsOnlyTrips) {
  TempDir dir;
  testing::WriteText(dir / "one.nod.xml",
                     "<nodes><node id=\"a\" x=\"-200\" y=\"0\"/><node id=\"n1\" x=\"0\" "
                     "y=\"0\"/><node id=\"n2\" x=\"40\" y=\"-25\"/><node id=\"n3\" "
                     "x=\"40\" y=\"25\"/></nodes>\n");
  testing::WriteText(dir / "one.edg.xml",
                     "<edges><edge id=\"in\" from=\"a\" to=\"n1\"/><edge id=\"out\" "
                     "from=\"n1\" to=\"a\"/><edge id=\"l1\" from=\"n1\" to=\"n2\"/><edge "
                     "id=\"l2\" from=\"n2\" to=\"n3\"/><edge id=\"l3\" from=\"n3\" "
                     "to=\"n1\"/></edges>\n");
  auto tools = FindSumoTools();
  ASSERT_TRUE(tools.ok()) << tools.status().ToString();
  std::string log;
  MapSource source{SourceKind::kPlain, {dir / "one.nod.xml", dir / "one.edg.xml"}};
  ASSERT_TRUE(ImportNetwork(*tools, source, dir / "net.net.xml", &log).ok()) << log;
  DemandOptions o;
  o.veh_per_hour = 400;
  auto r = GenerateDemand(*tools, dir / "net.net.xml", dir / "routes.rou.xml", o, &log);
  ASSERT_TRUE(r.ok()) << r.status().ToString() << "\n" << log;
  EXPECT_TRUE(r->same_arm_trips);
  EXPECT_NEAR(r->realized_veh_h, 400, 20);
  EXPECT_NE(log.find("no trip between two different arms"), std::string::npos) << log;
  EXPECT_NE(testing::ReadText(dir / "routes.rou.xml").find("in l1 l2 l3 out"), std::string::npos);
}

// `mtc-scenarios check`'s demand check counts the route file itself.
TEST(Demand, CheckCountsTheRouteFile) {
  TempDir out;
  auto summary = BuildSynthetic({SyntheticSpec{}}, Options(out.path(), {400}));
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  auto catalog = LoadCatalog(out.path());
  ASSERT_TRUE(catalog.ok());
  ASSERT_EQ(catalog->scenarios_size(), 1);
  const auto& s = catalog->scenarios(0);
  auto ok = CheckDemand(out.path(), s);
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  EXPECT_EQ(*ok, s.realized_veh_h());
  // Drop vehicles from the route file: one (within 5 %, but not what the
  // catalog records), then half (outside 5 %).
  const std::string routes = RoutePath(out.path(), s);
  std::string text = testing::ReadText(routes);
  auto drop = [&](size_t n) {
    std::string t = text;
    for (size_t k = 0; k < n; ++k) {
      size_t begin = t.find("<vehicle ");
      size_t end = t.find("</vehicle>", begin);
      ASSERT_NE(end, std::string::npos);
      t.erase(begin, end + 10 - begin);
    }
    testing::WriteText(routes, t);
  };
  drop(1);
  auto off_record = CheckDemand(out.path(), s);
  ASSERT_FALSE(off_record.ok());
  EXPECT_NE(off_record.status().message().find("catalog records"), std::string::npos)
      << off_record.status().message();
  drop(s.realized_veh_h() / 2);
  auto off = CheckDemand(out.path(), s);
  ASSERT_FALSE(off.ok());
  EXPECT_EQ(off.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(off.status().message().find(s.id() + ": "), std::string::npos);
  EXPECT_NE(off.status().message().find("outside 5 % of 400 veh/h"), std::string::npos)
      << off.status().message();
  testing::WriteText(routes, "<routes><vehicle");
  EXPECT_EQ(CheckDemand(out.path(), s).status().code(), StatusCode::kDataLoss);
}

// Bad input loses nothing already stored: when a map that was built before
// turns bad, it is rejected and its previous build stays, in the catalog too.
TEST(Build, RejectedRebuildKeepsThePreviousBuild) {
  TempDir out;
  auto in = WriteSyntheticSource(SyntheticSpec{}, out / "src");
  ASSERT_TRUE(in.ok()) << in.status().ToString();
  auto first = BuildTopologies({*in}, Options(out / "cat", {400}));
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  ASSERT_EQ(first->built, 1u);
  auto before = LoadCatalog(out / "cat");
  ASSERT_TRUE(before.ok());
  ASSERT_EQ(before->scenarios_size(), 1);
  const std::string edges = in->source.files.back();
  std::string text = testing::ReadText(edges);
  testing::WriteText(edges, text.substr(0, text.size() / 2));  // cut mid-element
  auto second = BuildTopologies({*in}, Options(out / "cat", {400}));
  ASSERT_TRUE(second.ok()) << second.status().ToString();
  EXPECT_EQ(second->built, 0u);
  ASSERT_EQ(second->rejections.size(), 1u);
  EXPECT_TRUE(second->rejections[0].previous_kept);
  EXPECT_NE(second->rejections[0].reason.find(fs::path(edges).filename().string()),
            std::string::npos)
      << second->rejections[0].reason;
  EXPECT_NE(FormatSummary(*second).find("previous build stays"), std::string::npos);
  auto after = LoadCatalog(out / "cat");
  ASSERT_TRUE(after.ok()) << after.status().ToString();
  ASSERT_EQ(after->scenarios_size(), 1);
  const auto& s = after->scenarios(0);
  EXPECT_EQ(s.route_sha256(), before->scenarios(0).route_sha256());
  EXPECT_EQ(*Sha256File(RoutePath(out / "cat", s)), s.route_sha256());
  EXPECT_EQ(*Sha256File(NetPath(out / "cat", s)), s.net_sha256());
  ExpectNoTemporaries(out / "cat");
}

TEST(Build, RealMapsFromTheManifest) {
  if (!testing::HaveBenchmark()) GTEST_SKIP() << "no benchmark";
  TempDir out;
  BenchmarkOptions o;
  o.manifest_path = testing::BenchmarkDir() + "/MANIFEST.csv";
  o.osm_dir = testing::BenchmarkDir() + "/osm";
  o.only_regex = "^(train-intersection-map_47|test-roundabout-map-19-new)$";
  o.build = Options(out.path(), {400, 1000, 3000, 5000});
  auto summary = BuildBenchmark(o);
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  ASSERT_TRUE(summary->rejections.empty()) << summary->rejections[0].reason;
  EXPECT_EQ(summary->scenarios, 8u);
  auto catalog = LoadCatalog(out.path());
  ASSERT_TRUE(catalog.ok()) << catalog.status().ToString();
  for (const auto& s : catalog->scenarios()) {
    // The manifest's split, country and bounds; computed category.
    EXPECT_EQ(s.split(),
              s.id().rfind("test-", 0) == 0 ? mtc::v1::SPLIT_TEST : mtc::v1::SPLIT_TRAIN);
    EXPECT_EQ(s.stats().country(), s.id().rfind("test-", 0) == 0 ? "PK" : "FR") << s.id();
    EXPECT_NE(s.stats().bounds().max_lat(), 0.0);
    EXPECT_NEAR(s.realized_veh_h(), s.demand_veh_h(), 0.05 * s.demand_veh_h()) << s.id();
    EXPECT_GE(s.stats().legs(), 3u);
  }
  // A subset selection keeps ids stable: --limit 1 (below the number of
  // splits) builds the first by id; --limit 2 one map of each split.
  o.only_regex = "";
  o.limit = 1;
  auto inputs = BenchmarkInputs(o);
  ASSERT_TRUE(inputs.ok());
  ASSERT_EQ(inputs->size(), 1u);
  EXPECT_EQ((*inputs)[0].id, "test-intersection-map-10");
  o.limit = 2;
  inputs = BenchmarkInputs(o);
  ASSERT_TRUE(inputs.ok());
  ASSERT_EQ(inputs->size(), 2u);
  EXPECT_NE((*inputs)[0].split, (*inputs)[1].split);
  o.only_regex = "(";
  EXPECT_NE(BenchmarkInputs(o).status().message().find("--only"), std::string::npos);
  // --only restricts what is built, never what the catalog keeps: rebuilding
  // one of the two maps (forced) leaves the other's four scenarios listed.
  o.only_regex = "^train-intersection-map_47$";
  o.limit = 0;
  o.build.force = true;
  auto one = BuildBenchmark(o);
  ASSERT_TRUE(one.ok()) << one.status().ToString();
  EXPECT_EQ(one->built, 1u);
  EXPECT_EQ(one->kept_from_catalog, 4u);
  auto after = LoadCatalog(out.path());
  ASSERT_TRUE(after.ok());
  EXPECT_EQ(after->scenarios_size(), 8);
}

// Every scenario of a sample loads in SUMO and runs 300 steps with vehicles
// entering and leaving (the full sweep is `mtc-scenarios check`).
TEST(Build, SampleRunsThreeHundredStepsInSumo) {
  TempDir out;
  std::vector<SyntheticSpec> specs = TwoSpecs();
  specs.push_back(SyntheticSpec{});
  specs.back().legs = 3;
  specs.back().signals = true;
  auto summary = BuildSynthetic(specs, Options(out.path(), {400, 5000}));
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  std::vector<mtc::v1::Scenario> sample;
  auto catalog = LoadCatalog(out.path());
  ASSERT_TRUE(catalog.ok());
  for (const auto& s : catalog->scenarios()) sample.push_back(s);
  if (testing::HaveBenchmark()) {
    TempDir real;
    BenchmarkOptions o;
    o.manifest_path = testing::BenchmarkDir() + "/MANIFEST.csv";
    o.osm_dir = testing::BenchmarkDir() + "/osm";
    o.only_regex = "^test-roundabout-map-19-new$";
    o.build = Options(real.path(), {3000});
    auto rs = BuildBenchmark(o);
    ASSERT_TRUE(rs.ok()) << rs.status().ToString();
    ASSERT_TRUE(rs->rejections.empty()) << rs->rejections[0].reason;
    auto rc = LoadCatalog(real.path());
    ASSERT_TRUE(rc.ok());
    for (const auto& s : rc->scenarios()) {
      auto tools = FindSumoTools();
      ASSERT_TRUE(tools.ok());
      auto r = CheckScenario(*tools, real.path(), s, 300, real.path());
      ASSERT_TRUE(r.ok()) << r.status().ToString();
    }
  }
  auto tools = FindSumoTools();
  ASSERT_TRUE(tools.ok()) << tools.status().ToString();
  for (const auto& s : sample) {
    auto r = CheckScenario(*tools, out.path(), s, 300, out.path());
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_GT(r->inserted, 0u) << s.id();
    EXPECT_GT(r->arrived, 0u) << s.id();
    EXPECT_EQ(r->collisions, 0u) << s.id();
  }
}

}  // namespace
}  // namespace mtc::scenarios
