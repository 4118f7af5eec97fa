#include "report/eval_report.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <map>
#include <set>
#include <sstream>
#include <tuple>

namespace mtc {
namespace {

int MethodRank(const std::string& m) {
  if (m == "notl") return 0;
  if (m == "tl") return 1;
  if (m == "random") return 2;
  return 3;
}

// Periodic evaluations of a train job label their policy "policy@<updates>":
// those sort by the number, so the table reads as a learning curve.
uint64_t MethodNumber(const std::string& m) {
  const auto at = m.rfind('@');
  if (at == std::string::npos || at + 1 >= m.size()) return 0;
  uint64_t n = 0;
  for (size_t i = at + 1; i < m.size(); ++i) {
    if (m[i] < '0' || m[i] > '9') return 0;
    n = n * 10 + static_cast<uint64_t>(m[i] - '0');
  }
  return n;
}

// Student's t, two-sided 95 %, for n-1 degrees of freedom (n seeds).
double T975(size_t dof) {
  static const double kT[] = {0,      12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306,
                              2.262,  2.228,  2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110,
                              2.101,  2.093,  2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
                              2.052,  2.048,  2.045, 2.042};
  return dof < sizeof(kT) / sizeof(kT[0]) ? kT[dof] : 1.96;
}

// Half-width of the 95 % t-interval of the mean of `v` (0 when n < 2).
double Ci95(const std::vector<double>& v) {
  const size_t n = v.size();
  if (n < 2) return 0;
  double mean = 0;
  for (double x : v) mean += x;
  mean /= static_cast<double>(n);
  double ss = 0;
  for (double x : v) ss += (x - mean) * (x - mean);
  return T975(n - 1) * std::sqrt(ss / static_cast<double>(n - 1)) / std::sqrt(static_cast<double>(n));
}

std::string Fmt(double v, int prec) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", prec, v);
  return buf;
}

}  // namespace

std::string CategoryName(mtc::v1::TopologyCategory c) {
  switch (c) {
    case mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION:
      return "intersection";
    case mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT:
      return "roundabout";
    default:
      return "";
  }
}

std::vector<mtc::v1::EvalRow> AggregateRows(const std::vector<mtc::v1::EpisodeMetrics>& episodes) {
  // rank, base name, number after '@', method, penetration, subset
  using Key = std::tuple<int, std::string, uint64_t, std::string, double, int>;
  struct Acc {
    double thr = 0, wait = 0, col = 0, rv = 0;
    uint32_t n = 0, failed = 0;
    // per seed: sums and counts, for the spread over seeds
    std::map<uint64_t, std::tuple<double, double, double, double, uint32_t>> seed;
  };
  std::map<Key, Acc> acc;
  const char* subsets[] = {"all", "intersection", "roundabout"};
  for (const auto& e : episodes) {
    int cat = e.category() == mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION ? 1
              : e.category() == mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT ? 2
                                                                      : -1;
    for (int s : {0, cat}) {
      if (s < 0) continue;
      const std::string& m = e.method();
      Acc& a = acc[Key{MethodRank(m), m.substr(0, m.rfind('@')), MethodNumber(m), m,
                       e.penetration(), s}];
      if (e.failed()) {
        ++a.failed;
        continue;
      }
      a.thr += e.throughput_rate() * 1e3;
      a.wait += e.avg_wait_s();
      a.col += e.collisions_per_1000();
      a.rv += e.rv_collisions_per_1000();
      ++a.n;
      auto& [st, sw, sc, sr, sn] = a.seed[e.seed()];
      st += e.throughput_rate() * 1e3;
      sw += e.avg_wait_s();
      sc += e.collisions_per_1000();
      sr += e.rv_collisions_per_1000();
      ++sn;
    }
  }
  std::vector<mtc::v1::EvalRow> rows;
  for (const auto& [key, a] : acc) {
    mtc::v1::EvalRow r;
    r.set_method(std::get<3>(key));
    r.set_penetration(std::get<4>(key));
    r.set_subset(subsets[std::get<5>(key)]);
    const double n = a.n > 0 ? a.n : 1;  // a cell of failed episodes only: no means
    r.set_throughput_rate_e3(a.thr / n);
    r.set_avg_wait_s(a.wait / n);
    r.set_collisions_per_1000(a.col / n);
    r.set_rv_collisions_per_1000(a.rv / n);
    r.set_episodes(a.n);
    r.set_episodes_failed(a.failed);
    std::vector<double> thr, wait, col, rv;
    for (const auto& [seed, v] : a.seed) {
      const auto& [st, sw, sc, sr, sn] = v;
      thr.push_back(st / sn);
      wait.push_back(sw / sn);
      col.push_back(sc / sn);
      rv.push_back(sr / sn);
    }
    r.set_seeds(static_cast<uint32_t>(a.seed.size()));
    r.set_throughput_rate_e3_ci95(Ci95(thr));
    r.set_avg_wait_s_ci95(Ci95(wait));
    r.set_collisions_per_1000_ci95(Ci95(col));
    r.set_rv_collisions_per_1000_ci95(Ci95(rv));
    rows.push_back(std::move(r));
  }
  return rows;
}

