#include "scenarios/download.h"

#include <unistd.h>

#include <filesystem>

#include "scenarios/sha256.h"
#include "scenarios/subprocess.h"

namespace mtc::scenarios {

namespace fs = std::filesystem;

StatusOr<DownloadSummary> DownloadMaps(const std::vector<ManifestRow>& rows,
                                       const DownloadOptions& options) {
  if (options.out_dir.empty()) return InvalidArgument("--out: no output directory");
  std::error_code ec;
  fs::create_directories(options.out_dir, ec);
  if (ec) return Unavailable("cannot create " + options.out_dir + ": " + ec.message());
  std::string curl = "curl";
  if (const char* c = std::getenv("MTC_CURL")) curl = c;
  auto probe = RunProcess({curl, "--version"});
  if (!probe.ok() || probe->exit_code != 0) return FailedPrecondition("curl not found (install curl or set MTC_CURL)");
  std::string base = options.base_url;
  while (!base.empty() && base.back() == '/') base.pop_back();

  DownloadSummary summary;
  for (const auto& row : rows) {
    fs::path target = fs::path(options.out_dir) / row.file;
    if (fs::exists(target, ec)) {
      auto have = Sha256File(target.string());
      if (have.ok() && *have == row.sha256) {
        ++summary.already_present;
        continue;
      }
    }
    if (row.upstream_path.empty()) {
      summary.failures.push_back(row.file + ": no upstream_path in the manifest");
      continue;
    }
    std::string url = base + "/" + row.upstream_path;
    fs::path partial = target.string() + ".part-" + std::to_string(getpid());
    ProcessOptions popts;
    popts.timeout_s = options.timeout_s;
    Status last = Status::Ok();
    for (int attempt = 0; attempt <= options.retries; ++attempt) {
      auto r = RunTool(url, {curl, "--fail", "--silent", "--show-error", "--location", "--max-time",
                             std::to_string(static_cast<int>(options.timeout_s)), "--output",
                             partial.string(), url},
                       popts);
      last = r.ok() ? Status::Ok() : r.status();
      if (r.ok()) break;
    }
    if (last.ok()) {
      auto got = Sha256File(partial.string());
      if (!got.ok()) {
        last = got.status();
      } else if (*got != row.sha256) {
        last = DataLoss(url + ": sha256 " + *got + " does not match the manifest's " + row.sha256);
      } else {
        fs::rename(partial, target, ec);
        if (ec) last = Unavailable("cannot rename into " + target.string() + ": " + ec.message());
      }
    }
    fs::remove(partial, ec);
    if (last.ok()) {
      ++summary.downloaded;
    } else {
      summary.failures.push_back(row.file + ": " + last.message());
    }
  }
  return summary;
}

}  // namespace mtc::scenarios
