// The benchmark manifest (`MANIFEST.csv`): one row per map with its split,
// upstream label, country, bounds, size, sha256 and upstream path.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/status.h"
#include "mtc/v1/scenario.pb.h"

namespace mtc::scenarios {

struct ManifestRow {
  std::string file;  // name under the osm directory
  mtc::v1::Split split = mtc::v1::SPLIT_UNSPECIFIED;
  std::string source_category;  // intersection | roundabout | ambiguous
  std::string country;
  mtc::v1::Bounds bounds;  // geographic part only
  uint64_t bytes = 0;
  std::string sha256;
  std::string upstream_path;
  int line = 0;  // 1-based line in the manifest
};

// The columns, in the order the benchmark's manifest has them. Every one is
// required; any other column is an error (a typo must not go unnoticed).
const std::vector<std::string>& ManifestColumns();

// Parses CSV text (no quoting: the fields never contain commas). Errors name
// `path`, the line and the column: unknown or missing column, wrong field
// count, bad split/category/number/sha256, duplicate file.
StatusOr<std::vector<ManifestRow>> ParseManifest(const std::string& text, const std::string& path);

// ReadFile + ParseManifest.
StatusOr<std::vector<ManifestRow>> ReadManifest(const std::string& path);

// "train" / "test" / "" and back (unknown text -> UNSPECIFIED).
std::string SplitName(mtc::v1::Split split);
mtc::v1::Split ParseSplit(const std::string& name);

}  // namespace mtc::scenarios