void FillRows(mtc::v1::EvalReport* report) {
  std::vector<mtc::v1::EpisodeMetrics> eps(report->episodes().begin(), report->episodes().end());
  report->clear_rows();
  for (auto& r : AggregateRows(eps)) *report->add_rows() = std::move(r);
}

std::string FormatMarkdown(const mtc::v1::EvalReport& report, bool per_scenario) {
  std::ostringstream os;
  // Group rows by (method, penetration) preserving order.
  std::vector<std::pair<std::string, double>> order;
  std::map<std::pair<std::string, double>, std::map<std::string, const mtc::v1::EvalRow*>> cells;
  for (const auto& r : report.rows()) {
    auto k = std::make_pair(r.method(), r.penetration());
    if (!cells.count(k)) order.push_back(k);
    cells[k][r.subset()] = &r;
  }
  if (report.partial()) {
    os << "**Partial result**: " << report.partial_reason() << "\n\n";
  }
  os << "| Method | RV % | episodes | All: thr (1e-3) | All: wait (s) | All: coll/1000 "
        "| All: RV coll/1000 | Int: thr | Int: wait | Int: coll/1000 | Int: RV coll/1000 "
        "| Rb: thr | Rb: wait | Rb: coll/1000 | Rb: RV coll/1000 |\n";
  os << "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  for (const auto& k : order) {
    os << "| " << k.first << " | " << Fmt(k.second * 100, 0);
    {
      auto all = cells[k].find("all");
      if (all == cells[k].end()) {
        os << " | –";
      } else {
        const auto& r = *all->second;
        os << " | " << r.episodes() << "/" << r.episodes() + r.episodes_failed();
      }
    }
    for (const char* s : {"all", "intersection", "roundabout"}) {
      auto it = cells[k].find(s);
      if (it == cells[k].end()) {
        os << " | – | – | – | –";
      } else if (it->second->episodes() == 0) {
        os << " | failed | failed | failed | failed";
      } else {
        const auto& r = *it->second;
        auto cell = [&](double v, double ci, int prec) {
          return Fmt(v, prec) + (r.seeds() >= 2 ? " ± " + Fmt(ci, prec) : "");
        };
        os << " | " << cell(r.throughput_rate_e3(), r.throughput_rate_e3_ci95(), 2) << " | "
           << cell(r.avg_wait_s(), r.avg_wait_s_ci95(), 2) << " | "
           << cell(r.collisions_per_1000(), r.collisions_per_1000_ci95(), 1) << " | "
           << cell(r.rv_collisions_per_1000(), r.rv_collisions_per_1000_ci95(), 1);
      }
    }
    os << " |\n";
  }
  os << "\nepisodes: n/N, the cell's episodes in the means of N run (the others failed: "
        "see the per-scenario table). thr: throughput rate (arrivals this step / vehicles in the "
        "network, mean over steps) "
        "x 1e-3; wait: mean current waiting time of the vehicles in the network (s, mean over "
        "steps); coll/1000: collisions per 1000 departed vehicles; RV coll/1000: those with an RV "
        "in them (RV-RV or RV-HV; the rest are HV-HV). Means over the episodes of "
        "each cell; ± the 95 % t-interval over seeds (each seed's mean over the cell's "
        "scenarios) where a cell has two seeds or more.\n";
  if (per_scenario && report.episodes_size() > 0) {
    os << "\n| Scenario | Method | RV % | Seed | thr (1e-3) | wait (s) | coll/1000 "
          "| RV coll/1000 | kinds lane/foe/move/non-foe/unplaced | RV-RV/RV-HV/HV-HV | safety "
          "| arrivals/h | trip wait (s) | teleports | not inserted | status |\n";
    os << "|---|---|---:|---:|---:|---:|---:|---:|---|---|---|---:|---:|---:|---:|---|\n";
    std::vector<const mtc::v1::EpisodeMetrics*> eps;
    for (const auto& e : report.episodes()) eps.push_back(&e);
    std::sort(eps.begin(), eps.end(), [](auto* a, auto* b) {
      return std::make_tuple(a->scenario_id(), a->method(), a->penetration(), a->seed()) <
             std::make_tuple(b->scenario_id(), b->method(), b->penetration(), b->seed());
    });
    for (const auto* e : eps) {
      os << "| " << e->scenario_id() << " | " << e->method() << " | "
         << Fmt(e->penetration() * 100, 0) << " | " << e->seed() << " | "
         << Fmt(e->throughput_rate() * 1e3, 2) << " | " << Fmt(e->avg_wait_s(), 2) << " | "
         << Fmt(e->collisions_per_1000(), 1) << " | " << Fmt(e->rv_collisions_per_1000(), 1)
         << " | " << e->collisions_same_lane() << "/" << e->collisions_junction_foe() << "/"
         << e->collisions_junction_same_movement() << "/" << e->collisions_junction_non_foe()
         << "/" << e->collisions_unplaced() << " | " << e->collisions_rv_rv() << "/"
         << e->collisions_rv_hv() << "/" << e->collisions_hv_hv() << " | "
         << (e->safety().empty() ? "off" : e->safety()) << " | " << Fmt(e->arrivals_per_hour(), 0)
         << " | "
         << Fmt(e->mean_trip_wait_s(), 1) << " | " << e->teleports() << " | " << e->not_inserted()
         << " | " << (e->failed() ? "failed: " + e->error() : "ok") << " |\n";
    }
  }
  return os.str();
}

