#include "report/eval_report.h"

#include <algorithm>
#include <cmath>
#include <cctype>
#include <cstdint>
#include <cstdio>
#include <map>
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
    double thr = 0, wait = 0, col = 0;
    uint32_t n = 0;
    // per seed: sums and counts, for the spread over seeds
    std::map<uint64_t, std::tuple<double, double, double, uint32_t>> seed;
  };
  std::map<Key, Acc> acc;
  const char* subsets[] = {"all", "intersection", "roundabout"};
  for (const auto& e : episodes) {
    if (e.failed()) continue;
    int cat = e.category() == mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION ? 1
              : e.category() == mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT ? 2
                                                                      : -1;
    for (int s : {0, cat}) {
      if (s < 0) continue;
      const std::string& m = e.method();
      Acc& a = acc[Key{MethodRank(m), m.substr(0, m.rfind('@')), MethodNumber(m), m,
                       e.penetration(), s}];
      a.thr += e.throughput_rate() * 1e3;
      a.wait += e.avg_wait_s();
      a.col += e.collisions_per_1000();
      ++a.n;
      auto& [st, sw, sc, sn] = a.seed[e.seed()];
      st += e.throughput_rate() * 1e3;
      sw += e.avg_wait_s();
      sc += e.collisions_per_1000();
      ++sn;
    }
  }
  std::vector<mtc::v1::EvalRow> rows;
  for (const auto& [key, a] : acc) {
    mtc::v1::EvalRow r;
    r.set_method(std::get<3>(key));
    r.set_penetration(std::get<4>(key));
    r.set_subset(subsets[std::get<5>(key)]);
    r.set_throughput_rate_e3(a.thr / a.n);
    r.set_avg_wait_s(a.wait / a.n);
    r.set_collisions_per_1000(a.col / a.n);
    r.set_episodes(a.n);
    std::vector<double> thr, wait, col;
    for (const auto& [seed, v] : a.seed) {
      const auto& [st, sw, sc, sn] = v;
      thr.push_back(st / sn);
      wait.push_back(sw / sn);
      col.push_back(sc / sn);
    }
    r.set_seeds(static_cast<uint32_t>(a.seed.size()));
    r.set_throughput_rate_e3_ci95(Ci95(thr));
    r.set_avg_wait_s_ci95(Ci95(wait));
    r.set_collisions_per_1000_ci95(Ci95(col));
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
  os << "| Method | RV % | All: thr (1e-3) | All: wait (s) | All: coll/1000 "
        "| Int: thr | Int: wait | Int: coll/1000 | Rb: thr | Rb: wait | Rb: coll/1000 |\n";
  os << "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  for (const auto& k : order) {
    os << "| " << k.first << " | " << Fmt(k.second * 100, 0);
    for (const char* s : {"all", "intersection", "roundabout"}) {
      auto it = cells[k].find(s);
      if (it == cells[k].end()) {
        os << " | – | – | –";
      } else {
        const auto& r = *it->second;
        auto cell = [&](double v, double ci, int prec) {
          return Fmt(v, prec) + (r.seeds() >= 2 ? " ± " + Fmt(ci, prec) : "");
        };
        os << " | " << cell(r.throughput_rate_e3(), r.throughput_rate_e3_ci95(), 2) << " | "
           << cell(r.avg_wait_s(), r.avg_wait_s_ci95(), 2) << " | "
           << cell(r.collisions_per_1000(), r.collisions_per_1000_ci95(), 1);
      }
    }
    os << " |\n";
  }
  os << "\nthr: throughput rate (arrivals this step / vehicles in the network, mean over steps) "
        "x 1e-3; wait: mean current waiting time of the vehicles in the network (s, mean over "
        "steps); coll/1000: collisions per 1000 departed vehicles. Means over the episodes of "
        "each cell; ± the 95 % t-interval over seeds (each seed's mean over the cell's "
        "scenarios) where a cell has two seeds or more.\n";
  if (per_scenario && report.episodes_size() > 0) {
    os << "\n| Scenario | Method | RV % | Seed | thr (1e-3) | wait (s) | coll/1000 | arrivals/h "
          "| trip wait (s) | teleports | not inserted | status |\n";
    os << "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n";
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
         << Fmt(e->collisions_per_1000(), 1) << " | " << Fmt(e->arrivals_per_hour(), 0) << " | "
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
        "not_inserted,failed,error\n";
  for (const auto* e : SortedEpisodes(report)) {
    const std::string category = CategoryName(e->category());
    os << CsvField(e->scenario_id()) << "," << category << "," << CsvField(e->method()) << ","
       << Fmt(e->penetration(), 2) << "," << e->seed() << "," << e->steps() << ","
       << Fmt(e->throughput_rate() * 1e3, 4) << "," << Fmt(e->avg_wait_s(), 3) << ","
       << e->collisions() << "," << Fmt(e->collisions_per_1000(), 3) << "," << e->departed() << ","
       << e->arrived() << "," << Fmt(e->arrivals_per_hour(), 1) << ","
       << Fmt(e->mean_trip_wait_s(), 2) << "," << e->teleports() << "," << e->not_inserted() << ","
       << (e->failed() ? 1 : 0) << "," << CsvField(e->error()) << "\n";
  }
  return os.str();
}

std::string FormatCsv(const mtc::v1::EvalReport& report) {
  std::ostringstream os;
  os << "method,penetration,subset,throughput_e3,avg_wait_s,collisions_per_1000,episodes,seeds,"
        "throughput_e3_ci95,avg_wait_s_ci95,collisions_per_1000_ci95\n";
  for (const auto& r : report.rows()) {
    os << r.method() << "," << Fmt(r.penetration(), 2) << "," << r.subset() << ","
       << Fmt(r.throughput_rate_e3(), 4) << "," << Fmt(r.avg_wait_s(), 3) << ","
       << Fmt(r.collisions_per_1000(), 3) << "," << r.episodes() << "," << r.seeds() << ","
       << Fmt(r.throughput_rate_e3_ci95(), 4) << "," << Fmt(r.avg_wait_s_ci95(), 3) << ","
       << Fmt(r.collisions_per_1000_ci95(), 3) << "\n";
  }
  return os.str();
}

}  // namespace mtc
