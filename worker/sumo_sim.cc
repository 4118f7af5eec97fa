// The Simulator over libsumo (in-process SUMO), or -- compiled with
// MTC_SUMO_GUI for mtc-worker-gui -- over libtraci driving a sumo-gui
// process: the same calls, another namespace (the class keeps its name; one
// of the two is linked into a binary).
#include "worker/sumo_sim.h"

#ifdef MTC_SUMO_GUI
#include <libsumo/libtraci.h>
namespace sumo_api = libtraci;
#else
#include <libsumo/libsumo.h>
namespace sumo_api = libsumo;
#endif

#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <iostream>
#include <atomic>
#include <cstdlib>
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

void InsertSorted(std::vector<std::string>* v, const std::string& id) {
  auto it = std::lower_bound(v->begin(), v->end(), id);
  if (it == v->end() || *it != id) v->insert(it, id);
}

void EraseSorted(std::vector<std::string>* v, const std::string& id) {
  auto it = std::lower_bound(v->begin(), v->end(), id);
  if (it != v->end() && *it == id) v->erase(it);
}

bool EnvFlag(const char* name) {
  const char* v = std::getenv(name);
  return v != nullptr && *v != '\0' && std::string(v) != "0";
}

}  // namespace

LibsumoSimulator::~LibsumoSimulator() { Close(); }

std::vector<std::string> LibsumoSimulator::CommandLine(const SimLaunch& launch) {
#ifdef MTC_SUMO_GUI
  // Runs at once, closes at the end (mtc-worker rollout --gui).
  std::vector<std::string> cmd = {"sumo-gui", "--start", "true", "--quit-on-end", "true",
                                  "--net-file", launch.net_path};
#else
  std::vector<std::string> cmd = {"sumo", "--net-file", launch.net_path};
#endif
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
#ifdef MTC_SUMO_GUI
  // libtraci joins the words with spaces and hands them to /bin/sh: each is
  // quoted so that paths with spaces or shell characters stay one word.
  for (size_t i = 1; i < cmd.size(); ++i) {
    std::string q = "'";
    for (char c : cmd[i]) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
    cmd[i] = q + "'";
  }
#endif
  return cmd;
}

Status LibsumoSimulator::Start(const SimLaunch& launch) {
  Close();
  bool expected = false;
  MTC_CHECK(g_libsumo_in_use.compare_exchange_strong(expected, true),
            "a second LibsumoSimulator is loaded in this process");
  command_ = CommandLine(launch);
  try {
    sumo_api::Simulation::start(command_);
  } catch (const std::exception& e) {
    g_libsumo_in_use = false;
    try {
      sumo_api::Simulation::close();
    } catch (...) {
    }
    return SumoError("start " + launch.net_path, e);
  }
  loaded_ = true;
  read_lanes_ = false;
  time_s_ = sumo_api::Simulation::getTime();
  if (EnvFlag("MTC_VERIFY_VEHICLE_LIST")) verify_ = true;
  return Resync();
}

Status LibsumoSimulator::Resync() {
  try {
    present_ = sumo_api::Vehicle::getIDList();
    std::sort(present_.begin(), present_.end());
    jumping_.clear();
  } catch (const std::exception& e) {
    return SumoError("vehicle list", e);
  }
  return Status::Ok();
}

void LibsumoSimulator::Close() {
  if (!loaded_) return;
  try {
    sumo_api::Simulation::close();
  } catch (...) {
    // Closing after a SUMO error may throw again; the simulation is gone.
  }
  loaded_ = false;
  g_libsumo_in_use = false;
  present_.clear();
  jumping_.clear();
}

Status LibsumoSimulator::Step(StepEvents* ev) {
  MTC_CHECK(loaded_, "Step without a loaded simulation");
  try {
    sumo_api::Simulation::step();
    time_s_ = sumo_api::Simulation::getTime();
    ev->departed = sumo_api::Simulation::getDepartedIDList();
    ev->arrived = sumo_api::Simulation::getArrivedIDList();
    ev->collisions.clear();
    if (sumo_api::Simulation::getCollidingVehiclesNumber() > 0) {
#ifdef MTC_SUMO_GUI
      // libtraci (SUMO 1.15) answers getCollisions() with an empty list: the
      // colliding vehicles, paired in order, stand in for the pairs.
      const std::vector<std::string> ids = sumo_api::Simulation::getCollidingVehiclesIDList();
      for (size_t i = 0; i + 1 < ids.size(); i += 2)
        ev->collisions.push_back({ids[i], ids[i + 1], "", ""});
      if (ids.size() % 2 == 1) ev->collisions.push_back({ids.back(), ids.back(), "", ""});
#else
      for (const auto& c : sumo_api::Simulation::getCollisions()) {
        ev->collisions.push_back({c.collider, c.victim, c.type, c.lane});
      }
#endif
    }
    ev->teleports_started = sumo_api::Simulation::getStartingTeleportNumber();
    for (const std::string& id : ev->departed) InsertSorted(&present_, id);
    for (const std::string& id : ev->arrived) {
      EraseSorted(&present_, id);
      EraseSorted(&jumping_, id);
    }
    if (ev->teleports_started > 0 || !jumping_.empty()) {
      for (const std::string& id : sumo_api::Simulation::getStartingTeleportIDList()) {
        InsertSorted(&jumping_, id);
      }
      for (const std::string& id : sumo_api::Simulation::getEndingTeleportIDList()) {
        EraseSorted(&jumping_, id);
      }
    }
  } catch (const std::exception& e) {
    return SumoError("step at t=" + Num(time_s_), e);
  }
  return Status::Ok();
}

