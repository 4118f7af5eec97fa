// Catalog updates are merges under a lock (issue 17): builds into one
// directory keep each other's entries, sequentially and concurrently;
// removal is explicit; a catalog.json that does not parse is never replaced.
// Real SUMO tools on synthetic topologies.
#include <gtest/gtest.h>

#include <filesystem>
#include <set>
#include <thread>

#include "common/file_util.h"
#include "scenarios/build.h"
#include "scenarios/catalog.h"
#include "scenarios/synthetic.h"
#include "tests/scenarios/test_util.h"

namespace mtc::scenarios {
namespace {

namespace fs = std::filesystem;
using testing::TempDir;

SyntheticSpec Intersection(uint32_t legs = 4) {
  SyntheticSpec s;
  s.legs = legs;
  return s;
}
SyntheticSpec Roundabout() {
  SyntheticSpec s;
  s.category = mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT;
  s.split = mtc::v1::SPLIT_TEST;
  return s;
}
BuildOptions Options(const std::string& out) {
  BuildOptions o;
  o.out_dir = out;
  o.demands = {1000};
  o.jobs = 1;
  return o;
}
std::set<std::string> Topologies(const std::string& dir) {
  auto c = LoadCatalog(dir);
  EXPECT_TRUE(c.ok()) << c.status().ToString();
  std::set<std::string> out;
  if (c.ok()) {
    for (const auto& s : c->scenarios()) out.insert(s.topology_id());
  }
  return out;
}

TEST(CatalogMerge, SequentialBuildsIntoOneCatalogKeepBoth) {
  TempDir out;
  auto a = BuildSynthetic({Intersection()}, Options(out.path()));
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  auto b = BuildSynthetic({Roundabout()}, Options(out.path()));
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  EXPECT_EQ(b->kept_from_catalog, 1u);
  EXPECT_EQ(b->scenarios, 2u);
  EXPECT_EQ(Topologies(out.path()),
            (std::set<std::string>{Intersection().Id(), Roundabout().Id()}));
  // Building one of them again replaces only its own entries.
  auto again = BuildSynthetic({Intersection()}, Options(out.path()));
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->reused, 1u);
  EXPECT_EQ(Topologies(out.path()).size(), 2u);
}

TEST(CatalogMerge, ConcurrentBuildsIntoOneCatalogKeepBoth) {
  TempDir out;
  StatusOr<BuildSummary> a = InvalidArgument("not run"), b = InvalidArgument("not run");
  std::thread ta([&] { a = BuildSynthetic({Intersection(3)}, Options(out.path())); });
  std::thread tb([&] { b = BuildSynthetic({Roundabout()}, Options(out.path())); });
  ta.join();
  tb.join();
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  EXPECT_EQ(Topologies(out.path()),
            (std::set<std::string>{Intersection(3).Id(), Roundabout().Id()}));
  EXPECT_EQ(a->kept_from_catalog + b->kept_from_catalog, 1u) << "the second merged the first";
}

TEST(CatalogMerge, RemoveIsExplicitAndNamesUnknownIds) {
  TempDir out;
  ASSERT_TRUE(BuildSynthetic({Intersection(), Roundabout()}, Options(out.path())).ok());
  const std::string before = *ReadFile(out / "catalog.json");
  auto unknown = RemoveTopologies(out.path(), {Intersection().Id(), "no-such-map"});
  ASSERT_FALSE(unknown.ok());
  EXPECT_NE(unknown.status().message().find("no-such-map"), std::string::npos);
  EXPECT_EQ(*ReadFile(out / "catalog.json"), before) << "nothing removed on a refusal";
  // By a scenario id: its whole topology goes, directories included.
  auto removed = RemoveTopologies(out.path(), {Intersection().Id() + "-1000"});
  ASSERT_TRUE(removed.ok()) << removed.status().ToString();
  EXPECT_EQ(*removed, std::vector<std::string>{Intersection().Id() + "-1000"});
  EXPECT_EQ(Topologies(out.path()), std::set<std::string>{Roundabout().Id()});
  EXPECT_FALSE(fs::exists(out / ("scenarios/" + Intersection().Id() + "-1000")));
  EXPECT_FALSE(fs::exists(out / ("topologies/" + Intersection().Id())));
  EXPECT_TRUE(fs::exists(out / ("topologies/" + Roundabout().Id())));
}

TEST(CatalogMerge, UnreadableCatalogIsLeftAsItIsAndNothingIsBuilt) {
  TempDir out;
  ASSERT_TRUE(WriteFileAtomic(out / "catalog.json", "{ not json").ok());
  auto r = BuildSynthetic({Intersection()}, Options(out.path()));
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("catalog.json"), std::string::npos) << r.status().ToString();
  EXPECT_EQ(*ReadFile(out / "catalog.json"), "{ not json");
  EXPECT_FALSE(fs::exists(out / "topologies"));
}

}  // namespace
}  // namespace mtc::scenarios
