#include "scenarios/synthetic.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "common/file_util.h"
#include "scenarios/manifest.h"
#include "scenarios/topology.h"

namespace mtc::scenarios {
namespace {

namespace fs = std::filesystem;

std::string Xy(double x, double y) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.2f,%.2f", x, y);
  return buf;
}

// prefix + number (spelled out: GCC 12 warns falsely on "literal" + string).
std::string Name(const char* prefix, uint32_t i) {
  std::string s = prefix;
  s += std::to_string(i);
  return s;
}

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2f", v);
  return buf;
}

}  // namespace

std::string SyntheticSpec::Id() const {
  std::string id = "synth-" + CategoryName(category) + "-" + std::to_string(legs) + "leg";
  if (lanes != 1) id += Name("-", lanes) + "lane";
  if (signals) id += "-tl";
  return id;
}

StatusOr<SyntheticSpec> ParseSyntheticSpec(const std::string& text) {
  std::vector<std::string> parts;
  std::stringstream ss(text);
  std::string p;
  while (std::getline(ss, p, ':')) parts.push_back(p);
  if (parts.size() < 2)
    return InvalidArgument("synthetic spec '" + text +
                           "': expected KIND:LEGS[:LANES][:SPLIT][:tl]");
  SyntheticSpec spec;
  spec.category = ParseCategory(parts[0]);
  if (spec.category == mtc::v1::TOPOLOGY_CATEGORY_UNSPECIFIED) {
    return InvalidArgument("synthetic spec '" + text +
                           "': kind must be intersection or roundabout");
  }
  auto number = [&](const std::string& s, uint32_t& out) {
    char* end = nullptr;
    long v = std::strtol(s.c_str(), &end, 10);
    if (s.empty() || *end != '\0' || v <= 0) return false;
    out = static_cast<uint32_t>(v);
    return true;
  };
  if (!number(parts[1], spec.legs))
    return InvalidArgument("synthetic spec '" + text + "': bad leg count '" + parts[1] + "'");
  for (size_t i = 2; i < parts.size(); ++i) {
    if (parts[i] == "train" || parts[i] == "test") {
      spec.split = ParseSplit(parts[i]);
    } else if (parts[i] == "tl") {
      spec.signals = true;
    } else if (!number(parts[i], spec.lanes)) {
      return InvalidArgument("synthetic spec '" + text + "': unknown part '" + parts[i] + "'");
    }
  }
  return spec;
}

StatusOr<TopologyInput> WriteSyntheticSource(const SyntheticSpec& spec, const std::string& dir) {
  if (spec.legs < 3 || spec.legs > 12) return InvalidArgument(spec.Id() + ": legs must be 3..12");
  if (spec.lanes < 1 || spec.lanes > 4) return InvalidArgument(spec.Id() + ": lanes must be 1..4");
  const bool ring = spec.category == mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT;
  const std::string id = spec.Id();
  const double r = ring ? spec.ring_radius_m : 0;
  std::string nodes = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<!-- " + id +
                      ": synthetic topology written by mtc-scenarios -->\n<nodes>\n";
  std::string edges = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<edges>\n";
  const std::string lanes = std::to_string(spec.lanes), speed = Num(spec.speed_m_s);
  if (!ring) {
    nodes += "  <node id=\"c\" x=\"0.00\" y=\"0.00\" type=\"" +
             std::string(spec.signals ? "traffic_light" : "priority") + "\"/>\n";
  }
  std::string ring_nodes, ring_edges;
  for (uint32_t i = 0; i < spec.legs; ++i) {
    double a = 2 * M_PI * i / spec.legs;
    std::string arm = Name("a", i);
    std::string hub = ring ? Name("r", i) : "c";
    nodes += "  <node id=\"" + arm + "\" x=\"" + Num((r + spec.arm_length_m) * std::cos(a)) +
             "\" y=\"" + Num((r + spec.arm_length_m) * std::sin(a)) + "\" type=\"priority\"/>\n";
    if (ring) {
      nodes += "  <node id=\"" + hub + "\" x=\"" + Num(r * std::cos(a)) + "\" y=\"" +
               Num(r * std::sin(a)) + "\" type=\"priority\"/>\n";
    }
    edges += "  <edge id=\"in" + std::to_string(i) + "\" from=\"" + arm + "\" to=\"" + hub +
             "\" numLanes=\"" + lanes + "\" speed=\"" + speed + "\" priority=\"1\"/>\n";
    edges += "  <edge id=\"out" + std::to_string(i) + "\" from=\"" + hub + "\" to=\"" + arm +
             "\" numLanes=\"" + lanes + "\" speed=\"" + speed + "\" priority=\"1\"/>\n";
    if (ring) {
      // Counter-clockwise (right-hand traffic), curved along the circle.
      std::string next = Name("r", (i + 1) % spec.legs);
      std::string rid = Name("ring", i);
      std::string shape;
      constexpr int kArcPoints = 8;
      for (int k = 0; k <= kArcPoints; ++k) {
        double t = a + (2 * M_PI / spec.legs) * k / kArcPoints;
        if (k) shape += ' ';
        shape += Xy(r * std::cos(t), r * std::sin(t));
      }
      edges += "  <edge id=\"" + rid + "\" from=\"" + hub + "\" to=\"" + next + "\" numLanes=\"" +
               lanes + "\" speed=\"" + Num(std::min(spec.speed_m_s, 8.33)) +
               "\" priority=\"2\" shape=\"" + shape + "\"/>\n";
      ring_nodes += (i ? " " : "") + hub;
      ring_edges += (i ? " " : "") + rid;
    }
  }
  if (ring) edges += "  <roundabout nodes=\"" + ring_nodes + "\" edges=\"" + ring_edges + "\"/>\n";
  nodes += "</nodes>\n";
  edges += "</edges>\n";
  TopologyInput in;
  in.id = id;
  std::string nod = (fs::path(dir) / (id + ".nod.xml")).string();
  std::string edg = (fs::path(dir) / (id + ".edg.xml")).string();
  MTC_RETURN_IF_ERROR(WriteFileAtomic(nod, nodes));
  MTC_RETURN_IF_ERROR(WriteFileAtomic(edg, edges));
  in.source = {SourceKind::kPlain, {nod, edg}};
  in.split = spec.split;
  in.source_label = CategoryName(spec.category);
  return in;
}

StatusOr<BuildSummary> BuildSynthetic(const std::vector<SyntheticSpec>& specs,
                                      const BuildOptions& options) {
  if (specs.empty()) return InvalidArgument("no synthetic topology asked for");
  std::vector<TopologyInput> inputs;
  for (const auto& spec : specs) {
    auto in = WriteSyntheticSource(spec, (fs::path(options.out_dir) / "sources").string());
    if (!in.ok()) return in.status();
    inputs.push_back(std::move(*in));
  }
  return BuildTopologies(inputs, options);
}

}  // namespace mtc::scenarios
