// Import: one map (OSM, an existing .net.xml, or plain node/edge XML) -> a
// SUMO network via netconvert, with the benchmark's fixed options.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "common/status.h"
#include "mtc/v1/scenario.pb.h"
#include "scenarios/tools.h"

namespace mtc::scenarios {

enum class SourceKind { kOsm, kNet, kPlain };

struct MapSource {
  SourceKind kind = SourceKind::kOsm;
  std::vector<std::string> files;  // kOsm/kNet: one file; kPlain: nodes file, edges file
};

// The netconvert processing options of every import (the TL variant:
// passenger roads only, roundabouts guessed, junctions joined, isolated edges
// removed, no turnarounds, signals kept as static programs).
const std::vector<std::string>& NetconvertOptions();
// The same, joined with spaces (recorded in every scenario).
std::string NetconvertOptionsString();

// Checks an OSM file before import with a real XML parse: DataLoss names the
// file, the byte offset/line and the XML problem (truncated, empty, not
// XML); InvalidArgument when the root is not <osm> or it has no road a
// passenger car may use. Returns the file's <bounds> when it has them.
StatusOr<std::optional<mtc::v1::Bounds>> ValidateOsm(const std::string& path);

// Runs netconvert on `source`, writing `net_path` and appending netconvert's
// stderr to `log`. Errors name the source file and carry netconvert's stderr
// tail. Blocking; thread-safe (distinct outputs).
Status ImportNetwork(const SumoTools& tools, const MapSource& source, const std::string& net_path,
                     std::string* log, double timeout_s = 300);

}  // namespace mtc::scenarios
