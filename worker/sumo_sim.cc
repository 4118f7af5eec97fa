#include "worker/sumo_sim.h"

#include <libsumo/libsumo.h>

#include <atomic>
#include <exception>

namespace mtc::worker {
namespace {

// SUMO_const_haltingSpeed: below it a vehicle counts as waiting.
constexpr double kHaltingSpeed = 0.1;

// libsumo holds one simulation per process.
std::atomic<bool> g_libsumo_in_use{false};

std::string Num(double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.6g", v);
  return buf;
}

Status SumoError(const std::string& what, const std::exception& e) {
  return Internal("SUMO: " + what + ": " + e.what());
}

}  // namespace

LibsumoSimulator::~LibsumoSimulator() { Close(); }

std::vector<std::string> LibsumoSimulator::CommandLine(const SimLaunch& launch) {
  std::vector<std::string> cmd = {"sumo", "--net-file", launch.net_path};
  if (!launch.route_path.empty()) {
    cmd.insert(cmd.end(), {"--route-files", launch.route_path});
  }
  cmd.insert(cmd.end(), {"--seed",
                         std::to_string(launch.seed),
                         "--step-length",
                         Num(launch.step_length_s),
                         "--collision.action",
                         launch.collision_action,
                         "--collision.stoptime",
                         Num(launch.collision_stoptime_s),
                         "--time-to-teleport",
                         Num(launch.time_to_teleport_s),
                         "--default.carfollowmodel",
                         launch.car_follow_model,
                         "--no-step-log",
                         "true",
                         "--no-warnings",
                         "true",
                         "--duration-log.disable",
                         "true",
                         "--verbose",
                         "false",
                         "--xml-validation",
                         "never"});
  if (launch.collision_check_junctions)
    cmd.insert(cmd.end(), {"--collision.check-junctions", "true"});
  cmd.insert(cmd.end(), launch.extra_args.begin(), launch.extra_args.end());
  return cmd;
}

Status LibsumoSimulator::Start(const SimLaunch& launch) {
  Close();
  bool expected = false;
  MTC_CHECK(g_libsumo_in_use.compare_exchange_strong(expected, true),
            "a second LibsumoSimulator is loaded in this process");
  command_ = CommandLine(launch);
  try {
    libsumo::Simulation::start(command_);
  } catch (const std::exception& e) {
    g_libsumo_in_use = false;
    try {
      libsumo::Simulation::close();
    } catch (...) {
    }
    return SumoError("start " + launch.net_path, e);
  }
  loaded_ = true;
  time_s_ = libsumo::Simulation::getTime();
  return Status::Ok();
}

void LibsumoSimulator::Close() {
  if (!loaded_) return;
  try {
    libsumo::Simulation::close();
  } catch (...) {
    // Closing after a SUMO error may throw again; the simulation is gone.
  }
  loaded_ = false;
  g_libsumo_in_use = false;
}

Status LibsumoSimulator::Step(StepEvents* ev) {
  MTC_CHECK(loaded_, "Step without a loaded simulation");
  try {
    libsumo::Simulation::step();
    time_s_ = libsumo::Simulation::getTime();
    ev->departed = libsumo::Simulation::getDepartedIDList();
    ev->arrived = libsumo::Simulation::getArrivedIDList();
    ev->collisions.clear();
    if (libsumo::Simulation::getCollidingVehiclesNumber() > 0) {
      for (const auto& c : libsumo::Simulation::getCollisions()) {
        ev->collisions.push_back({c.collider, c.victim});
      }
    }
    ev->teleports_started = libsumo::Simulation::getStartingTeleportNumber();
  } catch (const std::exception& e) {
    return SumoError("step at t=" + Num(time_s_), e);
  }
  return Status::Ok();
}

Status LibsumoSimulator::GetVehicles(std::vector<VehicleState>* out) {
  try {
    std::vector<std::string> ids = libsumo::Vehicle::getIDList();
    out->resize(ids.size());
    for (size_t i = 0; i < ids.size(); ++i) {
      VehicleState& v = (*out)[i];
      const libsumo::TraCIPosition p = libsumo::Vehicle::getPosition(ids[i]);
      v.x = p.x;
      v.y = p.y;
      v.angle_deg = libsumo::Vehicle::getAngle(ids[i]);
      v.speed = libsumo::Vehicle::getSpeed(ids[i]);
      // SUMO resets the waiting time in any step that ends above the halting
      // speed (0.1 m/s), so only slow vehicles can have one: one call less
      // for every moving vehicle.
      v.waiting_s = v.speed > kHaltingSpeed ? 0.0 : libsumo::Vehicle::getWaitingTime(ids[i]);
      v.id = std::move(ids[i]);
    }
  } catch (const std::exception& e) {
    return SumoError("vehicle state", e);
  }
  return Status::Ok();
}

int LibsumoSimulator::PendingCount() {
  try {
    return static_cast<int>(libsumo::Simulation::getPendingVehicles().size());
  } catch (const std::exception&) {
    return 0;
  }
}

Status LibsumoSimulator::DefineVehicleType(const std::string& id) {
  try {
    libsumo::VehicleType::copy("DEFAULT_VEHTYPE", id);
  } catch (const std::exception& e) {
    return SumoError("define vType " + id, e);
  }
  return Status::Ok();
}

Status LibsumoSimulator::SetVehicleType(const std::string& veh, const std::string& type) {
  try {
    libsumo::Vehicle::setType(veh, type);
  } catch (const std::exception& e) {
    return SumoError("setType " + veh, e);
  }
  return Status::Ok();
}

Status LibsumoSimulator::SetSpeedMode(const std::string& veh, int mode) {
  try {
    libsumo::Vehicle::setSpeedMode(veh, mode);
  } catch (const std::exception& e) {
    return SumoError("setSpeedMode " + veh, e);
  }
  return Status::Ok();
}

StatusOr<double> LibsumoSimulator::AllowedSpeed(const std::string& veh) {
  try {
    return libsumo::Vehicle::getAllowedSpeed(veh);
  } catch (const std::exception& e) {
    return SumoError("getAllowedSpeed " + veh, e);
  }
}

Status LibsumoSimulator::SetSpeed(const std::string& veh, double speed) {
  try {
    libsumo::Vehicle::setSpeed(veh, speed);
  } catch (const std::exception& e) {
    return SumoError("setSpeed " + veh, e);
  }
  return Status::Ok();
}

Status LibsumoSimulator::HoldLightsGreen() {
  try {
    for (const std::string& tls : libsumo::TrafficLight::getIDList()) {
      const std::string state = libsumo::TrafficLight::getRedYellowGreenState(tls);
      libsumo::TrafficLight::setRedYellowGreenState(tls, std::string(state.size(), 'G'));
    }
  } catch (const std::exception& e) {
    return SumoError("hold lights green", e);
  }
  return Status::Ok();
}

}  // namespace mtc::worker
