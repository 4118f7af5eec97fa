// The paper's Table III from evaluation episodes: one row per method,
// penetration and subset ("all", "intersection", "roundabout"), each the mean
// over that subset's successful episodes, with its episodes n/N (N counts
// the failed ones), and paired comparisons of methods (PairedComparison).
// Pure functions, thread-safe.
#pragma once

#include <cmath>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "common/status.h"
#include "mtc/v1/eval.pb.h"

namespace mtc {

// "intersection", "roundabout", or "" (unspecified): the category's name in
// tables, CSV and metrics.csv.
std::string CategoryName(mtc::v1::TopologyCategory c);

// Rows ordered by method (notl, tl, random, then policies by name; labels
// "name@N" of periodic evaluations by N), then penetration, then subset. Failed episodes are left
// out of the means and counted in episodes_failed; a cell whose episodes all failed is a row with
// episodes 0 (and no means: callers that score rows skip it).
std::vector<mtc::v1::EvalRow> AggregateRows(const std::vector<mtc::v1::EpisodeMetrics>& episodes);

// Fills report->rows from report->episodes.
void FillRows(mtc::v1::EvalReport* report);

// Table III as Markdown: a row per (method, penetration), columns per subset
// (throughput 1e-3, avg wait s, collisions per 1000 vehicles), then a
// per-scenario table when `per_scenario`.
std::string FormatMarkdown(const mtc::v1::EvalReport& report, bool per_scenario);
// One line per row: method,penetration,subset,throughput_e3,avg_wait_s,
// collisions_per_1000,episodes,seeds,<the three ci95>,episodes_total
// (episodes of the cell including failed ones: the cell is episodes/episodes_total),
// rv_collisions_per_1000,rv_collisions_per_1000_ci95.
std::string FormatCsv(const mtc::v1::EvalReport& report);
// One line per episode, ordered as the Markdown per-scenario table:
// scenario_id,category,method,penetration,seed,steps,throughput_e3,avg_wait_s,
// collisions,collisions_per_1000,departed,arrived,arrivals_per_hour,
// mean_trip_wait_s,teleports,not_inserted,failed,error, then the collisions by
// kind and by who (rv_collisions_per_1000, collisions_same_lane, _junction_foe,
// _junction_same_movement, _junction_non_foe, _unplaced, _rv_rv, _rv_hv,
// _hv_hv, _rv_collider), safety, shield_interventions
std::string FormatEpisodesCsv(const mtc::v1::EvalReport& report);

// ---------------------------------------------------------------- paired
// A per-episode metric compared between methods: its name in CSV and JSON
// ("throughput_e3"), its label in Markdown ("thr (1e-3)"), digits shown,
// and how to read it from an episode.
struct EpisodeMetric {
  std::string name;
  std::string label;
  int precision = 2;
  std::function<double(const mtc::v1::EpisodeMetrics&)> value;
};
// The paper's three, as in the tables: throughput rate x 1e3, average wait
// (s), collisions per 1000 vehicles; and RV-involved collisions per 1000.
std::vector<EpisodeMetric> TableMetrics();

// Mean of the per-pair differences (method - reference) and the half-width
// of their 95 % t-interval (Student's t, pairs - 1 degrees of freedom; 0
// with fewer than two pairs).
struct PairedDifference {
  double mean = 0;
  double ci95 = 0;
  uint32_t pairs = 0;
  // The interval excludes zero (two pairs or more): only then is the
  // difference a finding.
  bool established() const { return pairs >= 2 && std::abs(mean) > ci95; }
};
// Paired differences of `values` (each a method's value minus its pair's).
PairedDifference PairedOf(const std::vector<double>& differences);

// One cell (method, penetration, subset) against the reference method.
struct PairedCell {
  std::string method;
  double penetration = 0;
  std::string subset;
  uint32_t pairs = 0;
  // Successful episodes of the cell without a successful reference episode
  // of the same scenario and seed (left out of the differences).
  uint32_t unpaired = 0;
  std::vector<PairedDifference> metrics;  // one per metric asked, in order
};

// Every method of `episodes` but `reference`, per cell as AggregateRows
// orders them, paired with `reference` over the same scenario x seed (x
// penetration: a reference run at the cell's penetration, else at its only
// penetration for that scenario and seed, as baselines run at 0 % RV).
// Failed episodes pair with nothing. InvalidArgument naming the methods the
// episodes have when `reference` is not one of them.
StatusOr<std::vector<PairedCell>> PairedComparison(
    const std::vector<mtc::v1::EpisodeMetrics>& episodes, const std::string& reference,
    const std::vector<EpisodeMetric>& metrics);

// The comparison as a Markdown table (each metric "diff ± ci95", marked
// established or not), as CSV (method,penetration,subset,reference,pairs,
// unpaired, then per metric <name>_diff,<name>_ci95,<name>_established) and
// as JSON (an array of objects with the same fields).
std::string FormatPairedMarkdown(const std::vector<PairedCell>& cells, const std::string& reference,
                                 const std::vector<EpisodeMetric>& metrics);
std::string FormatPairedCsv(const std::vector<PairedCell>& cells, const std::string& reference,
                            const std::vector<EpisodeMetric>& metrics);
std::string FormatPairedJson(const std::vector<PairedCell>& cells, const std::string& reference,
                             const std::vector<EpisodeMetric>& metrics);

}  // namespace mtc
