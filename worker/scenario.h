// A scenario directory, as the worker reads it.
//
// Either `<dir>/scenario.json` (protobuf JSON of mtc.v1.Scenario; net_path and
// route_path relative to dir), or - for tests and ad-hoc maps - a directory
// without scenario.json holding exactly one *.net.xml and one *.rou.xml. In
// both cases the network file is scanned for its junctions and lane speeds, so
// that the control zone (centre, radius) is known even when the scenario does
// not state it: then the zone is the disc around the non-dead-end junctions.
#pragma once

#include <string>
#include <vector>

#include "common/status.h"
#include "mtc/v1/scenario.pb.h"

namespace mtc::worker {

struct ScenarioInfo {
  mtc::v1::Scenario scenario;  // as read (or synthesized for a plain dir)
  std::string dir;
  std::string net_path;  // resolved paths
  std::string route_path;
  double zone_x = 0, zone_y = 0, zone_radius_m = 0;
  double max_lane_speed = 0;  // fastest lane in the network (m/s)
  bool has_signals = false;
  int junctions = 0;  // non-internal, non-dead-end junctions
};

// Reads the scenario in `dir`. NotFound for a missing dir/file, DataLoss for
// an unparseable scenario.json or a network without junctions or lanes,
// InvalidArgument for an ambiguous plain dir. Blocking (reads files).
StatusOr<ScenarioInfo> LoadScenarioDir(const std::string& dir);

}  // namespace mtc::worker
