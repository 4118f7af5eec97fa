// Scripted-episode helpers shared by the Env tests: a control zone around
// the origin, hand-placed vehicles, constant actions.
#pragma once

#include <Eigen/Core>
#include <string>

#include "worker/scenario.h"
#include "worker/simulator.h"

namespace mtc::worker::testing {

inline ScenarioInfo Zone() {
  ScenarioInfo s;
  s.scenario.set_id("fake");
  s.zone_x = 0;
  s.zone_y = 0;
  s.zone_radius_m = 30;
  s.max_lane_speed = 20;
  return s;
}

inline VehicleState V(const std::string& id, double x, double y, double speed = 5, double wait = 0,
                      double angle = 0) {
  VehicleState v;
  v.id = id;
  v.x = x;
  v.y = y;
  v.speed = speed;
  v.waiting_s = wait;
  v.angle_deg = angle;
  return v;
}

inline Eigen::MatrixXf Actions(int n, float a) { return Eigen::MatrixXf::Constant(1, n, a); }

}  // namespace mtc::worker::testing
