// Synthetic topologies for tests and offline demos: parametric k-leg
// intersections and roundabouts, written as plain SUMO XML (nodes, edges)
// and built by the same pipeline as the real maps (netconvert, stats,
// demand, catalog).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/status.h"
#include "mtc/v1/scenario.pb.h"
#include "scenarios/build.h"

namespace mtc::scenarios {

struct SyntheticSpec {
  mtc::v1::TopologyCategory category = mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION;
  uint32_t legs = 4;   // 3..12
  uint32_t lanes = 1;  // lanes per direction on each arm, 1..4
  mtc::v1::Split split = mtc::v1::SPLIT_TRAIN;
  bool signals = false;  // intersection centre as a traffic light
  double arm_length_m = 200;
  double ring_radius_m = 25;  // roundabouts
  double speed_m_s = 13.89;
  // "synth-intersection-4leg", "synth-roundabout-5leg-2lane", ...
  std::string Id() const;
};

// Parses "KIND:LEGS[:LANES][:SPLIT][:tl]" (e.g. "roundabout:5:1:test");
// InvalidArgument names the bad part.
StatusOr<SyntheticSpec> ParseSyntheticSpec(const std::string& text);

// Writes `<dir>/<id>.nod.xml` and `<dir>/<id>.edg.xml`; returns the input
// for BuildTopologies. InvalidArgument for out-of-range parameters.
StatusOr<TopologyInput> WriteSyntheticSource(const SyntheticSpec& spec, const std::string& dir);

// Writes the sources under `<out_dir>/sources/` and builds them.
StatusOr<BuildSummary> BuildSynthetic(const std::vector<SyntheticSpec>& specs,
                                      const BuildOptions& options);

}  // namespace mtc::scenarios
