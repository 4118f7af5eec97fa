#include "server/catalog_resolver.h"

#include <filesystem>

#include "scenarios/catalog.h"

namespace mtc::server {

ScenarioResolver MakeCatalogResolver(const std::string& catalog_dir) {
  return [catalog_dir](
             const mtc::v1::ScenarioSelector& sel) -> StatusOr<std::vector<ResolvedScenario>> {
    if (catalog_dir.empty()) {
      return FailedPrecondition("the server has no scenario catalog (start it with --catalog DIR)");
    }
    // Read on every job, so a catalog rebuilt while the server runs is used.
    auto catalog = scenarios::LoadCatalog(catalog_dir);
    if (!catalog.ok()) return catalog.status();
    auto st = scenarios::ValidateSelector(*catalog, sel);
    if (!st.ok()) {
      return Status(st.code(), st.message() + " (catalog " + catalog_dir + ")");
    }
    std::vector<ResolvedScenario> out;
    for (const auto& s : scenarios::Select(*catalog, sel)) {
      out.push_back({s.id(), scenarios::ScenarioDir(catalog_dir, s), s.stats().category()});
    }
    return out;
  };
}

}  // namespace mtc::server
