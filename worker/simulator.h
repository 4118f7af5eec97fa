// The simulator seam: what the worker needs from SUMO, nothing more.
//
// One implementation runs libsumo (worker/sumo_sim.h, the only code that
// includes libsumo headers); tests use a scripted fake (tests/worker). An
// implementation holds at most one loaded simulation at a time. Not
// thread-safe: one thread drives it.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/status.h"

namespace mtc::worker {

// How a simulation is started. Paths are absolute or relative to the cwd.
struct SimLaunch {
  std::string net_path;
  std::string route_path;
  uint64_t seed = 0;
  double step_length_s = 1.0;
  // Collisions: checked on junctions too; collided vehicles stand still for
  // `collision_stoptime_s`, then `collision_action` (SUMO's
  // --collision.action: remove|teleport|warn|none) happens.
  bool collision_check_junctions = true;
  std::string collision_action = "remove";
  double collision_stoptime_s = 10.0;
  double time_to_teleport_s = 300.0;  // SUMO's default; <0 disables teleports
  // Car-following model of the vehicle types the worker assigns (HV and RV).
  std::string car_follow_model = "IDM";
  // Extra sumo command-line arguments, appended last.
  std::vector<std::string> extra_args;
};

// Kinematic state of one vehicle in the network after the last step.
struct VehicleState {
  std::string id;
  double x = 0, y = 0;   // network coordinates (m), front bumper
  double angle_deg = 0;  // SUMO angle: degrees clockwise from north (+y)
  double speed = 0;      // m/s along the heading
  double waiting_s = 0;  // SUMO's current waiting time (speed < 0.1 m/s)
  // Filled only after SetReadLanes(true): the lane under the front bumper
  // (internal lanes start with ':') and the position along it (m).
  std::string lane;
  double lane_pos = 0;
};

struct CollisionEvent {
  std::string collider, victim;
  std::string type;  // SUMO's: "collision" (rear-end), "frontal", "junction", ...
  std::string lane;  // where SUMO placed it (may be empty)
};

// What happened during the last step.
struct StepEvents {
  std::vector<std::string> departed;  // inserted during the step
  std::vector<std::string> arrived;   // left the network (incl. removed)
  std::vector<CollisionEvent> collisions;
  int teleports_started = 0;
};

class Simulator {
 public:
  virtual ~Simulator() = default;

  // Starts a simulation (closing any loaded one). Blocking. Errors carry
  // SUMO's message (unreadable net/routes, bad options).
  virtual Status Start(const SimLaunch& launch) = 0;
  // Closes the loaded simulation; no-op when none is loaded.
  virtual void Close() = 0;
  virtual bool loaded() const = 0;

  // Advances one step and reports its events. Internal on a SUMO error
  // (its message is passed on); the simulation must then be closed.
  virtual Status Step(StepEvents* events) = 0;
  // Simulation time (s) after the last step.
  virtual double time_s() const = 0;
  // State of every vehicle in the network, in SUMO's order.
  virtual Status GetVehicles(std::vector<VehicleState>* out) = 0;
  // Whether GetVehicles fills VehicleState.lane/lane_pos (two more queries
  // per vehicle); off after Start.
  virtual void SetReadLanes(bool on) = 0;
  // The lane and position of one vehicle now; NotFound when it is not in the
  // network.
  virtual Status VehicleLane(const std::string& veh, std::string* lane, double* pos) = 0;
  // The edges of a vehicle's route.
  virtual StatusOr<std::vector<std::string>> Route(const std::string& veh) = 0;
  // Vehicles whose departure time has passed but that are not inserted yet.
  virtual int PendingCount() = 0;

  // Creates vehicle type `id` as a copy of SUMO's default passenger type.
  virtual Status DefineVehicleType(const std::string& id) = 0;
  virtual Status SetVehicleType(const std::string& veh, const std::string& type) = 0;
  virtual Status SetSpeedMode(const std::string& veh, int mode) = 0;
  // Maximum speed the vehicle may drive on its current lane (m/s).
  virtual StatusOr<double> AllowedSpeed(const std::string& veh) = 0;
  // Speed command for the next step (held until changed).
  virtual Status SetSpeed(const std::string& veh, double speed) = 0;
  // Holds every traffic light all-green (no signals) for the rest of the run.
  virtual Status HoldLightsGreen() = 0;
};

}  // namespace mtc::worker
