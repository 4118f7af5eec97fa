#include "scenarios/sumo_check.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <pugixml.hpp>

#include "scenarios/catalog.h"
#include "scenarios/demand.h"
#include "scenarios/subprocess.h"

namespace mtc::scenarios {

StatusOr<SumoRunStats> RunSumo(const SumoTools& tools, const std::string& catalog_dir,
                               const mtc::v1::Scenario& scenario, uint32_t steps,
                               const std::string& work_dir) {
  auto start = std::chrono::steady_clock::now();
  std::string stats_path =
      (std::filesystem::path(work_dir) / (scenario.id() + ".statistics.xml")).string();
  std::string summary_path =
      (std::filesystem::path(work_dir) / (scenario.id() + ".summary.xml")).string();
  std::vector<std::string> argv = {tools.sumo,
                                   "--net-file",
                                   NetPath(catalog_dir, scenario),
                                   "--route-files",
                                   RoutePath(catalog_dir, scenario),
                                   "--begin",
                                   "0",
                                   "--end",
                                   std::to_string(steps),
                                   "--step-length",
                                   "1",
                                   "--no-step-log",
                                   "true",
                                   "--no-warnings",
                                   "true",
                                   "--seed",
                                   std::to_string(scenario.seed()),
                                   "--statistic-output",
                                   stats_path,
                                   "--summary-output",
                                   summary_path};
  ProcessOptions opts;
  opts.env = tools.Env();
  opts.timeout_s = 300;
  auto r = RunTool(scenario.id() + ": sumo", argv, opts);
  if (!r.ok()) return r.status();
  pugi::xml_document doc;
  if (!doc.load_file(stats_path.c_str()))
    return DataLoss(stats_path + ": unreadable sumo statistics");
  pugi::xml_node st = doc.child("statistics");
  SumoRunStats out;
  pugi::xml_node v = st.child("vehicles");
  out.loaded = v.attribute("loaded").as_uint();
  out.inserted = v.attribute("inserted").as_uint();
  out.running = v.attribute("running").as_uint();
  out.waiting = v.attribute("waiting").as_uint();
  out.teleports = st.child("teleports").attribute("total").as_uint();
  out.collisions = st.child("safety").attribute("collisions").as_uint();
  // Vehicles that reached their destination: the last summary step.
  pugi::xml_document summary;
  if (!summary.load_file(summary_path.c_str()))
    return DataLoss(summary_path + ": unreadable sumo summary");
  pugi::xml_node last = summary.child("summary").last_child();
  while (last && std::string(last.name()) != "step") last = last.previous_sibling();
  out.arrived = last.attribute("arrived").as_uint();
  std::error_code ec;
  std::filesystem::remove(stats_path, ec);
  std::filesystem::remove(summary_path, ec);
  out.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (!v) return DataLoss(stats_path + ": no <vehicles> element");
  return out;
}

StatusOr<double> CheckDemand(const std::string& catalog_dir, const mtc::v1::Scenario& scenario,
                             double tolerance) {
  auto count = CountVehicles(RoutePath(catalog_dir, scenario));
  if (!count.ok()) return count.status();
  const double per_hour = *count;  // the route files hold one hour of departures
  const double asked = scenario.demand_veh_h();
  char buf[256];
  if (asked <= 0 || std::fabs(per_hour - asked) > tolerance * asked) {
    std::snprintf(buf, sizeof(buf), ": %u vehicles in one hour, outside %.0f %% of %.0f veh/h",
                  *count, tolerance * 100, asked);
    return FailedPrecondition(scenario.id() + buf);
  }
  if (per_hour != scenario.realized_veh_h()) {
    std::snprintf(buf, sizeof(buf), ": %u vehicles in one hour, but the catalog records %.1f veh/h",
                  *count, scenario.realized_veh_h());
    return FailedPrecondition(scenario.id() + buf);
  }
  return per_hour;
}

StatusOr<SumoRunStats> CheckScenario(const SumoTools& tools, const std::string& catalog_dir,
                                     const mtc::v1::Scenario& scenario, uint32_t steps,
                                     const std::string& work_dir) {
  auto stats = RunSumo(tools, catalog_dir, scenario, steps, work_dir);
  if (!stats.ok()) return stats;
  if (stats->inserted == 0) {
    return FailedPrecondition(scenario.id() + ": no vehicle entered in " + std::to_string(steps) +
                              " steps (" + std::to_string(stats->loaded) + " loaded)");
  }
  if (stats->arrived == 0) {
    return FailedPrecondition(scenario.id() + ": no vehicle left in " + std::to_string(steps) +
                              " steps (" + std::to_string(stats->inserted) + " entered)");
  }
  return stats;
}

}  // namespace mtc::scenarios
