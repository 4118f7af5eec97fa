// ScenarioResolver over a scenario catalog directory (catalog.json written by
// mtc-scenarios). The catalog is re-read when its file changes, so a catalog
// rebuilt while the server runs is picked up by the next job.
#pragma once

#include <string>

#include "server/server.h"

namespace mtc::server {

// A resolver for `catalog_dir`. With an empty dir every job fails with a
// clear "no catalog" reason.
ScenarioResolver MakeCatalogResolver(const std::string& catalog_dir);

}  // namespace mtc::server
