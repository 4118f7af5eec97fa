// Where the SUMO tools are, resolved at run time: environment overrides
// (SUMO_HOME, MTC_NETCONVERT, MTC_DUAROUTER, MTC_SUMO, MTC_PYTHON), else
// the paths found at build time (cmake/FindSUMO.cmake), else PATH.
#pragma once

#include <map>
#include <string>

#include "common/status.h"

namespace mtc::scenarios {

struct SumoTools {
  std::string netconvert;
  std::string duarouter;
  std::string sumo;
  std::string python;        // interpreter that can import sumolib (Debian: /usr/bin/python3)
  std::string random_trips;  // $SUMO_HOME/tools/randomTrips.py
  std::string sumo_home;
  // Environment every tool runs with (SUMO_HOME).
  std::map<std::string, std::string> Env() const { return {{"SUMO_HOME", sumo_home}}; }
};

// Resolves the tools once per call; cheap. FailedPrecondition names the
// missing tool and how to point at it.
StatusOr<SumoTools> FindSumoTools();

// "1.15.0" from `netconvert --version` (cached after the first call;
// thread-safe).
StatusOr<std::string> SumoVersion(const SumoTools& tools);

}  // namespace mtc::scenarios
