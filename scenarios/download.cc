#include "scenarios/download.h"

#include <netdb.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cctype>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "scenarios/sha256.h"
#include "scenarios/subprocess.h"

namespace mtc::scenarios {

namespace fs = std::filesystem;

namespace {

// Plain-socket HTTP/1.0 GET of an http:// URL into `path` (no TLS; https
// goes through curl). Fails on non-200 status and on a body shorter than its
// Content-Length.
Status HttpGet(const std::string& url, const std::string& path, double timeout_s) {
  const std::string prefix = "http://";
  if (url.rfind(prefix, 0) != 0) return InvalidArgument(url + ": not an http:// URL");
  std::string rest = url.substr(prefix.size());
  size_t slash = rest.find('/');
  std::string authority = rest.substr(0, slash);
  std::string target = slash == std::string::npos ? "/" : rest.substr(slash);
  std::string host = authority, port = "80";
  if (size_t colon = authority.rfind(':'); colon != std::string::npos) {
    host = authority.substr(0, colon);
    port = authority.substr(colon + 1);
  }
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* found = nullptr;
  if (int rc = getaddrinfo(host.c_str(), port.c_str(), &hints, &found); rc != 0) {
    return Unavailable(url + ": cannot resolve " + host + ": " + gai_strerror(rc));
  }
  int fd = -1;
  for (addrinfo* a = found; a != nullptr && fd < 0; a = a->ai_next) {
    fd = socket(a->ai_family, a->ai_socktype, a->ai_protocol);
    if (fd >= 0 && connect(fd, a->ai_addr, a->ai_addrlen) != 0) {
      close(fd);
      fd = -1;
    }
  }
  freeaddrinfo(found);
  if (fd < 0)
    return Unavailable(url + ": cannot connect to " + authority + ": " + std::strerror(errno));
  std::string request = "GET " + target + " HTTP/1.0\r\nHost: " + authority +
                        "\r\nUser-Agent: mtc-scenarios\r\nConnection: close\r\n\r\n";
  if (send(fd, request.data(), request.size(), MSG_NOSIGNAL) !=
      static_cast<ssize_t>(request.size())) {
    close(fd);
    return Unavailable(url + ": send failed: " + std::strerror(errno));
  }
  std::string response;
  auto deadline = std::chrono::steady_clock::now() +
                  std::chrono::milliseconds(static_cast<int64_t>(timeout_s * 1000));
  char buf[1 << 16];
  for (;;) {
    auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
                    deadline - std::chrono::steady_clock::now())
                    .count();
    if (left <= 0) {
      close(fd);
      return Unavailable(url + ": timed out after " + std::to_string(static_cast<int>(timeout_s)) +
                         " s");
    }
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, static_cast<int>(left)) <= 0) continue;
    ssize_t n = recv(fd, buf, sizeof(buf), 0);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      close(fd);
      return Unavailable(url + ": receive failed: " + std::strerror(errno));
    }
    if (n == 0) break;
    response.append(buf, static_cast<size_t>(n));
  }
  close(fd);
  size_t header_end = response.find("\r\n\r\n");
  if (header_end == std::string::npos) return DataLoss(url + ": malformed HTTP response");
  std::string header = response.substr(0, header_end);
  std::string status_line = header.substr(0, header.find("\r\n"));
  if (status_line.find(" 200") == std::string::npos) return NotFound(url + ": HTTP " + status_line);
  std::string body = response.substr(header_end + 4);
  std::string lower = header;
  for (char& c : lower) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (size_t cl = lower.find("\r\ncontent-length:"); cl != std::string::npos) {
    unsigned long long expected = std::strtoull(lower.c_str() + cl + 17, nullptr, 10);
    if (body.size() != expected) {
      return DataLoss(url + ": truncated body (" + std::to_string(body.size()) + " of " +
                      std::to_string(expected) + " bytes)");
    }
  }
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(body.data(), static_cast<std::streamsize>(body.size()));
  out.close();
  if (!out) return Unavailable("cannot write " + path);
  return Status::Ok();
}

}  // namespace

StatusOr<DownloadSummary> DownloadMaps(const std::vector<ManifestRow>& rows,
                                       const DownloadOptions& options) {
  if (options.out_dir.empty()) return InvalidArgument("--out: no output directory");
  std::error_code ec;
  fs::create_directories(options.out_dir, ec);
  if (ec) return Unavailable("cannot create " + options.out_dir + ": " + ec.message());
  std::string curl = "curl";
  if (const char* c = std::getenv("MTC_CURL")) curl = c;
  std::string base = options.base_url;
  const bool plain_http = base.rfind("http://", 0) == 0;
  if (!plain_http) {
    auto probe = RunProcess({curl, "--version"});
    if (!probe.ok() || probe->exit_code != 0) {
      return FailedPrecondition("curl not found, needed for " + base +
                                " (install curl or set MTC_CURL)");
    }
  }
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
      if (plain_http) {
        last = HttpGet(url, partial.string(), options.timeout_s);
      } else {
        auto r = RunTool(url,
                         {curl, "--fail", "--silent", "--show-error", "--location", "--max-time",
                          std::to_string(static_cast<int>(options.timeout_s)), "--output",
                          partial.string(), url},
                         popts);
        last = r.ok() ? Status::Ok() : r.status();
      }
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
