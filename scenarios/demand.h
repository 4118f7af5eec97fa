// Demand: routes from fringe edges at a fixed flow (veh/h) for one hour,
// with randomTrips.py (--fringe-factor max, origin and destination on
// different arms) and duarouter, and a check that the realized demand is
// within tolerance of the level asked.
#pragma once

#include <cstdint>
#include <string>

#include "common/status.h"
#include "scenarios/tools.h"

namespace mtc::scenarios {

struct DemandOptions {
  uint32_t veh_per_hour = 1000;
  uint64_t seed = 1;
  double begin_s = 0;
  double end_s = 3600;
  double tolerance = 0.05;  // |realized - asked| / asked
  // randomTrips --min-distance: a trip's origin and destination fringe nodes
  // are at least this far apart, so that no trip leaves by the arm it came in
  // on (a two-way arm ends in one node; a divided arm's carriageways end a
  // few metres apart). Such trips go round the junction's one-way loops and
  // gridlocked small rings and triangles. Dropped (see DemandResult) when no
  // trip can satisfy it.
  double min_trip_distance_m = 25;
  double timeout_s = 300;  // per tool run
};

struct DemandResult {
  double realized_veh_h = 0;  // vehicles in the route file per hour
  uint32_t vehicles = 0;
  double period_s = 0;  // randomTrips -p used (after corrections)
  int attempts = 0;
  // No trip joins two different arms (the network has one way in and out), so
  // min_trip_distance_m was dropped and the trips come back out their arm.
  bool same_arm_trips = false;
};

// Writes `route_path` (and a trips file next to it, removed afterwards).
// Vehicles dropped by duarouter (unroutable pairs) are made up for by a
// shorter period, at most 3 tries; FailedPrecondition when the realized demand
// stays outside the tolerance, naming the level and the count. Blocking;
// thread-safe for distinct outputs.
StatusOr<DemandResult> GenerateDemand(const SumoTools& tools, const std::string& net_path,
                                      const std::string& route_path, const DemandOptions& options,
                                      std::string* log);

// Counts <vehicle> elements in a route file (real XML parse).
StatusOr<uint32_t> CountVehicles(const std::string& route_path);

}  // namespace mtc::scenarios