namespace {
std::vector<const mtc::v1::EpisodeMetrics*> SortedEpisodes(const mtc::v1::EvalReport& report) {
  std::vector<const mtc::v1::EpisodeMetrics*> eps;
  for (const auto& e : report.episodes()) eps.push_back(&e);
  std::sort(eps.begin(), eps.end(), [](auto* a, auto* b) {
    return std::make_tuple(a->scenario_id(), a->method(), a->penetration(), a->seed()) <
           std::make_tuple(b->scenario_id(), b->method(), b->penetration(), b->seed());
  });
  return eps;
}

// A CSV field: quoted when it holds a comma, a quote or a line break.
std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) {
    if (c == '"') out += '"';
    out += (c == '\n' || c == '\r') ? ' ' : c;
  }
  return out + "\"";
}
}  // namespace

std::string FormatEpisodesCsv(const mtc::v1::EvalReport& report) {
  std::ostringstream os;
  os << "scenario_id,category,method,penetration,seed,steps,throughput_e3,avg_wait_s,collisions,"
        "collisions_per_1000,departed,arrived,arrivals_per_hour,mean_trip_wait_s,teleports,"
        "not_inserted,failed,error,rv_collisions_per_1000,collisions_same_lane,"
        "collisions_junction_foe,collisions_junction_same_movement,collisions_junction_non_foe,"
        "collisions_unplaced,collisions_rv_rv,collisions_rv_hv,collisions_hv_hv,"
        "collisions_rv_collider,safety,shield_interventions\n";
  for (const auto* e : SortedEpisodes(report)) {
    const std::string category = CategoryName(e->category());
    os << CsvField(e->scenario_id()) << "," << category << "," << CsvField(e->method()) << ","
       << Fmt(e->penetration(), 2) << "," << e->seed() << "," << e->steps() << ","
       << Fmt(e->throughput_rate() * 1e3, 4) << "," << Fmt(e->avg_wait_s(), 3) << ","
       << e->collisions() << "," << Fmt(e->collisions_per_1000(), 3) << "," << e->departed() << ","
       << e->arrived() << "," << Fmt(e->arrivals_per_hour(), 1) << ","
       << Fmt(e->mean_trip_wait_s(), 2) << "," << e->teleports() << "," << e->not_inserted() << ","
       << (e->failed() ? 1 : 0) << "," << CsvField(e->error()) << ","
       << Fmt(e->rv_collisions_per_1000(), 3) << "," << e->collisions_same_lane() << ","
       << e->collisions_junction_foe() << "," << e->collisions_junction_same_movement() << ","
       << e->collisions_junction_non_foe() << "," << e->collisions_unplaced() << ","
       << e->collisions_rv_rv() << "," << e->collisions_rv_hv() << "," << e->collisions_hv_hv()
       << "," << e->collisions_rv_collider() << "," << (e->safety().empty() ? "off" : e->safety())
       << "," << e->shield_interventions() << "\n";
  }
  return os.str();
}

