#include "scenarios/catalog.h"

#include <google/protobuf/util/json_util.h>

#include <algorithm>
#include <filesystem>
#include <set>

#include "common/file_util.h"
#include "scenarios/manifest.h"
#include "scenarios/topology.h"

namespace mtc::scenarios {

namespace fs = std::filesystem;

std::string ToJson(const google::protobuf::Message& message) {
  google::protobuf::util::JsonPrintOptions opts;
  opts.add_whitespace = true;
  opts.preserve_proto_field_names = true;
  std::string out;
  auto st = google::protobuf::util::MessageToJsonString(message, &out, opts);
  MTC_CHECK(st.ok(), "MessageToJsonString failed: " + std::string(st.message()));
  return out;
}

Status FromJson(const std::string& json, google::protobuf::Message* message,
                const std::string& path) {
  google::protobuf::util::JsonParseOptions opts;
  opts.ignore_unknown_fields = false;
  auto st = google::protobuf::util::JsonStringToMessage(json, message, opts);
  if (!st.ok()) {
    return DataLoss(path + ": not a valid " + message->GetDescriptor()->full_name() + ": " +
                    std::string(st.message()));
  }
  return Status::Ok();
}

Status ReadJsonFile(const std::string& path, google::protobuf::Message* message) {
  auto text = ReadFile(path);
  if (!text.ok()) return text.status();
  return FromJson(*text, message, path);
}

std::string ScenarioDir(const std::string& catalog_dir, const mtc::v1::Scenario& scenario) {
  return (fs::path(catalog_dir) / scenario.dir()).lexically_normal().string();
}

std::string NetPath(const std::string& catalog_dir, const mtc::v1::Scenario& scenario) {
  return (fs::path(ScenarioDir(catalog_dir, scenario)) / scenario.net_path())
      .lexically_normal()
      .string();
}

std::string RoutePath(const std::string& catalog_dir, const mtc::v1::Scenario& scenario) {
  return (fs::path(ScenarioDir(catalog_dir, scenario)) / scenario.route_path())
      .lexically_normal()
      .string();
}

StatusOr<mtc::v1::ScenarioCatalog> LoadCatalog(const std::string& dir) {
  std::string path = (fs::path(dir) / kCatalogFile).string();
  mtc::v1::ScenarioCatalog catalog;
  MTC_RETURN_IF_ERROR(ReadJsonFile(path, &catalog));
  std::set<std::string> ids;
  for (int i = 0; i < catalog.scenarios_size(); ++i) {
    const auto& s = catalog.scenarios(i);
    std::string where = path + ": scenario " + std::to_string(i) + " ('" + s.id() + "')";
    if (s.id().empty()) return InvalidArgument(where + ": empty id");
    if (!ids.insert(s.id()).second) return InvalidArgument(where + ": duplicate id");
    if (s.topology_id().empty()) return InvalidArgument(where + ": empty topology_id");
    if (s.demand_veh_h() == 0) return InvalidArgument(where + ": demand_veh_h is 0");
    if (s.split() == mtc::v1::SPLIT_UNSPECIFIED) return InvalidArgument(where + ": no split");
    if (s.dir().empty() || s.net_path().empty() || s.route_path().empty()) {
      return InvalidArgument(where + ": dir, net_path and route_path must be set");
    }
    std::error_code ec;
    for (const std::string& file : {NetPath(dir, s), RoutePath(dir, s)}) {
      if (!fs::is_regular_file(file, ec)) return NotFound(where + ": missing file " + file);
    }
  }
  return catalog;
}

Status WriteCatalog(const std::string& dir, const mtc::v1::ScenarioCatalog& catalog) {
  return WriteFileAtomic((fs::path(dir) / kCatalogFile).string(), ToJson(catalog));
}

std::vector<mtc::v1::Scenario> Select(const mtc::v1::ScenarioCatalog& catalog,
                                      const std::string& split, const std::string& category,
                                      const std::vector<std::string>& ids,
                                      const std::vector<uint32_t>& demands, uint32_t limit) {
  std::set<std::string> wanted(ids.begin(), ids.end());
  std::vector<mtc::v1::Scenario> out;
  for (const auto& s : catalog.scenarios()) {
    if (!wanted.empty()) {
      if (!wanted.count(s.id())) continue;
    } else {
      if (!split.empty() && SplitName(s.split()) != split) continue;
      if (!category.empty() && CategoryName(s.stats().category()) != category) continue;
      if (!demands.empty() &&
          std::find(demands.begin(), demands.end(), s.demand_veh_h()) == demands.end())
        continue;
    }
    out.push_back(s);
  }
  std::sort(out.begin(), out.end(),
            [](const mtc::v1::Scenario& a, const mtc::v1::Scenario& b) { return a.id() < b.id(); });
  if (limit > 0 && out.size() > limit) out.resize(limit);
  return out;
}

std::vector<mtc::v1::Scenario> Select(const mtc::v1::ScenarioCatalog& catalog,
                                      const mtc::v1::ScenarioSelector& selector) {
  return Select(catalog, selector.split(), selector.category(),
                {selector.ids().begin(), selector.ids().end()},
                {selector.demands().begin(), selector.demands().end()}, selector.limit());
}

Status ValidateSelector(const mtc::v1::ScenarioCatalog& catalog,
                        const mtc::v1::ScenarioSelector& selector) {
  if (!selector.split().empty() && ParseSplit(selector.split()) == mtc::v1::SPLIT_UNSPECIFIED) {
    return InvalidArgument("selector.split: expected train, test or empty, got '" +
                           selector.split() + "'");
  }
  if (!selector.category().empty() &&
      ParseCategory(selector.category()) == mtc::v1::TOPOLOGY_CATEGORY_UNSPECIFIED) {
    return InvalidArgument("selector.category: expected intersection, roundabout or empty, got '" +
                           selector.category() + "'");
  }
  std::set<std::string> known;
  for (const auto& s : catalog.scenarios()) known.insert(s.id());
  for (const auto& id : selector.ids()) {
    if (!known.count(id)) return InvalidArgument("selector.ids: unknown scenario '" + id + "'");
  }
  if (Select(catalog, selector).empty()) return InvalidArgument("selector matches no scenario");
  return Status::Ok();
}

}  // namespace mtc::scenarios
