// Topology statistics computed from a SUMO network (never from labels): the
// control zone (the map's junction or roundabout nearest its centre), its
// category, legs, incoming/outgoing lanes, junction ids, centre and radius.
#pragma once

#include <optional>
#include <string>

#include "common/status.h"
#include "mtc/v1/scenario.pb.h"
#include "scenarios/catalog.h"  // CategoryName, ParseCategory
#include "scenarios/net_reader.h"

namespace mtc::scenarios {

// What is known about the map besides its network.
struct TopologyHints {
  // Geographic bounds of the source map (OSM <bounds> or the manifest);
  // their centre, projected, is where the control zone is looked for.
  // Without them the centre of the network's boundary is used.
  std::optional<mtc::v1::Bounds> geo_bounds;
  std::string country;       // ISO alpha-2 or empty
  std::string source_label;  // upstream category label, may be empty
};

struct TopologyAnalysis {
  mtc::v1::TopologyStats stats;
  // How the zone was found: "roundabout-element" (netconvert's roundabout),
  // "ring" (a one-way cycle with curved edges) or "intersection".
  std::string zone_kind;
};

// Finds the control zone and computes the statistics. InvalidArgument when
// the network has no drivable edges or no junction with at least 3 legs.
// Pure; thread-safe.
StatusOr<TopologyAnalysis> AnalyzeTopology(const Network& net, const TopologyHints& hints);

}  // namespace mtc::scenarios
