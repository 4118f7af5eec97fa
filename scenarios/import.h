// Import: one map (OSM, an existing .net.xml, or plain node/edge XML) -> a
// SUMO network via netconvert, with the benchmark's fixed options.
#pragma once

#include <optional>
#include <set>
#include <string>
#include <vector>

#include "common/status.h"
#include "mtc/v1/scenario.pb.h"
#include "scenarios/net_reader.h"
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

// Ids of the OSM ways tagged junction=roundabout or junction=circular.
// DataLoss/NotFound name the file as ValidateOsm does. Blocking.
StatusOr<std::set<std::string>> OsmRoundaboutWays(const std::string& osm_path);

// The closed one-way rings of `net` made only of edges imported from
// `way_ids` (netconvert names them "[-]WAY[#N]") that are not yet a
// <roundabout> element, each with its edges in driving order and the nodes
// they start at. netconvert 1.15 drops an OSM roundabout once the removed
// non-passenger roads leave it with fewer than 3 attached roads (its guesser
// needs 3), and such a ring then gets no roundabout right of way. Pure.
std::vector<NetRoundabout> MissingRoundabouts(const Network& net,
                                              const std::set<std::string>& way_ids);

// Runs netconvert on `source`, writing `net_path` and appending netconvert's
// stderr to `log`. For OSM, the rings MissingRoundabouts finds are given back
// to the network as <roundabout> elements (a second netconvert pass on the
// network, logged). Errors name the source file and carry netconvert's stderr
// tail. Blocking; thread-safe (distinct outputs).
Status ImportNetwork(const SumoTools& tools, const MapSource& source, const std::string& net_path,
                     std::string* log, double timeout_s = 300);

}  // namespace mtc::scenarios
