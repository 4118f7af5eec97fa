#include "scenarios/net_reader.h"

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <pugixml.hpp>
#include <sstream>

namespace mtc::scenarios {
namespace {

bool ListHas(const char* list, const char* word) {
  std::istringstream is(list);
  std::string w;
  while (is >> w) {
    if (w == word || w == "all") return true;
  }
  return false;
}

void ParseBoundary(const char* text, double& a, double& b, double& c, double& d) {
  if (std::sscanf(text, "%lf,%lf,%lf,%lf", &a, &b, &c, &d) != 4) a = b = c = d = 0;
}

}  // namespace

int NetEdge::PassengerLanes() const {
  int n = 0;
  for (const auto& l : lanes) n += l.allows_passenger ? 1 : 0;
  return n;
}

std::vector<Point> ParseShape(const char* text) {
  std::vector<Point> pts;
  std::istringstream is(text);
  std::string pair;
  while (is >> pair) {
    Point p;
    if (std::sscanf(pair.c_str(), "%lf,%lf", &p.x, &p.y) == 2) pts.push_back(p);
  }
  return pts;
}

StatusOr<Network> ReadNetwork(const std::string& path) {
  pugi::xml_document doc;
  pugi::xml_parse_result parsed = doc.load_file(path.c_str());
  if (!parsed) {
    if (parsed.status == pugi::status_file_not_found) return NotFound(path + ": no such file");
    return DataLoss(path + ": XML error at byte " + std::to_string(parsed.offset) + ": " +
                    parsed.description());
  }
  pugi::xml_node net = doc.child("net");
  if (!net) return InvalidArgument(path + ": root element is not <net> (not a SUMO network)");
  Network n;
  if (pugi::xml_node loc = net.child("location")) {
    std::sscanf(loc.attribute("netOffset").as_string(), "%lf,%lf", &n.location.net_offset.x,
                &n.location.net_offset.y);
    ParseBoundary(loc.attribute("convBoundary").as_string(), n.location.conv_min_x,
                  n.location.conv_min_y, n.location.conv_max_x, n.location.conv_max_y);
    ParseBoundary(loc.attribute("origBoundary").as_string(), n.location.orig_min_x,
                  n.location.orig_min_y, n.location.orig_max_x, n.location.orig_max_y);
    n.location.proj_parameter = loc.attribute("projParameter").as_string();
  }
  for (pugi::xml_node e : net.children("edge")) {
    const char* function = e.attribute("function").as_string();
    if (std::strlen(function) != 0 && std::strcmp(function, "normal") != 0) continue;
    NetEdge edge;
    edge.id = e.attribute("id").as_string();
    edge.from = e.attribute("from").as_string();
    edge.to = e.attribute("to").as_string();
    for (pugi::xml_node l : e.children("lane")) {
      NetLane lane;
      lane.id = l.attribute("id").as_string();
      lane.length = l.attribute("length").as_double();
      lane.speed = l.attribute("speed").as_double();
      if (pugi::xml_attribute allow = l.attribute("allow")) {
        lane.allows_passenger = ListHas(allow.as_string(), "passenger");
      } else if (pugi::xml_attribute disallow = l.attribute("disallow")) {
        lane.allows_passenger = !ListHas(disallow.as_string(), "passenger");
      }
      lane.shape = ParseShape(l.attribute("shape").as_string());
      edge.lanes.push_back(std::move(lane));
    }
    n.edge_index[edge.id] = n.edges.size();
    n.edges.push_back(std::move(edge));
  }
  for (pugi::xml_node j : net.children("junction")) {
    NetJunction junction;
    junction.type = j.attribute("type").as_string();
    if (junction.type == "internal") continue;
    junction.id = j.attribute("id").as_string();
    junction.position = {j.attribute("x").as_double(), j.attribute("y").as_double()};
    junction.shape = ParseShape(j.attribute("shape").as_string());
    n.junction_index[junction.id] = n.junctions.size();
    n.junctions.push_back(std::move(junction));
  }
  for (pugi::xml_node r : net.children("roundabout")) {
    NetRoundabout ra;
    std::istringstream nodes(r.attribute("nodes").as_string()),
        edges(r.attribute("edges").as_string());
    std::string w;
    while (nodes >> w) ra.nodes.push_back(w);
    while (edges >> w) ra.edges.push_back(w);
    n.roundabouts.push_back(std::move(ra));
  }
  for ([[maybe_unused]] pugi::xml_node t : net.children("tlLogic")) ++n.traffic_lights;
  return n;
}

}  // namespace mtc::scenarios