std::string FormatCsv(const mtc::v1::EvalReport& report) {
  std::ostringstream os;
  os << "method,penetration,subset,throughput_e3,avg_wait_s,collisions_per_1000,episodes,seeds,"
        "throughput_e3_ci95,avg_wait_s_ci95,collisions_per_1000_ci95,episodes_total,"
        "rv_collisions_per_1000,rv_collisions_per_1000_ci95\n";
  for (const auto& r : report.rows()) {
    os << r.method() << "," << Fmt(r.penetration(), 2) << "," << r.subset() << ","
       << Fmt(r.throughput_rate_e3(), 4) << "," << Fmt(r.avg_wait_s(), 3) << ","
       << Fmt(r.collisions_per_1000(), 3) << "," << r.episodes() << "," << r.seeds() << ","
       << Fmt(r.throughput_rate_e3_ci95(), 4) << "," << Fmt(r.avg_wait_s_ci95(), 3) << ","
       << Fmt(r.collisions_per_1000_ci95(), 3) << "," << r.episodes() + r.episodes_failed() << ","
       << Fmt(r.rv_collisions_per_1000(), 3) << "," << Fmt(r.rv_collisions_per_1000_ci95(), 3)
       << "\n";
  }
  return os.str();
}

std::vector<EpisodeMetric> TableMetrics() {
  return {
      {"throughput_e3", "thr (1e-3)", 2,
       [](const mtc::v1::EpisodeMetrics& e) { return e.throughput_rate() * 1e3; }},
      {"avg_wait_s", "wait (s)", 2,
       [](const mtc::v1::EpisodeMetrics& e) { return e.avg_wait_s(); }},
      {"collisions_per_1000", "coll/1000", 2,
       [](const mtc::v1::EpisodeMetrics& e) { return e.collisions_per_1000(); }},
      {"rv_collisions_per_1000", "RV coll/1000", 2,
       [](const mtc::v1::EpisodeMetrics& e) { return e.rv_collisions_per_1000(); }},
  };
}

PairedDifference PairedOf(const std::vector<double>& differences) {
  PairedDifference d;
  d.pairs = static_cast<uint32_t>(differences.size());
  if (differences.empty()) return d;
  for (double x : differences) d.mean += x;
  d.mean /= static_cast<double>(differences.size());
  d.ci95 = Ci95(differences);
  return d;
}

StatusOr<std::vector<PairedCell>> PairedComparison(
    const std::vector<mtc::v1::EpisodeMetrics>& episodes, const std::string& reference,
    const std::vector<EpisodeMetric>& metrics) {
  std::set<std::string> methods;
  for (const auto& e : episodes) methods.insert(e.method());
  if (!methods.count(reference)) {
    std::string has;
    for (const auto& m : methods) has += (has.empty() ? "" : ", ") + m;
    return InvalidArgument("--vs " + reference + ": the job ran no method '" + reference +
                           "' (it has: " + (has.empty() ? "no episodes yet" : has) + ")");
  }
  // The reference's successful episodes by scenario and seed, then penetration.
  std::map<std::pair<std::string, uint64_t>, std::map<double, const mtc::v1::EpisodeMetrics*>> ref;
  for (const auto& e : episodes) {
    if (e.method() == reference && !e.failed()) {
      ref[{e.scenario_id(), e.seed()}][e.penetration()] = &e;
    }
  }
  using Key = std::tuple<int, std::string, uint64_t, std::string, double, int>;
  struct Acc {
    std::vector<std::vector<double>> diffs;
    uint32_t unpaired = 0;
  };
  std::map<Key, Acc> acc;
  for (const auto& e : episodes) {
    if (e.method() == reference || e.failed()) continue;
    const mtc::v1::EpisodeMetrics* partner = nullptr;
    if (auto it = ref.find({e.scenario_id(), e.seed()}); it != ref.end()) {
      auto same = it->second.find(e.penetration());
      if (same != it->second.end()) {
        partner = same->second;
      } else if (it->second.size() == 1) {
        partner = it->second.begin()->second;
      }
    }
    const int cat = e.category() == mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION ? 1
                    : e.category() == mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT ? 2
                                                                            : -1;
    for (int s : {0, cat}) {
      if (s < 0) continue;
      const std::string& m = e.method();
      Acc& a = acc[Key{MethodRank(m), m.substr(0, m.rfind('@')), MethodNumber(m), m,
                       e.penetration(), s}];
      a.diffs.resize(metrics.size());
      if (!partner) {
        ++a.unpaired;
        continue;
      }
      for (size_t i = 0; i < metrics.size(); ++i) {
        a.diffs[i].push_back(metrics[i].value(e) - metrics[i].value(*partner));
      }
    }
  }
  const char* subsets[] = {"all", "intersection", "roundabout"};
  std::vector<PairedCell> out;
  for (const auto& [key, a] : acc) {
    PairedCell c;
    c.method = std::get<3>(key);
    c.penetration = std::get<4>(key);
    c.subset = subsets[std::get<5>(key)];
    c.unpaired = a.unpaired;
    for (const auto& d : a.diffs) c.metrics.push_back(PairedOf(d));
    c.pairs = c.metrics.empty() ? 0 : c.metrics[0].pairs;
    out.push_back(std::move(c));
  }
  return out;
}

