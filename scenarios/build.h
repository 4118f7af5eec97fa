// The build pipeline: maps -> topologies (network + stats) -> scenarios
// (one per demand level) -> catalog. Incremental (an unchanged topology is
// not rebuilt), parallel across topologies, atomic per topology.
//
// Layout under `out_dir`:
//   catalog.json                          mtc.v1.ScenarioCatalog
//   topologies/<topology_id>/net.net.xml  the network
//   topologies/<topology_id>/topology.json  mtc.v1.TopologyBuild
//   topologies/<topology_id>/build.log    tool commands, SUMO version, stderr
//   scenarios/<topology_id>-<demand>/scenario.json, routes.rou.xml
//   .catalog.lock                         flock of the one writer (CatalogLock)
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "common/status.h"
#include "mtc/v1/scenario.pb.h"
#include "scenarios/import.h"

namespace mtc::scenarios {

// One map to build.
struct TopologyInput {
  std::string id;  // topology id: the file name without extension
  MapSource source;
  mtc::v1::Split split = mtc::v1::SPLIT_UNSPECIFIED;  // as given (manifest); may be empty
  std::string source_label;                           // upstream category label
  std::string country;
  std::optional<mtc::v1::Bounds> geo_bounds;
  std::string expected_sha256;  // manifest checksum; empty = not checked
};

struct BuildOptions {
  std::string out_dir;
  std::vector<uint32_t> demands = {400, 1000, 3000, 5000};
  int jobs = 0;        // parallel topologies; 0 = number of cores
  bool force = false;  // rebuild even when unchanged
  // "manifest": each input's own split, the rest by "hash"; "hash": a
  // deterministic split stratified by computed category (stable across
  // rebuilds: ranks by sha256 of the topology id).
  std::string split_policy = "manifest";
  double test_fraction = 0.16;
  double tool_timeout_s = 300;
  bool progress = false;  // progress bar on stderr
};

struct Rejection {
  std::string topology_id, file, reason;
  bool previous_kept = false;  // a complete earlier build stays in the catalog
};

struct BuildSummary {
  size_t topologies = 0;  // inputs considered
  size_t built = 0, reused = 0;
  std::vector<Rejection> rejections;
  size_t scenarios = 0, train_scenarios = 0, test_scenarios = 0;
  // Scenarios of other topologies already in the catalog, kept (merge).
  size_t kept_from_catalog = 0;
  double wall_s = 0;
  std::string catalog_path;  // empty when no catalog was written (nothing built)
};

// Builds `inputs` into options.out_dir and writes its catalog.json with the
// scenarios of every input that succeeded, merged into the entries already
// there (other topologies are kept; a topology built again replaces its
// entries), holding the directory's CatalogLock throughout (none when nothing was built and
// there was no catalog; an out_dir it created stays only if used). A failing
// input is rejected (in the summary, nothing left behind; a complete earlier
// build of it in out_dir stays, in the catalog too); a non-OK status only when
// nothing can be built (tools missing, out_dir not writable, duplicate ids).
// Blocking.
StatusOr<BuildSummary> BuildTopologies(const std::vector<TopologyInput>& inputs,
                                       const BuildOptions& options);

struct BenchmarkOptions {
  BuildOptions build;
  std::string manifest_path;  // empty: every *.osm / *.net.xml in osm_dir
  std::string osm_dir;
  std::string only_regex;  // keep topology ids matching (std::regex_search)
  size_t limit = 0;        // first N (by id) after --only; 0 = all
};

// The inputs a manifest (or a directory) describes, filtered by only/limit.
StatusOr<std::vector<TopologyInput>> BenchmarkInputs(const BenchmarkOptions& options);

// BenchmarkInputs + BuildTopologies.
StatusOr<BuildSummary> BuildBenchmark(const BenchmarkOptions& options);

// Deterministic seed of a scenario's demand: from sha256 of its id.
uint64_t ScenarioSeed(const std::string& scenario_id);

// Human-readable summary (several lines) of a build.
std::string FormatSummary(const BuildSummary& summary);

}  // namespace mtc::scenarios
