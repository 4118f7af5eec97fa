#include "scenarios/report.h"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <set>

#include "common/file_util.h"
#include "scenarios/subprocess.h"
#include "scenarios/topology.h"

namespace mtc::scenarios {
namespace {

std::string Range(uint32_t lo, uint32_t hi) {
  std::string s = "[";
  s += std::to_string(lo);
  s += ',';
  s += std::to_string(hi);
  s += ']';
  return s;
}

std::string Percent(size_t part, size_t whole) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.1f %%", whole == 0 ? 0.0 : 100.0 * part / whole);
  return buf;
}

const char* kCategories[] = {"intersection", "roundabout"};

// The maps' licence asks for this wherever data derived from them is shown.
constexpr const char* kAttribution =
    "Map data \u00a9 OpenStreetMap contributors, Open Database License 1.0.";

std::string Histogram(const BenchmarkFigures& f,
                      const std::map<std::string, std::map<uint32_t, size_t>>& h,
                      const std::string& what) {
  std::set<uint32_t> values;
  for (const auto& [cat, m] : h)
    for (const auto& [v, n] : m) values.insert(v);
  std::string out =
      "| " + what + " | intersection | roundabout | all |\n| ---: | ---: | ---: | ---: |\n";
  for (uint32_t v : values) {
    size_t a = 0, b = 0;
    if (auto it = h.find("intersection"); it != h.end() && it->second.count(v))
      a = it->second.at(v);
    if (auto it = h.find("roundabout"); it != h.end() && it->second.count(v)) b = it->second.at(v);
    out += "| " + std::to_string(v) + " | " + std::to_string(a) + " | " + std::to_string(b) +
           " | " + std::to_string(a + b) + " |\n";
  }
  (void)f;
  return out;
}

}  // namespace

BenchmarkFigures ComputeFigures(const mtc::v1::ScenarioCatalog& catalog) {
  BenchmarkFigures f;
  std::set<std::string> seen, countries, demands_seen;
  bool first = true, first_demand = true;
  for (const auto& s : catalog.scenarios()) {
    ++f.scenarios;
    (s.split() == mtc::v1::SPLIT_TEST ? f.test_scenarios : f.train_scenarios)++;
    if (first_demand) {
      f.min_demand = f.max_demand = s.demand_veh_h();
      first_demand = false;
    }
    f.min_demand = std::min(f.min_demand, s.demand_veh_h());
    f.max_demand = std::max(f.max_demand, s.demand_veh_h());
    if (!seen.insert(s.topology_id()).second) continue;
    const auto& st = s.stats();
    ++f.topologies;
    if (s.split() == mtc::v1::SPLIT_TEST) ++f.test_topologies;
    std::string cat = CategoryName(st.category());
    ++f.topologies_by_category[cat];
    if (!st.country().empty() || st.bounds().max_lat() != 0 || st.bounds().max_lon() != 0)
      ++f.real_world_topologies;
    if (!st.country().empty()) countries.insert(st.country());
    if (first) {
      f.min_incoming = f.max_incoming = st.incoming_lanes();
      f.min_outgoing = f.max_outgoing = st.outgoing_lanes();
      f.min_legs = f.max_legs = st.legs();
      first = false;
    }
    f.min_incoming = std::min(f.min_incoming, st.incoming_lanes());
    f.max_incoming = std::max(f.max_incoming, st.incoming_lanes());
    f.min_outgoing = std::min(f.min_outgoing, st.outgoing_lanes());
    f.max_outgoing = std::max(f.max_outgoing, st.outgoing_lanes());
    f.min_legs = std::min(f.min_legs, st.legs());
    f.max_legs = std::max(f.max_legs, st.legs());
    ++f.legs[cat][st.legs()];
    ++f.incoming[cat][st.incoming_lanes()];
    ++f.outgoing[cat][st.outgoing_lanes()];
    if (!st.source_category().empty())
      f.disagreements[s.topology_id()] = {cat, st.source_category()};
  }
  f.countries = countries.size();
  return f;
}

