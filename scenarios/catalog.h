// The scenario catalog: `<dir>/catalog.json` (protobuf JSON of
// mtc.v1.ScenarioCatalog), one directory per scenario with its own
// `scenario.json`; loading with validation, selection, path helpers.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/proto_json.h"
#include "common/status.h"
#include "mtc/v1/jobs.pb.h"
#include "mtc/v1/scenario.pb.h"

namespace mtc::scenarios {

inline constexpr const char* kCatalogFile = "catalog.json";

// "intersection" / "roundabout" / "unspecified".
std::string CategoryName(mtc::v1::TopologyCategory category);
// Inverse of CategoryName; "" maps to UNSPECIFIED, unknown names too.
mtc::v1::TopologyCategory ParseCategory(const std::string& name);

// Reads and validates `<dir>/catalog.json`: every scenario has an id (unique),
// a topology, a demand, a split and paths, and its net and route files exist.
// Errors name the file and the scenario. Blocking; thread-safe.
StatusOr<mtc::v1::ScenarioCatalog> LoadCatalog(const std::string& dir);

// Writes `<dir>/catalog.json` atomically.
Status WriteCatalog(const std::string& dir, const mtc::v1::ScenarioCatalog& catalog);

// The entries of an existing `<dir>/catalog.json` whose scenario directory
// is still complete (scenario.json, net and route file), for merging: an
// empty catalog when there is none; DataLoss naming the file when it exists
// but does not parse (it is then left as it is and nothing is written).
StatusOr<mtc::v1::ScenarioCatalog> ExistingEntries(const std::string& dir);

// One writer of a catalog directory at a time: an exclusive flock on
// `<dir>/.catalog.lock`, held for the object's life. A second builder waits
// (saying so once, naming the holder's pid) and then merges into what the
// first one wrote, so no run loses another's entries.
class CatalogLock {
 public:
  static StatusOr<CatalogLock> Acquire(const std::string& dir);
  CatalogLock(CatalogLock&& other) noexcept : fd_(other.fd_) { other.fd_ = -1; }
  CatalogLock& operator=(CatalogLock&&) = delete;
  CatalogLock(const CatalogLock&) = delete;
  ~CatalogLock();

 private:
  explicit CatalogLock(int fd) : fd_(fd) {}
  int fd_ = -1;
};

// Removes topologies (by topology id, or by the id of one of its scenarios)
// from the catalog in `dir` and deletes their directories, under the lock.
// NotFound naming the ids the catalog does not know (nothing is removed
// then). Returns the scenario ids removed.
StatusOr<std::vector<std::string>> RemoveTopologies(const std::string& dir,
                                                    const std::vector<std::string>& ids);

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

// A scenario directory without scenario.json (tests, ad-hoc maps): its one
// *.net.xml and one *.rou.xml, as {net, routes} paths. InvalidArgument
// naming the counts when there are not exactly one of each. Read by the
// worker (worker/scenario.h) and by the server when it describes the
// directory's content (server/content.h).
struct PlainScenarioFiles {
  std::string net, routes;
};
StatusOr<PlainScenarioFiles> FindPlainScenarioFiles(const std::string& dir);

// Protobuf JSON (the format of every *.json file of a catalog): the one
// implementation in common/proto_json.h (pretty, proto field names, strict).
using mtc::FromJson;
using mtc::ReadJsonFile;
using mtc::ToJson;

}  // namespace mtc::scenarios
