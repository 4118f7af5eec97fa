#include "scenarios/import.h"

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <map>
#include <pugixml.hpp>
#include <set>

#include "common/file_util.h"
#include "scenarios/subprocess.h"

namespace mtc::scenarios {
namespace {

// OSM highway values a passenger car may drive on (netconvert's defaults
// for passenger access; service roads included).
const std::set<std::string>& DrivableHighways() {
  static const std::set<std::string> kHighways = {
      "motorway",     "motorway_link", "trunk",          "trunk_link", "primary",
      "primary_link", "secondary",     "secondary_link", "tertiary",   "tertiary_link",
      "unclassified", "residential",   "living_street",  "service",    "road"};
  return kHighways;
}

size_t LineOf(const std::string& text, size_t offset) {
  offset = std::min(offset, text.size());
  return 1 + static_cast<size_t>(
                 std::count(text.begin(), text.begin() + static_cast<long>(offset), '\n'));
}

// The OSM way a netconvert edge was imported from: "-123#4" -> "123".
std::string WayOf(const std::string& edge_id) {
  const size_t begin = !edge_id.empty() && edge_id[0] == '-' ? 1 : 0;
  const size_t hash = edge_id.find('#', begin);
  return edge_id.substr(begin, hash == std::string::npos ? std::string::npos : hash - begin);
}

void AppendCommand(std::string* log, const std::vector<std::string>& argv) {
  if (log == nullptr) return;
  *log += "$";
  for (const auto& a : argv) *log += " " + a;
  *log += "\n";
}

// Gives `rings` to the network at `net_path` as <roundabout> elements: a
// second netconvert pass that loads the network plus an edge file holding
// only the roundabouts, so that the ring gets the right of way.
Status AddRoundabouts(const SumoTools& tools, const std::string& what, const std::string& net_path,
                      const std::vector<NetRoundabout>& rings, std::string* log, double timeout_s) {
  std::string xml = "<edges>\n";
  for (const auto& r : rings) {
    std::string nodes, edges;
    for (const auto& n : r.nodes) nodes += (nodes.empty() ? "" : " ") + n;
    for (const auto& e : r.edges) edges += (edges.empty() ? "" : " ") + e;
    xml += "    <roundabout nodes=\"" + nodes + "\" edges=\"" + edges + "\"/>\n";
  }
  xml += "</edges>\n";
  const std::string edg_path = net_path + ".roundabouts.edg.xml";
  const std::string out_path = net_path + ".roundabouts.net.xml";
  MTC_RETURN_IF_ERROR(WriteFileAtomic(edg_path, xml));
  std::vector<std::string> argv = {tools.netconvert, "--sumo-net-file", net_path, "--edge-files",
                                   edg_path,         "--output-file",   out_path};
  if (log != nullptr) {
    *log += "# " + std::to_string(rings.size()) +
            " OSM roundabout(s) (junction=roundabout) missing from netconvert's output; "
            "given back:\n" +
            xml;
  }
  AppendCommand(log, argv);
  ProcessOptions opts;
  opts.env = tools.Env();
  opts.timeout_s = timeout_s;
  auto result = RunTool(what + ": netconvert roundabouts", argv, opts);
  std::error_code ec;
  std::filesystem::remove(edg_path, ec);
  if (!result.ok()) {
    std::filesystem::remove(out_path, ec);
    return result.status();
  }
  if (log != nullptr) *log += result->err;
  std::filesystem::rename(out_path, net_path, ec);
  if (ec) return Unavailable("cannot move " + out_path + " to " + net_path + ": " + ec.message());
  return Status::Ok();
}

}  // namespace

StatusOr<std::set<std::string>> OsmRoundaboutWays(const std::string& osm_path) {
  auto text = ReadFile(osm_path);
  if (!text.ok()) return text.status();
  pugi::xml_document doc;
  pugi::xml_parse_result parsed = doc.load_buffer(text->data(), text->size());
  if (!parsed) {
    return DataLoss(osm_path + ": not well-formed XML at byte " + std::to_string(parsed.offset) +
                    ": " + parsed.description());
  }
  std::set<std::string> ways;
  for (pugi::xml_node way : doc.child("osm").children("way")) {
    for (pugi::xml_node tag : way.children("tag")) {
      if (std::strcmp(tag.attribute("k").as_string(), "junction") != 0) continue;
      const std::string v = tag.attribute("v").as_string();
      if (v == "roundabout" || v == "circular") ways.insert(way.attribute("id").as_string());
    }
  }
  return ways;
}

std::vector<NetRoundabout> MissingRoundabouts(const Network& net,
                                              const std::set<std::string>& way_ids) {
  std::set<std::string> known, ids;
  for (const auto& r : net.roundabouts) known.insert(r.edges.begin(), r.edges.end());
  for (const auto& e : net.edges) ids.insert(e.id);
  // One-way edges only: netconvert names the other direction of a two-way
  // way "-<id>".
  auto two_way = [&](const std::string& id) {
    return ids.count(id[0] == '-' ? id.substr(1) : "-" + id) > 0;
  };
  auto candidate = [&](const NetEdge& e) {
    return !e.id.empty() && !known.count(e.id) && way_ids.count(WayOf(e.id)) &&
           e.PassengerLanes() > 0 && !two_way(e.id);
  };
  std::map<std::string, std::vector<const NetEdge*>> leaving;  // node -> candidate edges
  for (const auto& e : net.edges) {
    if (candidate(e)) leaving[e.from].push_back(&e);
  }
  std::set<std::string> in_ring;
  std::vector<NetRoundabout> rings;
  for (const auto& start : net.edges) {
    if (!candidate(start) || in_ring.count(start.id)) continue;
    // Follow the only candidate successor until back at `start` (a ring) or
    // stuck (a branch, a dead end, or a loop that does not pass `start`).
    std::vector<const NetEdge*> path = {&start};
    bool closed = false;
    while (path.size() <= leaving.size() + 1) {
      auto it = leaving.find(path.back()->to);
      if (it == leaving.end() || it->second.size() != 1) break;
      if (it->second[0] == &start) {
        closed = true;
        break;
      }
      path.push_back(it->second[0]);
    }
    if (!closed || path.size() < 2) continue;
    NetRoundabout ring;
    for (const NetEdge* e : path) {
      in_ring.insert(e->id);
      ring.edges.push_back(e->id);
      ring.nodes.push_back(e->from);
    }
    rings.push_back(std::move(ring));
  }
  return rings;
}

const std::vector<std::string>& NetconvertOptions() {
  static const std::vector<std::string> kOptions = {
      "--keep-edges.by-vclass",  "passenger",  // passenger roads only
      "--remove-edges.isolated", "true",      "--roundabouts.guess", "true",
      "--junctions.join",        "true",      "--no-turnarounds",    "true",
      "--tls.default-type",      "static",  // signals as static programs (the TL variant)
      "--tls.discard-simple",    "false",
  };
  return kOptions;
}

std::string NetconvertOptionsString() {
  std::string s;
  for (const auto& o : NetconvertOptions()) s += (s.empty() ? "" : " ") + o;
  return s;
}

StatusOr<std::optional<mtc::v1::Bounds>> ValidateOsm(const std::string& path) {
  auto text = ReadFile(path);
  if (!text.ok()) return text.status();
  if (text->find_first_not_of(" \t\r\n") == std::string::npos) {
    return DataLoss(path + ": empty file (no OSM data)");
  }
  pugi::xml_document doc;
  pugi::xml_parse_result parsed = doc.load_buffer(text->data(), text->size());
  if (!parsed) {
    const bool at_end = static_cast<size_t>(parsed.offset) + 1 >= text->size();
    return DataLoss(path + ": not well-formed XML at byte " + std::to_string(parsed.offset) +
                    " (line " + std::to_string(LineOf(*text, static_cast<size_t>(parsed.offset))) +
                    "): " + parsed.description() +
                    (at_end ? " (unexpected end of file: truncated?)" : ""));
  }
  pugi::xml_node osm = doc.child("osm");
  if (!osm) {
    return InvalidArgument(path + ": root element is <" +
                           std::string(doc.document_element().name()) + ">, not <osm>");
  }
  size_t drivable = 0;
  for (pugi::xml_node way : osm.children("way")) {
    for (pugi::xml_node tag : way.children("tag")) {
      if (std::strcmp(tag.attribute("k").as_string(), "highway") == 0 &&
          DrivableHighways().count(tag.attribute("v").as_string())) {
        ++drivable;
        break;
      }
    }
  }
  if (drivable == 0)
    return InvalidArgument(path + ": no drivable roads (no way with a car highway tag)");
  std::optional<mtc::v1::Bounds> bounds;
  if (pugi::xml_node b = osm.child("bounds")) {
    mtc::v1::Bounds out;
    out.set_min_lat(b.attribute("minlat").as_double());
    out.set_min_lon(b.attribute("minlon").as_double());
    out.set_max_lat(b.attribute("maxlat").as_double());
    out.set_max_lon(b.attribute("maxlon").as_double());
    bounds = out;
  }
  return bounds;
}

Status ImportNetwork(const SumoTools& tools, const MapSource& source, const std::string& net_path,
                     std::string* log, double timeout_s) {
  std::vector<std::string> argv = {tools.netconvert};
  std::string what;
  switch (source.kind) {
    case SourceKind::kOsm:
      MTC_CHECK(source.files.size() == 1, "OSM import takes one file");
      argv.insert(argv.end(), {"--osm-files", source.files[0]});
      what = source.files[0];
      break;
    case SourceKind::kNet:
      MTC_CHECK(source.files.size() == 1, "net import takes one file");
      argv.insert(argv.end(), {"--sumo-net-file", source.files[0]});
      what = source.files[0];
      break;
    case SourceKind::kPlain:
      MTC_CHECK(source.files.size() == 2, "plain import takes nodes and edges");
      argv.insert(argv.end(), {"--node-files", source.files[0], "--edge-files", source.files[1]});
      what = source.files[1];
      break;
  }
  argv.insert(argv.end(), NetconvertOptions().begin(), NetconvertOptions().end());
  argv.insert(argv.end(), {"--output-file", net_path});
  ProcessOptions opts;
  opts.env = tools.Env();
  opts.timeout_s = timeout_s;
  auto result = RunTool(what + ": netconvert import", argv, opts);
  AppendCommand(log, argv);
  if (log != nullptr && result.ok()) *log += result->err;
  if (!result.ok()) return result.status();
  if (source.kind == SourceKind::kOsm) {
    auto ways = OsmRoundaboutWays(source.files[0]);
    if (!ways.ok()) return ways.status();
    if (!ways->empty()) {
      auto net = ReadNetwork(net_path);
      if (!net.ok()) {
        return Status(net.status().code(),
                      what + ": imported network: " + std::string(net.status().message()));
      }
      std::vector<NetRoundabout> missing = MissingRoundabouts(*net, *ways);
      if (!missing.empty()) {
        MTC_RETURN_IF_ERROR(AddRoundabouts(tools, what, net_path, missing, log, timeout_s));
      }
    }
  }
  return StripGeneratorComment(net_path);
}

}  // namespace mtc::scenarios
