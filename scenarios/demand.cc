#include "scenarios/demand.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <pugixml.hpp>

#include "scenarios/subprocess.h"

namespace mtc::scenarios {
namespace {

std::string Fixed(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, v);
  return buf;
}

void AppendCommand(std::string* log, const std::vector<std::string>& argv) {
  if (log == nullptr) return;
  *log += "$";
  for (const auto& a : argv) *log += " " + a;
  *log += "\n";
}

}  // namespace

StatusOr<uint32_t> CountVehicles(const std::string& route_path) {
  pugi::xml_document doc;
  pugi::xml_parse_result parsed = doc.load_file(route_path.c_str());
  if (!parsed) {
    return DataLoss(route_path + ": XML error at byte " + std::to_string(parsed.offset) + ": " +
                    parsed.description());
  }
  uint32_t n = 0;
  for ([[maybe_unused]] pugi::xml_node v : doc.child("routes").children("vehicle")) ++n;
  return n;
}

StatusOr<DemandResult> GenerateDemand(const SumoTools& tools, const std::string& net_path,
                                      const std::string& route_path, const DemandOptions& options,
                                      std::string* log) {
  MTC_CHECK(options.veh_per_hour > 0 && options.end_s > options.begin_s, "bad demand options");
  const double hours = (options.end_s - options.begin_s) / 3600.0;
  const double asked = options.veh_per_hour;
  std::string trips_path = route_path + ".trips.xml";
  ProcessOptions popts;
  popts.env = tools.Env();
  popts.timeout_s = options.timeout_s;
  DemandResult result;
  result.period_s = 3600.0 / asked;
  std::string what = net_path + " at " + std::to_string(options.veh_per_hour) + " veh/h";
  double min_distance = options.min_trip_distance_m;
  for (result.attempts = 1; result.attempts <= 3; ++result.attempts) {
    std::vector<std::string> trips = {tools.python,
                                      tools.random_trips,
                                      "--net-file",
                                      net_path,
                                      "--output-trip-file",
                                      trips_path,
                                      "--fringe-factor",
                                      "max",
                                      "--period",
                                      Fixed(result.period_s, 6),
                                      "--begin",
                                      Fixed(options.begin_s, 1),
                                      "--end",
                                      Fixed(options.end_s, 1),
                                      "--seed",
                                      std::to_string(options.seed),
                                      "--min-distance",
                                      Fixed(min_distance, 1),
                                      "--vclass",
                                      "passenger",
                                      "--trip-attributes",
                                      "departLane=\"best\" departSpeed=\"max\""};
    AppendCommand(log, trips);
    auto t = RunTool(what + ": randomTrips", trips, popts);
    if (!t.ok()) return t.status();
    std::vector<std::string> route = {tools.duarouter,
                                      "--net-file",
                                      net_path,
                                      "--route-files",
                                      trips_path,
                                      "--output-file",
                                      route_path,
                                      "--ignore-errors",
                                      "true",
                                      "--seed",
                                      std::to_string(options.seed),
                                      "--no-step-log",
                                      "true",
                                      "--no-warnings",
                                      "true"};
    AppendCommand(log, route);
    auto r = RunTool(what + ": duarouter", route, popts);
    if (!r.ok()) return r.status();
    if (log != nullptr) *log += r->err;
    std::error_code ec;
    std::filesystem::remove(trips_path, ec);
    std::filesystem::remove(route_path.substr(0, route_path.size() - 8) + ".rou.alt.xml", ec);
    MTC_RETURN_IF_ERROR(StripGeneratorComment(route_path));
    auto count = CountVehicles(route_path);
    if (!count.ok()) return count.status();
    result.vehicles = *count;
    result.realized_veh_h = *count / hours;
    double error = std::fabs(result.realized_veh_h - asked) / asked;
    if (log != nullptr) {
      *log += "# realized " + Fixed(result.realized_veh_h, 1) + " veh/h (asked " + Fixed(asked, 0) +
              ", attempt " + std::to_string(result.attempts) + ")\n";
    }
    if (error <= options.tolerance) return result;
    if (*count == 0 && min_distance > 0) {
      // No two fringe nodes that far apart are connected: the network has a
      // single way in and out, and its only trips come back out by it.
      if (log != nullptr) {
        *log += "# no trip between two different arms: trips may leave by the arm they came in\n";
      }
      min_distance = 0;
      result.same_arm_trips = true;
      --result.attempts;
      continue;
    }
    if (*count == 0) break;
    // Make up for the trips duarouter could not route.
    result.period_s *= result.realized_veh_h / asked;
  }
  return FailedPrecondition(what + ": realized demand " + Fixed(result.realized_veh_h, 1) +
                            " veh/h is outside " + Fixed(options.tolerance * 100, 0) + " % of " +
                            Fixed(asked, 0) + " veh/h (" + std::to_string(result.vehicles) +
                            " routable vehicles)");
}

}  // namespace mtc::scenarios
