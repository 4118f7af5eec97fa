// The three-scenario catalog the server tests run against (tests only):
// two test scenarios (one intersection, one roundabout) and one train
// scenario, each with placeholder net/route files (their content is not read).
#pragma once

#include <google/protobuf/util/json_util.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "common/file_util.h"
#include "mtc/v1/scenario.pb.h"

namespace mtc::server::test_support {

inline void WriteCatalog(const std::filesystem::path& dir) {
  mtc::v1::ScenarioCatalog catalog;
  struct S {
    const char* id;
    mtc::v1::Split split;
    mtc::v1::TopologyCategory cat;
  } list[] = {{"i1-1000", mtc::v1::SPLIT_TEST, mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION},
              {"r1-1000", mtc::v1::SPLIT_TEST, mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT},
              {"t1-1000", mtc::v1::SPLIT_TRAIN, mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION}};
  for (const auto& s : list) {
    auto* sc = catalog.add_scenarios();
    sc->set_id(s.id);
    sc->set_split(s.split);
    sc->mutable_stats()->set_category(s.cat);
    sc->set_demand_veh_h(1000);
    sc->set_dir(std::string("scenarios/") + s.id);
    sc->set_topology_id(std::string(s.id).substr(0, 2));
    sc->set_net_path("net.net.xml");
    sc->set_route_path("routes.rou.xml");
    ASSERT_TRUE(mtc::WriteFileAtomic((dir / sc->dir() / "net.net.xml").string(), "<net/>").ok());
    ASSERT_TRUE(
        mtc::WriteFileAtomic((dir / sc->dir() / "routes.rou.xml").string(), "<routes/>").ok());
    std::string json;
    ASSERT_TRUE(google::protobuf::util::MessageToJsonString(*sc, &json).ok());
    ASSERT_TRUE(mtc::WriteFileAtomic((dir / sc->dir() / "scenario.json").string(), json).ok());
  }
  std::string json;
  ASSERT_TRUE(google::protobuf::util::MessageToJsonString(catalog, &json).ok());
  ASSERT_TRUE(mtc::WriteFileAtomic((dir / "catalog.json").string(), json).ok());
}

}  // namespace mtc::server::test_support
