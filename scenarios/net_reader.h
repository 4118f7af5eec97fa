// Reads the parts of a SUMO .net.xml the topology statistics need (a real
// XML parse with pugixml): normal edges with their lanes, junctions,
// roundabouts, traffic lights and the location/projection header.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "common/status.h"

namespace mtc::scenarios {

struct Point {
  double x = 0, y = 0;
};

struct NetLane {
  std::string id;
  double length = 0;
  double speed = 0;
  bool allows_passenger = true;
  std::vector<Point> shape;
};

struct NetEdge {
  std::string id, from, to;
  std::vector<NetLane> lanes;  // all lanes, in index order
  int PassengerLanes() const;  // lanes a passenger car may use
};

struct NetJunction {
  std::string id, type;  // type: priority, traffic_light, dead_end, ...
  Point position;
  std::vector<Point> shape;
};

struct NetRoundabout {
  std::vector<std::string> nodes, edges;
};

struct NetLocation {
  Point net_offset;
  double conv_min_x = 0, conv_min_y = 0, conv_max_x = 0, conv_max_y = 0;
  double orig_min_x = 0, orig_min_y = 0, orig_max_x = 0, orig_max_y = 0;  // lon/lat when projected
  std::string proj_parameter;  // e.g. "+proj=utm +zone=31 ..."; "!" when not projected
};

struct Network {
  NetLocation location;
  std::vector<NetEdge> edges;          // normal edges only (no internal/crossing/walkingarea)
  std::vector<NetJunction> junctions;  // no internal junctions
  std::vector<NetRoundabout> roundabouts;
  int traffic_lights = 0;  // tlLogic elements
  std::map<std::string, size_t> edge_index, junction_index;
};

// Parses `path`. DataLoss names the file, the XML problem and its offset;
// InvalidArgument when the root is not <net>. Blocking; thread-safe.
StatusOr<Network> ReadNetwork(const std::string& path);

// Parses "x,y x,y ..." into points (invalid pairs are skipped).
std::vector<Point> ParseShape(const char* text);

}  // namespace mtc::scenarios
