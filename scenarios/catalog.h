// The scenario catalog: `<dir>/catalog.json` (protobuf JSON of
// mtc.v1.ScenarioCatalog), one directory per scenario with its own
// `scenario.json`; loading with validation, selection, path helpers.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/status.h"
#include "mtc/v1/jobs.pb.h"
#include "mtc/v1/scenario.pb.h"

namespace mtc::scenarios {

inline constexpr const char* kCatalogFile = "catalog.json";

// Reads and validates `<dir>/catalog.json`: every scenario has an id (unique),
// a topology, a demand, a split and paths, and its net and route files exist.
// Errors name the file and the scenario. Blocking; thread-safe.
StatusOr<mtc::v1::ScenarioCatalog> LoadCatalog(const std::string& dir);

// Writes `<dir>/catalog.json` atomically.
Status WriteCatalog(const std::string& dir, const mtc::v1::ScenarioCatalog& catalog);

// The scenarios matching the filters (empty = any; ANDed), sorted by id, at
// most `limit` (0 = all). Non-empty `ids` override the other filters. Same
// semantics as mtc.v1.ScenarioSelector. Pure.
std::vector<mtc::v1::Scenario> Select(const mtc::v1::ScenarioCatalog& catalog,
                                      const std::string& split, const std::string& category,
                                      const std::vector<std::string>& ids,
                                      const std::vector<uint32_t>& demands, uint32_t limit = 0);
std::vector<mtc::v1::Scenario> Select(const mtc::v1::ScenarioCatalog& catalog,
                                      const mtc::v1::ScenarioSelector& selector);

// Checks a selector against a catalog: split/category names are known, every
// id exists, and the selection is not empty. InvalidArgument names the field.
Status ValidateSelector(const mtc::v1::ScenarioCatalog& catalog,
                        const mtc::v1::ScenarioSelector& selector);

// `<catalog_dir>/<scenario.dir>`: the directory holding scenario.json.
std::string ScenarioDir(const std::string& catalog_dir, const mtc::v1::Scenario& scenario);
// The scenario's net and route files (ScenarioDir joined with its paths).
std::string NetPath(const std::string& catalog_dir, const mtc::v1::Scenario& scenario);
std::string RoutePath(const std::string& catalog_dir, const mtc::v1::Scenario& scenario);

// Protobuf JSON helpers (the format of every *.json file of a catalog).
std::string ToJson(const google::protobuf::Message& message);
Status FromJson(const std::string& json, google::protobuf::Message* message,
                const std::string& path);
// ReadFile + FromJson.
Status ReadJsonFile(const std::string& path, google::protobuf::Message* message);

}  // namespace mtc::scenarios
