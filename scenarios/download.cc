#include "scenarios/download.h"

#include <curl/curl.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "common/sha256.h"

namespace mtc::scenarios {

namespace fs = std::filesystem;

namespace {

// One libcurl transfer of `url` into `path`, following redirects (at most
// 5), within `timeout_s`, resuming a partial file that is already there
// (HTTP range request; a server that ignores it sends the whole body and the
// file is rewritten). Non-2xx is NotFound for 404/410, Unavailable else.
Status CurlGet(const std::string& url, const std::string& path, double timeout_s,
               bool progress) {
  std::error_code ec;
  const auto have = fs::exists(path, ec) ? fs::file_size(path, ec) : 0;
  std::FILE* out = std::fopen(path.c_str(), have > 0 ? "ab" : "wb");
  if (out == nullptr) return Unavailable("cannot write " + path + ": " + std::strerror(errno));
  CURL* curl = curl_easy_init();
  if (curl == nullptr) {
    std::fclose(out);
    return Internal("curl_easy_init failed");
  }
  char error[CURL_ERROR_SIZE] = {0};
  curl_easy_setopt(curl, CURLOPT_URL, url.c_str());
  curl_easy_setopt(curl, CURLOPT_FOLLOWLOCATION, 1L);
  curl_easy_setopt(curl, CURLOPT_MAXREDIRS, 5L);
  curl_easy_setopt(curl, CURLOPT_TIMEOUT_MS, static_cast<long>(timeout_s * 1000));
  curl_easy_setopt(curl, CURLOPT_CONNECTTIMEOUT_MS, 30000L);
  curl_easy_setopt(curl, CURLOPT_USERAGENT, "mtc-scenarios");
  curl_easy_setopt(curl, CURLOPT_ERRORBUFFER, error);
  curl_easy_setopt(curl, CURLOPT_WRITEDATA, out);
  curl_easy_setopt(curl, CURLOPT_NOSIGNAL, 1L);
  curl_easy_setopt(curl, CURLOPT_NOPROGRESS, progress ? 0L : 1L);
  if (have > 0) curl_easy_setopt(curl, CURLOPT_RESUME_FROM_LARGE, static_cast<curl_off_t>(have));
  const CURLcode rc = curl_easy_perform(curl);
  long code = 0;
  curl_easy_getinfo(curl, CURLINFO_RESPONSE_CODE, &code);
  curl_easy_cleanup(curl);
  const bool write_failed = std::fclose(out) != 0;
  if (rc == CURLE_RANGE_ERROR || (have > 0 && code == 200)) {
    // The server sent the whole file (or refused the range): start over.
    fs::remove(path, ec);
    return have > 0 ? CurlGet(url, path, timeout_s, progress) : Unavailable(url + ": " + error);
  }
  if (rc == CURLE_WRITE_ERROR || write_failed) {
    return Unavailable("cannot write " + path + " (" + std::strerror(errno) + ")");
  }
  if (rc != CURLE_OK) {
    return Unavailable(url + ": " + (error[0] ? std::string(error) : curl_easy_strerror(rc)));
  }
  if (code == 404 || code == 410) return NotFound(url + ": HTTP " + std::to_string(code));
  if (code < 200 || code >= 300) return Unavailable(url + ": HTTP " + std::to_string(code));
  return Status::Ok();
}

}  // namespace

StatusOr<DownloadSummary> DownloadMaps(const std::vector<ManifestRow>& rows,
                                       const DownloadOptions& options) {
  if (options.out_dir.empty()) return InvalidArgument("--out: no output directory");
  std::error_code ec;
  fs::create_directories(options.out_dir, ec);
  if (ec) return Unavailable("cannot create " + options.out_dir + ": " + ec.message());
  static const CURLcode global = curl_global_init(CURL_GLOBAL_DEFAULT);
  if (global != CURLE_OK) return Internal(std::string("curl_global_init: ") + curl_easy_strerror(global));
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
    // A transfer cut short leaves <file>.part, resumed by the next try (or
    // the next run); only a verified file takes the map's name.
    fs::path partial = target.string() + ".part";
    Status last = Status::Ok();
    for (int attempt = 0; attempt <= options.retries; ++attempt) {
      last = CurlGet(url, partial.string(), options.timeout_s, options.progress);
      if (last.ok() || last.code() == StatusCode::kNotFound) break;  // a 404 stays a 404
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
    // A failed checksum or a 404 leaves nothing; an interrupted transfer
    // keeps its .part for resuming.
    if (last.ok() || last.code() != StatusCode::kUnavailable ||
        last.message().rfind("cannot write", 0) == 0) {
      fs::remove(partial, ec);
    }
    if (last.ok()) {
      ++summary.downloaded;
    } else {
      summary.failures.push_back(row.file + ": " + last.message());
    }
  }
  return summary;
}

}  // namespace mtc::scenarios
