// A scripted Simulator for unit tests of the logic around the seam: each
// Step() plays the next Frame (events + vehicles after the step) and records
// the commands it received.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "worker/simulator.h"

namespace mtc::worker::testing {

struct Frame {
  StepEvents events;
  std::vector<VehicleState> vehicles;  // in the network after the step
};

class FakeSimulator final : public Simulator {
 public:
  std::vector<Frame> frames;
  int fail_at_step = -1;  // Step number (1-based) that fails, -1 never
  std::string fail_message = "fake SUMO error";
  double allowed_speed = 13.89;
  int pending = 0;

  // Recorded commands.
  int starts = 0;
  SimLaunch last_launch;
  std::map<std::string, std::string> types;
  std::map<std::string, int> speed_modes;
  std::map<std::string, double> speeds;  // last command per vehicle
  int speed_commands = 0;                // SetSpeed calls
  int allowed_speed_queries = 0;         // AllowedSpeed calls
  std::vector<std::string> defined_types;
  bool lights_green = false;
  bool read_lanes = false;
  std::map<std::string, std::vector<std::string>> routes;  // vehicle -> edges (Route)

  Status Start(const SimLaunch& launch) override {
    ++starts;
    last_launch = launch;
    loaded_ = true;
    step_ = 0;
    current_.clear();
    lights_green = false;
    return Status::Ok();
  }
  void Close() override { loaded_ = false; }
  bool loaded() const override { return loaded_; }
  Status Step(StepEvents* events) override {
    ++step_;
    if (step_ == fail_at_step) return Internal(fail_message);
    if (step_ <= static_cast<int>(frames.size())) {
      *events = frames[step_ - 1].events;
      current_ = frames[step_ - 1].vehicles;
    } else {
      *events = StepEvents();
    }
    return Status::Ok();
  }
  double time_s() const override { return step_; }
  Status GetVehicles(std::vector<VehicleState>* out) override {
    *out = current_;
    return Status::Ok();
  }
  void SetReadLanes(bool on) override { read_lanes = on; }
  Status VehicleLane(const std::string& veh, std::string* lane, double* pos) override {
    for (const VehicleState& v : current_) {
      if (v.id != veh) continue;
      *lane = v.lane;
      *pos = v.lane_pos;
      return Status::Ok();
    }
    return NotFound("vehicle " + veh + " is not in the network");
  }
  StatusOr<std::vector<std::string>> Route(const std::string& veh) override {
    auto it = routes.find(veh);
    if (it == routes.end()) return std::vector<std::string>();
    return it->second;
  }
  int PendingCount() override { return pending; }
  Status DefineVehicleType(const std::string& id) override {
    defined_types.push_back(id);
    return Status::Ok();
  }
  Status SetVehicleType(const std::string& veh, const std::string& type) override {
    types[veh] = type;
    return Status::Ok();
  }
  Status SetSpeedMode(const std::string& veh, int mode) override {
    speed_modes[veh] = mode;
    return Status::Ok();
  }
  StatusOr<double> AllowedSpeed(const std::string&) override {
    ++allowed_speed_queries;
    return allowed_speed;
  }
  Status SetSpeed(const std::string& veh, double speed) override {
    ++speed_commands;
    speeds[veh] = speed;
    return Status::Ok();
  }
  Status HoldLightsGreen() override {
    lights_green = true;
    return Status::Ok();
  }

 private:
  bool loaded_ = false;
  int step_ = 0;
  std::vector<VehicleState> current_;
};

}  // namespace mtc::worker::testing
