#include "scenarios/catalog.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "common/file_util.h"
#include "tests/scenarios/test_util.h"

namespace mtc::scenarios {
namespace {

using testing::TempDir;

mtc::v1::Scenario Make(const std::string& topo, uint32_t demand, mtc::v1::Split split,
                       mtc::v1::TopologyCategory category) {
  mtc::v1::Scenario s;
  s.set_topology_id(topo);
  s.set_demand_veh_h(demand);
  s.set_id(topo + "-" + std::to_string(demand));
  s.set_split(split);
  s.mutable_stats()->set_category(category);
  s.set_dir("scenarios/" + s.id());
  s.set_net_path("../../topologies/" + topo + "/net.net.xml");
  s.set_route_path("routes.rou.xml");
  return s;
}

mtc::v1::ScenarioCatalog Sample() {
  mtc::v1::ScenarioCatalog c;
  for (uint32_t d : {400, 1000, 3000, 5000}) {
    *c.add_scenarios() =
        Make("b-int", d, mtc::v1::SPLIT_TRAIN, mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION);
    *c.add_scenarios() =
        Make("a-rb", d, mtc::v1::SPLIT_TEST, mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT);
  }
  return c;
}

std::vector<std::string> Ids(const std::vector<mtc::v1::Scenario>& v) {
  std::vector<std::string> ids;
  for (const auto& s : v) ids.push_back(s.id());
  return ids;
}

TEST(Select, FiltersAreAndedAndSortedById) {
  auto c = Sample();
  EXPECT_EQ(Select(c, "", "", {}, {}).size(), 8u);
  EXPECT_EQ(Ids(Select(c, "test", "", {}, {})),
            (std::vector<std::string>{"a-rb-1000", "a-rb-3000", "a-rb-400", "a-rb-5000"}));
  EXPECT_EQ(Ids(Select(c, "train", "intersection", {}, {3000, 400})),
            (std::vector<std::string>{"b-int-3000", "b-int-400"}));
  EXPECT_TRUE(Select(c, "train", "roundabout", {}, {}).empty());
  EXPECT_EQ(Ids(Select(c, "", "", {}, {}, 3)),
            (std::vector<std::string>{"a-rb-1000", "a-rb-3000", "a-rb-400"}));
  // ids override the other filters.
  EXPECT_EQ(Ids(Select(c, "test", "roundabout", {"b-int-400"}, {5000})),
            (std::vector<std::string>{"b-int-400"}));
  mtc::v1::ScenarioSelector sel;
  sel.set_category("roundabout");
  sel.add_demands(5000);
  EXPECT_EQ(Ids(Select(c, sel)), (std::vector<std::string>{"a-rb-5000"}));
}

TEST(Select, ValidateSelectorNamesTheField) {
  auto c = Sample();
  mtc::v1::ScenarioSelector sel;
  EXPECT_TRUE(ValidateSelector(c, sel).ok());
  sel.set_split("validation");
  EXPECT_NE(ValidateSelector(c, sel).message().find("selector.split"), std::string::npos);
  sel.set_split("");
  sel.add_ids("nope-400");
  EXPECT_NE(ValidateSelector(c, sel).message().find("unknown scenario 'nope-400'"),
            std::string::npos);
  mtc::v1::ScenarioSelector none;
  none.add_demands(123);
  EXPECT_FALSE(ValidateSelector(c, none).ok());
}

TEST(Catalog, RoundTripAndValidation) {
  TempDir dir;
  auto c = Sample();
  for (const auto& s : c.scenarios()) {
    testing::WriteText(NetPath(dir.path(), s), "<net/>");
    testing::WriteText(RoutePath(dir.path(), s), "<routes/>");
  }
  EXPECT_EQ(NetPath(dir.path(), c.scenarios(0)), dir.path() + "/topologies/b-int/net.net.xml");
  EXPECT_EQ(ScenarioDir(dir.path(), c.scenarios(0)), dir.path() + "/scenarios/b-int-400");
  ASSERT_TRUE(WriteCatalog(dir.path(), c).ok());
  auto loaded = LoadCatalog(dir.path());
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  EXPECT_EQ(loaded->SerializeAsString(), c.SerializeAsString());

  // A missing route file, a duplicate id, a missing split, broken JSON.
  std::filesystem::remove(RoutePath(dir.path(), c.scenarios(1)));
  auto missing = LoadCatalog(dir.path());
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("catalog.json"), std::string::npos);
  EXPECT_NE(missing.status().message().find("a-rb-400"), std::string::npos)
      << missing.status().message();
  testing::WriteText(RoutePath(dir.path(), c.scenarios(1)), "<routes/>");

  auto dup = c;
  *dup.add_scenarios() = c.scenarios(0);
  ASSERT_TRUE(WriteCatalog(dir.path(), dup).ok());
  EXPECT_NE(LoadCatalog(dir.path()).status().message().find("duplicate id"), std::string::npos);
  auto nosplit = c;
  nosplit.mutable_scenarios(2)->set_split(mtc::v1::SPLIT_UNSPECIFIED);
  ASSERT_TRUE(WriteCatalog(dir.path(), nosplit).ok());
  EXPECT_NE(LoadCatalog(dir.path()).status().message().find("no split"), std::string::npos);
  testing::WriteText(dir / "catalog.json", "{\"scenarios\": [ {\"id\": 3");
  auto broken = LoadCatalog(dir.path());
  EXPECT_EQ(broken.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(broken.status().message().find("catalog.json"), std::string::npos);
  testing::WriteText(dir / "catalog.json", "{\"scenarioz\": []}");
  EXPECT_FALSE(LoadCatalog(dir.path()).ok());
  EXPECT_EQ(LoadCatalog(dir / "nowhere").status().code(), StatusCode::kNotFound);
}

}  // namespace
}  // namespace mtc::scenarios
