// The paper's Table III from evaluation episodes: one row per method,
// penetration and subset ("all", "intersection", "roundabout"), each the mean
// over that subset's successful episodes. Pure functions, thread-safe.
#pragma once

#include <string>
#include <vector>

#include "mtc/v1/eval.pb.h"

namespace mtc {

// "intersection", "roundabout", or "" (unspecified): the category's name in
// tables, CSV and metrics.csv.
std::string CategoryName(mtc::v1::TopologyCategory c);

// Rows ordered by method (notl, tl, random, then policies by name; labels
// "name@N" of periodic evaluations by N), then penetration, then subset. Failed episodes are left out of the means.
std::vector<mtc::v1::EvalRow> AggregateRows(const std::vector<mtc::v1::EpisodeMetrics>& episodes);

// Fills report->rows from report->episodes.
void FillRows(mtc::v1::EvalReport* report);

// Table III as Markdown: a row per (method, penetration), columns per subset
// (throughput 1e-3, avg wait s, collisions per 1000 vehicles), then a
// per-scenario table when `per_scenario`.
std::string FormatMarkdown(const mtc::v1::EvalReport& report, bool per_scenario);
// One line per row: method,penetration,subset,throughput_e3,avg_wait_s,collisions_per_1000,episodes
std::string FormatCsv(const mtc::v1::EvalReport& report);
// One line per episode, ordered as the Markdown per-scenario table:
// scenario_id,category,method,penetration,seed,steps,throughput_e3,avg_wait_s,
// collisions,collisions_per_1000,departed,arrived,arrivals_per_hour,
// mean_trip_wait_s,teleports,not_inserted,failed,error
std::string FormatEpisodesCsv(const mtc::v1::EvalReport& report);

}  // namespace mtc
