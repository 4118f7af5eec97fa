#include "worker/scenario.h"

#include "common/proto_json.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>

#include "common/file_util.h"
#include "scenarios/catalog.h"
#include "scenarios/net_reader.h"

namespace mtc::worker {
namespace fs = std::filesystem;
namespace {

struct NetSummary {
  std::map<std::string, std::pair<double, double>> junctions;  // non-dead-end
  double max_lane_speed = 0;
  int lanes = 0;
  bool has_signals = false;
};

// Junction positions, lane speeds and signals of a SUMO .net.xml, through
// the catalog's net reader (a real XML parse). Internal lanes are not read:
// on the 115 benchmark networks the fastest normal lane is also the fastest
// lane overall, so the velocity normaliser is what it was with the scan.
StatusOr<NetSummary> ScanNet(const std::string& path) {
  auto net = mtc::scenarios::ReadNetwork(path);
  if (!net.ok()) return net.status();
  NetSummary out;
  for (const auto& j : net->junctions) {
    if (j.type == "dead_end") continue;
    if (j.type == "traffic_light" || j.type == "traffic_light_right_on_red" ||
        j.type == "traffic_light_unregulated") {
      out.has_signals = true;
    }
    out.junctions[j.id] = {j.position.x, j.position.y};
  }
  for (const auto& e : net->edges) {
    for (const auto& l : e.lanes) {
      out.max_lane_speed = std::max(out.max_lane_speed, l.speed);
      ++out.lanes;
    }
  }
  if (out.lanes == 0) return DataLoss(path + ": network has no lanes (corrupt or truncated?)");
  if (out.junctions.empty()) return DataLoss(path + ": network has no junctions besides dead ends");
  return out;
}

}  // namespace

StatusOr<ScenarioInfo> LoadScenarioDir(const std::string& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return NotFound("scenario dir " + dir + " does not exist");
  ScenarioInfo info;
  info.dir = dir;
  const fs::path json_path = fs::path(dir) / "scenario.json";
  if (fs::exists(json_path, ec)) {
    MTC_RETURN_IF_ERROR(ReadJsonFile(json_path.string(), &info.scenario, /*ignore_unknown=*/true));
    if (info.scenario.net_path().empty())
      return DataLoss(json_path.string() + ": net_path is empty");
    if (info.scenario.route_path().empty())
      return DataLoss(json_path.string() + ": route_path is empty");
    info.net_path = (fs::path(dir) / info.scenario.net_path()).string();
    info.route_path = (fs::path(dir) / info.scenario.route_path()).string();
  } else {
    auto plain = mtc::scenarios::FindPlainScenarioFiles(dir);
    if (!plain.ok()) return plain.status();
    info.net_path = plain->net;
    info.route_path = plain->routes;
    info.scenario.set_id(fs::path(dir).filename().string());
    info.scenario.set_net_path(fs::path(plain->net).filename().string());
    info.scenario.set_route_path(fs::path(plain->routes).filename().string());
  }
  if (!fs::exists(info.route_path, ec))
    return NotFound("route file " + info.route_path + " does not exist");
  StatusOr<NetSummary> net = ScanNet(info.net_path);
  if (!net.ok()) return net.status();
  info.max_lane_speed = net->max_lane_speed;
  info.has_signals = net->has_signals;
  info.junctions = static_cast<int>(net->junctions.size());

  const auto& stats = info.scenario.stats();
  if (stats.zone_radius_m() > 0) {
    info.zone_x = stats.zone_center_x();
    info.zone_y = stats.zone_center_y();
    info.zone_radius_m = stats.zone_radius_m();
  } else {
    // The disc around the zone's junctions (named ones when given, else all).
    std::vector<std::pair<double, double>> pts;
    for (const auto& id : stats.junction_ids()) {
      auto it = net->junctions.find(id);
      if (it != net->junctions.end()) pts.push_back(it->second);
    }
    if (pts.empty()) {
      for (const auto& [id, p] : net->junctions) pts.push_back(p);
    }
    double cx = 0, cy = 0;
    for (const auto& p : pts) {
      cx += p.first;
      cy += p.second;
    }
    cx /= pts.size();
    cy /= pts.size();
    double r = 0;
    for (const auto& p : pts) r = std::max(r, std::hypot(p.first - cx, p.second - cy));
    info.zone_x = cx;
    info.zone_y = cy;
    info.zone_radius_m = std::max(15.0, r + 10.0);  // margin: junction shapes extend beyond centres
  }
  return info;
}

}  // namespace mtc::worker
