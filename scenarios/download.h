// Download of the benchmark maps from their public source: each manifest
// row's `upstream_path` under a base URL (the upstream repository at the
// commit the benchmark README names), verified against the row's sha256.
// Transfers through libcurl (http and https, redirects, proxies from the
// environment, a timeout per file, resumption of a partial `<file>.part`).
#pragma once

#include <string>
#include <vector>

#include "common/status.h"
#include "scenarios/manifest.h"

namespace mtc::scenarios {

// Upstream: github raw files of xiaochy/MixedTraffic-Benchmark at commit
// 54b0efe4feb6c1ff0e5d6975abaa97022a3765e3 (see ../shared/benchmark/README.md).
inline constexpr const char* kDefaultBaseUrl =
    "https://raw.githubusercontent.com/xiaochy/MixedTraffic-Benchmark/"
    "54b0efe4feb6c1ff0e5d6975abaa97022a3765e3";

struct DownloadOptions {
  std::string base_url = kDefaultBaseUrl;
  std::string out_dir;     // files land as <out_dir>/<row.file>
  double timeout_s = 120;  // per file
  int retries = 2;         // extra tries per file on transfer errors
  bool progress = false;   // libcurl's progress meter on stderr
};

struct DownloadSummary {
  size_t downloaded = 0, already_present = 0;
  std::vector<std::string> failures;  // "<file>: <reason>"
};

// Fetches every row not already present with the right sha256. A file is
// written to a temporary name, verified, then renamed, so a bad or partial
// download never takes a map's name. Per-file failures are collected; a
// non-OK status only when out_dir cannot be created or libcurl cannot start.
StatusOr<DownloadSummary> DownloadMaps(const std::vector<ManifestRow>& rows,
                                       const DownloadOptions& options);

}  // namespace mtc::scenarios
