// Benchmark report: the paper's Table I row for a catalog and the
// distribution by category, legs and lanes (the paper's Fig. 4), as Markdown
// and as a PNG plotted by gnuplot.
#pragma once

#include <cstdint>
#include <map>
#include <string>

#include "common/status.h"
#include "mtc/v1/scenario.pb.h"

namespace mtc::scenarios {

struct BenchmarkFigures {
  size_t scenarios = 0, topologies = 0, train_scenarios = 0, test_scenarios = 0;
  size_t test_topologies = 0;
  size_t real_world_topologies = 0;                      // with a country or geographic bounds
  std::map<std::string, size_t> topologies_by_category;  // "intersection", "roundabout"
  uint32_t min_incoming = 0, max_incoming = 0, min_outgoing = 0, max_outgoing = 0;
  uint32_t min_legs = 0, max_legs = 0, min_demand = 0, max_demand = 0;
  size_t countries = 0;
  // Per category: value -> number of topologies.
  std::map<std::string, std::map<uint32_t, size_t>> legs, incoming, outgoing;
  // Topologies whose computed category differs from their label: id -> label.
  std::map<std::string, std::pair<std::string, std::string>>
      disagreements;  // id -> (computed, label)
};

// Counts per topology (its scenarios share one topology). Pure.
BenchmarkFigures ComputeFigures(const mtc::v1::ScenarioCatalog& catalog);

// Table I row, category/split counts, the Fig. 4 distributions and the
// category disagreements, as Markdown. `name` labels the row.
std::string FiguresMarkdown(const BenchmarkFigures& figures, const std::string& name = "mtc");

// Writes `<png_path>` (three histograms: legs, incoming lanes, outgoing
// lanes, by category) with gnuplot, leaving its .dat/.gp inputs beside it.
// FailedPrecondition with gnuplot's stderr when it fails or is missing.
Status PlotFigures(const BenchmarkFigures& figures, const std::string& png_path);

}  // namespace mtc::scenarios