Status LibsumoSimulator::GetVehicles(std::vector<VehicleState>* out) {
  for (int attempt = 0;; ++attempt) {
    size_t n = 0;
    try {
      out->resize(present_.size());
      auto jump = jumping_.begin();
      for (const std::string& id : present_) {
        // Both sorted: skip the teleporting ones in one merge pass.
        while (jump != jumping_.end() && *jump < id) ++jump;
        if (jump != jumping_.end() && *jump == id) continue;
        VehicleState& v = (*out)[n++];
        const libsumo::TraCIPosition p = sumo_api::Vehicle::getPosition(id);
        v.x = p.x;
        v.y = p.y;
        v.angle_deg = sumo_api::Vehicle::getAngle(id);
        v.speed = sumo_api::Vehicle::getSpeed(id);
        // SUMO resets the waiting time in any step that ends above the halting
        // speed (0.1 m/s), so only slow vehicles can have one: one call less
        // for every moving vehicle.
        v.waiting_s = v.speed > kHaltingSpeed ? 0.0 : sumo_api::Vehicle::getWaitingTime(id);
        if (read_lanes_) {
          v.lane = sumo_api::Vehicle::getLaneID(id);
          v.lane_pos = sumo_api::Vehicle::getLanePosition(id);
        }
        v.id = id;
      }
      out->resize(n);
    } catch (const std::exception& e) {
      // A vehicle SUMO no longer knows: the kept list went wrong. Rebuild it
      // from getIDList once; a second failure is SUMO's.
      if (attempt > 0) return SumoError("vehicle state", e);
      ++resyncs_;
      MTC_RETURN_IF_ERROR(Resync());
      continue;
    }
    break;
  }
  if (verify_) {
    try {
      const std::vector<std::string> ids = sumo_api::Vehicle::getIDList();
      bool same = ids.size() == out->size();
      for (size_t i = 0; same && i < ids.size(); ++i) same = ids[i] == (*out)[i].id;
      if (!same) {
        std::string mine, theirs;
        for (const VehicleState& v : *out) mine += " " + v.id;
        for (const std::string& id : ids) theirs += " " + id;
        return Internal("vehicle list differs from SUMO's getIDList at t=" + Num(time_s_) +
                        ": kept [" + mine + " ] vs SUMO [" + theirs + " ]");
      }
    } catch (const std::exception& e) {
      return SumoError("vehicle list check", e);
    }
  }
  return Status::Ok();
}

Status LibsumoSimulator::VehicleLane(const std::string& veh, std::string* lane, double* pos) {
  if (!std::binary_search(present_.begin(), present_.end(), veh))
    return NotFound("vehicle " + veh + " is not in the network");
  try {
    *lane = sumo_api::Vehicle::getLaneID(veh);
    *pos = sumo_api::Vehicle::getLanePosition(veh);
  } catch (const std::exception& e) {
    return SumoError("lane of " + veh, e);
  }
  return Status::Ok();
}

StatusOr<std::vector<std::string>> LibsumoSimulator::Route(const std::string& veh) {
  try {
    return sumo_api::Vehicle::getRoute(veh);
  } catch (const std::exception& e) {
    return SumoError("route of " + veh, e);
  }
}

int LibsumoSimulator::PendingCount() {
  try {
    return static_cast<int>(sumo_api::Simulation::getPendingVehicles().size());
  } catch (const std::exception&) {
    return 0;
  }
}

Status LibsumoSimulator::DefineVehicleType(const std::string& id) {
  try {
    sumo_api::VehicleType::copy("DEFAULT_VEHTYPE", id);
#ifdef MTC_SUMO_GUI
    // RVs red, HVs light grey (the env's type ids end in _rv / _hv).
    const bool rv = id.size() >= 3 && id.compare(id.size() - 3, 3, "_rv") == 0;
    sumo_api::VehicleType::setColor(id, rv ? libsumo::TraCIColor(220, 30, 30, 255)
                                           : libsumo::TraCIColor(200, 200, 200, 255));
#endif
  } catch (const std::exception& e) {
    return SumoError("define vType " + id, e);
  }
  return Status::Ok();
}

Status LibsumoSimulator::SetVehicleType(const std::string& veh, const std::string& type) {
  try {
    sumo_api::Vehicle::setType(veh, type);
  } catch (const std::exception& e) {
    return SumoError("setType " + veh, e);
  }
  return Status::Ok();
}

Status LibsumoSimulator::SetSpeedMode(const std::string& veh, int mode) {
  try {
    sumo_api::Vehicle::setSpeedMode(veh, mode);
  } catch (const std::exception& e) {
    return SumoError("setSpeedMode " + veh, e);
  }
  return Status::Ok();
}

StatusOr<double> LibsumoSimulator::AllowedSpeed(const std::string& veh) {
  try {
    return sumo_api::Vehicle::getAllowedSpeed(veh);
  } catch (const std::exception& e) {
    return SumoError("getAllowedSpeed " + veh, e);
  }
}

Status LibsumoSimulator::SetSpeed(const std::string& veh, double speed) {
  try {
    sumo_api::Vehicle::setSpeed(veh, speed);
  } catch (const std::exception& e) {
    return SumoError("setSpeed " + veh, e);
  }
  return Status::Ok();
}

Status LibsumoSimulator::HoldLightsGreen() {
  try {
    for (const std::string& tls : sumo_api::TrafficLight::getIDList()) {
      const std::string state = sumo_api::TrafficLight::getRedYellowGreenState(tls);
      sumo_api::TrafficLight::setRedYellowGreenState(tls, std::string(state.size(), 'G'));
    }
  } catch (const std::exception& e) {
    return SumoError("hold lights green", e);
  }
  return Status::Ok();
}

}  // namespace mtc::worker
