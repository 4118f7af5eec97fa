#include "scenarios/import.h"

#include <algorithm>
#include <cstring>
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

}  // namespace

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
  if (log != nullptr) {
    *log += "$";
    for (const auto& a : argv) *log += " " + a;
    *log += "\n";
    if (result.ok()) *log += result->err;
  }
  if (!result.ok()) return result.status();
  return StripGeneratorComment(net_path);
}

}  // namespace mtc::scenarios
