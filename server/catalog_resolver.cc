#include "server/catalog_resolver.h"

#include <google/protobuf/util/json_util.h>

#include <algorithm>
#include <filesystem>
#include <set>

#include "common/file_util.h"
#include "mtc/v1/scenario.pb.h"

namespace mtc::server {
namespace {

namespace fs = std::filesystem;

StatusOr<mtc::v1::ScenarioCatalog> ReadCatalog(const std::string& dir) {
  std::string path = (fs::path(dir) / "catalog.json").string();
  auto text = ReadFile(path);
  if (!text.ok()) return NotFound("scenario catalog " + path + " not found (build it with mtc-scenarios)");
  mtc::v1::ScenarioCatalog catalog;
  google::protobuf::util::JsonParseOptions opts;
  opts.ignore_unknown_fields = true;
  auto st = google::protobuf::util::JsonStringToMessage(*text, &catalog, opts);
  if (!st.ok()) return DataLoss(path + ": " + std::string(st.message()));
  return catalog;
}

bool Matches(const mtc::v1::Scenario& s, const mtc::v1::ScenarioSelector& sel) {
  if (!sel.split().empty()) {
    auto want = sel.split() == "train" ? mtc::v1::SPLIT_TRAIN
                : sel.split() == "test" ? mtc::v1::SPLIT_TEST
                                        : mtc::v1::SPLIT_UNSPECIFIED;
    if (s.split() != want) return false;
  }
  if (!sel.category().empty()) {
    auto want = sel.category() == "intersection" ? mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION
                : sel.category() == "roundabout" ? mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT
                                                 : mtc::v1::TOPOLOGY_CATEGORY_UNSPECIFIED;
    if (s.stats().category() != want) return false;
  }
  if (sel.demands_size() > 0 &&
      std::find(sel.demands().begin(), sel.demands().end(), s.demand_veh_h()) ==
          sel.demands().end()) {
    return false;
  }
  return true;
}

}  // namespace

ScenarioResolver MakeCatalogResolver(const std::string& catalog_dir) {
  return [catalog_dir](const mtc::v1::ScenarioSelector& sel)
             -> StatusOr<std::vector<ResolvedScenario>> {
    if (catalog_dir.empty()) {
      return FailedPrecondition("the server has no scenario catalog (start it with --catalog DIR)");
    }
    if (!sel.split().empty() && sel.split() != "train" && sel.split() != "test") {
      return InvalidArgument("split must be train, test or empty, got '" + sel.split() + "'");
    }
    if (!sel.category().empty() && sel.category() != "intersection" &&
        sel.category() != "roundabout") {
      return InvalidArgument("category must be intersection, roundabout or empty, got '" +
                             sel.category() + "'");
    }
    auto catalog = ReadCatalog(catalog_dir);
    if (!catalog.ok()) return catalog.status();
    std::vector<const mtc::v1::Scenario*> picked;
    if (sel.ids_size() > 0) {
      for (const auto& id : sel.ids()) {
        auto it = std::find_if(catalog->scenarios().begin(), catalog->scenarios().end(),
                               [&](const auto& s) { return s.id() == id; });
        if (it == catalog->scenarios().end()) {
          return NotFound("scenario '" + id + "' is not in the catalog " + catalog_dir);
        }
        picked.push_back(&*it);
      }
    } else {
      for (const auto& s : catalog->scenarios()) {
        if (Matches(s, sel)) picked.push_back(&s);
      }
      std::sort(picked.begin(), picked.end(), [](auto* a, auto* b) { return a->id() < b->id(); });
      if (sel.limit() > 0 && picked.size() > sel.limit()) picked.resize(sel.limit());
    }
    if (picked.empty()) {
      return NotFound("no scenario of the catalog " + catalog_dir + " matches split='" +
                      sel.split() + "' category='" + sel.category() + "'");
    }
    std::vector<ResolvedScenario> out;
    for (const auto* s : picked) {
      std::string dir = (fs::path(catalog_dir) / s->dir()).lexically_normal().string();
      if (!fs::exists(fs::path(dir) / "scenario.json")) {
        return NotFound("scenario '" + s->id() + "': " + dir + "/scenario.json is missing");
      }
      out.push_back({s->id(), dir, s->stats().category()});
    }
    return out;
  };
}

}  // namespace mtc::server
