// The load check: a scenario runs in the `sumo` binary (subprocess, its
// default TL behaviour) for N steps with vehicles entering and leaving.
#pragma once

#include <cstdint>
#include <string>

#include "common/status.h"
#include "mtc/v1/scenario.pb.h"
#include "scenarios/tools.h"

namespace mtc::scenarios {

struct SumoRunStats {
  uint32_t loaded = 0, inserted = 0, running = 0, waiting = 0;
  uint32_t arrived = 0;  // reached their destination (summary output)
  uint32_t teleports = 0, collisions = 0;
  double wall_s = 0;
};

// Runs `sumo` on the scenario for `steps` 1-s steps and parses its
// --statistic-output. FailedPrecondition (with sumo's stderr tail) when it
// does not load; the caller judges the counts. `work_dir` holds the
// statistics file. Blocking; thread-safe.
StatusOr<SumoRunStats> RunSumo(const SumoTools& tools, const std::string& catalog_dir,
                               const mtc::v1::Scenario& scenario, uint32_t steps,
                               const std::string& work_dir);

// The demand check, from the files rather than the catalog's word: counts the
// vehicles of the scenario's route file (one hour of departures) and returns
// them per hour. FailedPrecondition names the scenario, the count and the
// level when that is off the level by more than `tolerance` (a share) or
// differs from the recorded realized_veh_h; DataLoss when the route file
// does not parse. Blocking; thread-safe.
StatusOr<double> CheckDemand(const std::string& catalog_dir, const mtc::v1::Scenario& scenario,
                             double tolerance = 0.05);

// RunSumo, then FailedPrecondition unless some vehicles entered and some left.
StatusOr<SumoRunStats> CheckScenario(const SumoTools& tools, const std::string& catalog_dir,
                                     const mtc::v1::Scenario& scenario, uint32_t steps,
                                     const std::string& work_dir);

}  // namespace mtc::scenarios