namespace {
std::string Signed(double v, int prec) { return (v >= 0 ? "+" : "") + Fmt(v, prec); }
}  // namespace

std::string FormatPairedMarkdown(const std::vector<PairedCell>& cells, const std::string& reference,
                                 const std::vector<EpisodeMetric>& metrics) {
  std::ostringstream os;
  os << "| Method | RV % | Subset | pairs |";
  for (const auto& m : metrics) os << " Δ " << m.label << " |";
  os << "\n|---|---:|---|---:|";
  for (size_t i = 0; i < metrics.size(); ++i) os << "---:|";
  os << "\n";
  for (const auto& c : cells) {
    os << "| " << c.method << " | " << Fmt(c.penetration * 100, 0) << " | " << c.subset << " | "
       << c.pairs;
    if (c.unpaired) os << " (" << c.unpaired << " unpaired)";
    os << " |";
    for (size_t i = 0; i < metrics.size() && i < c.metrics.size(); ++i) {
      const auto& d = c.metrics[i];
      os << " " << Signed(d.mean, metrics[i].precision) << " ± "
         << Fmt(d.ci95, metrics[i].precision)
         << (d.established() ? " established" : " not established") << " |";
    }
    os << "\n";
  }
  os << "\nΔ: the method minus " << reference
     << " over the same scenario x seed episodes (at the cell's penetration, else " << reference
     << "'s only one), mean of the pairs ± the half-width of their paired 95 % t-interval; "
        "established only when that interval excludes zero.\n";
  return os.str();
}

std::string FormatPairedCsv(const std::vector<PairedCell>& cells, const std::string& reference,
                            const std::vector<EpisodeMetric>& metrics) {
  std::ostringstream os;
  os << "method,penetration,subset,reference,pairs,unpaired";
  for (const auto& m : metrics)
    os << "," << m.name << "_diff," << m.name << "_ci95," << m.name << "_established";
  os << "\n";
  for (const auto& c : cells) {
    os << CsvField(c.method) << "," << Fmt(c.penetration, 2) << "," << c.subset << ","
       << CsvField(reference) << "," << c.pairs << "," << c.unpaired;
    for (size_t i = 0; i < metrics.size() && i < c.metrics.size(); ++i) {
      os << "," << Fmt(c.metrics[i].mean, 4) << "," << Fmt(c.metrics[i].ci95, 4) << ","
         << (c.metrics[i].established() ? 1 : 0);
    }
    os << "\n";
  }
  return os.str();
}

namespace {
std::string JsonString(const std::string& s) {
  std::string out = "\"";
  for (unsigned char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += static_cast<char>(c);
    } else if (c < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\u%04x", c);
      out += buf;
    } else {
      out += static_cast<char>(c);
    }
  }
  return out + "\"";
}
}  // namespace

std::string FormatPairedJson(const std::vector<PairedCell>& cells, const std::string& reference,
                             const std::vector<EpisodeMetric>& metrics) {
  std::ostringstream os;
  os << "[";
  for (size_t k = 0; k < cells.size(); ++k) {
    const auto& c = cells[k];
    os << (k ? ",\n " : "\n ") << "{\"method\": " << JsonString(c.method)
       << ", \"penetration\": " << Fmt(c.penetration, 4) << ", \"subset\": " << JsonString(c.subset)
       << ", \"reference\": " << JsonString(reference) << ", \"pairs\": " << c.pairs
       << ", \"unpaired\": " << c.unpaired;
    for (size_t i = 0; i < metrics.size() && i < c.metrics.size(); ++i) {
      const auto& d = c.metrics[i];
      os << ", " << JsonString(metrics[i].name) << ": {\"diff\": " << Fmt(d.mean, 6)
         << ", \"ci95\": " << Fmt(d.ci95, 6)
         << ", \"established\": " << (d.established() ? "true" : "false") << "}";
    }
    os << "}";
  }
  os << "\n]\n";
  return os.str();
}

}  // namespace mtc