std::string FiguresMarkdown(const BenchmarkFigures& f, const std::string& name) {
  std::string categories;
  size_t n_int = f.topologies_by_category.count("intersection")
                     ? f.topologies_by_category.at("intersection")
                     : 0;
  size_t n_rb =
      f.topologies_by_category.count("roundabout") ? f.topologies_by_category.at("roundabout") : 0;
  categories = (n_int && n_rb) ? "Both" : n_int ? "Intersection" : n_rb ? "Roundabout" : "-";
  std::string real = f.real_world_topologies == f.topologies && f.topologies > 0 ? "Yes"
                     : f.real_world_topologies == 0                              ? "No"
                                                                                 : "Partly";
  std::string md = "## Table I row\n\n";
  md +=
      "| Methods | Scenarios # | Real-world | Scenario Categories | Incoming lanes # | Outgoing "
      "lanes # "
      "| Legs # | Traffic demand (veh/hr) | Countries # |\n";
  md += "| --- | ---: | --- | --- | --- | --- | --- | --- | ---: |\n";
  md += "| " + name + " | " + std::to_string(f.scenarios) + " | " + real + " | " + categories +
        " | " + Range(f.min_incoming, f.max_incoming) + " | " +
        Range(f.min_outgoing, f.max_outgoing) + " | " + Range(f.min_legs, f.max_legs) + " | " +
        Range(f.min_demand, f.max_demand) + " | " + std::to_string(f.countries) + " |\n\n";
  md += "## Composition\n\n";
  md += std::to_string(f.topologies) + " topologies, " + std::to_string(f.scenarios) +
        " scenarios (" + std::to_string(f.train_scenarios) + " train, " +
        std::to_string(f.test_scenarios) + " test; " + std::to_string(f.test_topologies) +
        " test topologies).\n\n";
  md += "| category | topologies | share |\n| --- | ---: | ---: |\n";
  for (const char* c : kCategories) {
    size_t n = f.topologies_by_category.count(c) ? f.topologies_by_category.at(c) : 0;
    md += std::string("| ") + c + " | " + std::to_string(n) + " | " + Percent(n, f.topologies) +
          " |\n";
  }
  md += "\n## Distribution (Fig. 4): topologies by legs\n\n" + Histogram(f, f.legs, "legs");
  md += "\n## Distribution (Fig. 4): topologies by incoming lanes\n\n" +
        Histogram(f, f.incoming, "incoming lanes");
  md += "\n## Distribution (Fig. 4): topologies by outgoing lanes\n\n" +
        Histogram(f, f.outgoing, "outgoing lanes");
  md += "\n## Computed category differs from the label\n\n";
  md +=
      "Category computed from the network (roundabout elements, one-way rings); the label is "
      "upstream's.\n\n";
  if (f.disagreements.empty()) {
    md += "None.\n";
  } else {
    md += "| topology | computed | label |\n| --- | --- | --- |\n";
    for (const auto& [id, p] : f.disagreements)
      md += "| " + id + " | " + p.first + " | " + p.second + " |\n";
  }
  if (f.real_world_topologies > 0) md += "\n" + std::string(kAttribution) + "\n";
  return md;
}

Status PlotFigures(const BenchmarkFigures& f, const std::string& png_path) {
  namespace fs = std::filesystem;
  fs::path png(png_path);
  fs::path base = png.parent_path() / png.stem();
  struct Panel {
    const char* key;
    const char* title;
    const std::map<std::string, std::map<uint32_t, size_t>>* h;
  };
  Panel panels[] = {{"legs", "Legs", &f.legs},
                    {"incoming", "Incoming lanes", &f.incoming},
                    {"outgoing", "Outgoing lanes", &f.outgoing}};
  std::string script =
      "# Fig. 4-style distribution of the benchmark, written by mtc-scenarios stats\n"
      "set terminal pngcairo size 1500,480 font 'Sans,11'\n"
      "set output '" +
      png.string() +
      "'\n"
      "set multiplot layout 1,3 title \"Benchmark topologies by legs and lanes (" +
      std::to_string(f.topologies) + " topologies)" +
      (f.real_world_topologies > 0 ? std::string("\\n") + kAttribution : std::string()) +
      "\"\n"
      "set style data histograms\nset style histogram rowstacked\nset style fill solid 0.85 border "
      "-1\n"
      "set boxwidth 0.8\nset ylabel 'topologies'\nset key top right\nset grid ytics\nset yrange "
      "[0:*]\n";
  for (const Panel& p : panels) {
    std::set<uint32_t> values;
    for (const auto& [cat, m] : *p.h)
      for (const auto& [v, n] : m) values.insert(v);
    std::string dat = "# value intersection roundabout\n";
    for (uint32_t v : values) {
      auto count = [&](const char* cat) -> size_t {
        auto it = p.h->find(cat);
        if (it == p.h->end()) return 0;
        auto jt = it->second.find(v);
        return jt == it->second.end() ? 0 : jt->second;
      };
      dat += std::to_string(v) + " " + std::to_string(count("intersection")) + " " +
             std::to_string(count("roundabout")) + "\n";
    }
    if (values.empty()) dat += "0 0 0\n";
    std::string dat_path = base.string() + "-" + p.key + ".dat";
    MTC_RETURN_IF_ERROR(WriteFileAtomic(dat_path, dat));
    script += std::string("set title '") + p.title + "'\nset xlabel '" + p.title + "'\n" +
              "plot '" + dat_path +
              "' using 2:xtic(1) title 'intersection' lc rgb '#4477aa', '' using 3 title "
              "'roundabout' lc rgb '#ee6677'\n";
  }
  script += "unset multiplot\n";
  std::string gp_path = base.string() + ".gp";
  MTC_RETURN_IF_ERROR(WriteFileAtomic(gp_path, script));
  std::string gnuplot = "gnuplot";
  if (const char* g = std::getenv("MTC_GNUPLOT")) gnuplot = g;
  auto r = RunTool("plot " + png.string(), {gnuplot, gp_path});
  if (!r.ok()) return r.status();
  std::error_code ec;
  if (!fs::is_regular_file(png, ec) || fs::file_size(png, ec) == 0) {
    return Internal("gnuplot wrote no " + png.string());
  }
  return Status::Ok();
}

}  // namespace mtc::scenarios
