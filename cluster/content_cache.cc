#include "cluster/content_cache.h"

#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <random>
#include <vector>

#include "common/file_util.h"
#include "common/proto_json.h"
#include "common/sha256.h"

namespace mtc::cluster {
namespace fs = std::filesystem;

namespace {

constexpr const char* kPinFile = ".pin";

bool IsHex64(const std::string& s) {
  if (s.size() != 64) return false;
  return std::all_of(s.begin(), s.end(),
                     [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

std::string Errno(const std::string& what) { return what + ": " + std::strerror(errno); }

// flock with EINTR retried.
int Flock(int fd, int op) {
  int rc;
  do rc = ::flock(fd, op);
  while (rc != 0 && errno == EINTR);
  return rc;
}

// A write that failed for want of space or permission names the cache, so
// that the member's report says what to fix.
Status WriteError(const std::string& cache, const std::string& what, int err) {
  return Unavailable("content cache " + cache + ": " + what + ": " + std::strerror(err) +
                     (err == ENOSPC || err == EDQUOT ? " (the cache's disk is full)"
                      : err == EROFS || err == EACCES || err == EPERM
                          ? " (the cache directory cannot be written)"
                          : ""));
}

Status MakeDirs(const std::string& cache, const fs::path& p) {
  std::error_code ec;
  fs::create_directories(p, ec);
  if (ec) return WriteError(cache, "cannot create " + p.string(), ec.value());
  return Status::Ok();
}

uint64_t EntryBytes(const fs::path& entry) {
  uint64_t n = 0;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(entry, ec)) {
    if (e.is_regular_file(ec)) n += e.file_size(ec);
  }
  return n;
}

// Every complete entry (dir/<kind>/<key>) with its last use and size.
struct EntryInfo {
  fs::path path;
  fs::file_time_type used;
  uint64_t bytes;
};
std::vector<EntryInfo> Entries(const std::string& dir) {
  std::vector<EntryInfo> out;
  std::error_code ec;
  for (const auto& kind : fs::directory_iterator(dir, ec)) {
    const std::string name = kind.path().filename().string();
    if (name.empty() || name[0] == '.' || !kind.is_directory(ec)) continue;
    for (const auto& e : fs::directory_iterator(kind.path(), ec)) {
      if (!e.is_directory(ec)) continue;
      auto used = fs::last_write_time(e.path() / kPinFile, ec);
      if (ec) used = fs::file_time_type::min();
      out.push_back({e.path(), used, EntryBytes(e.path())});
    }
  }
  return out;
}

std::string RandomSuffix() {
  std::random_device rd;
  char buf[17];
  std::snprintf(buf, sizeof(buf), "%08x%08x", rd(), rd());
  return buf;
}

}  // namespace

std::string DefaultMemberHome() {
  auto env = [](const char* name) -> std::string {
    const char* v = std::getenv(name);
    return v ? v : "";
  };
  if (!env("MTC_MEMBER_HOME").empty()) return env("MTC_MEMBER_HOME");
  if (!env("XDG_CACHE_HOME").empty()) return env("XDG_CACHE_HOME") + "/mtc";
  if (!env("HOME").empty()) return env("HOME") + "/.cache/mtc";
  return "/tmp/mtc-member-" + std::to_string(::getuid());
}

Status ValidateContentRef(const mtc::v1::ContentRef& ref) {
  if (ref.kind().empty() || ref.kind().size() > 32 ||
      !std::all_of(ref.kind().begin(), ref.kind().end(),
                   [](char c) { return c >= 'a' && c <= 'z'; })) {
    return InvalidArgument("ContentRef.kind '" + ref.kind() + "' is not a lower-case word");
  }
  if (ref.id().empty() || ref.id().size() > 512) {
    return InvalidArgument("ContentRef.id of a " + ref.kind() + " is empty or too long");
  }
  if (ref.files().empty()) {
    return InvalidArgument("ContentRef " + ref.kind() + " '" + ref.id() + "' names no files");
  }
  for (const auto& f : ref.files()) {
    const std::string& n = f.name();
    if (n.empty() || n.size() > 255 || n == "." || n == ".." || n[0] == '.' ||
        n.find('/') != std::string::npos || n.find('\0') != std::string::npos ||
        n == "scenario.json") {
      return InvalidArgument("ContentRef " + ref.kind() + " '" + ref.id() + "': file name '" + n +
                             "' is not a plain file name");
    }
    if (!IsHex64(f.sha256())) {
      return InvalidArgument("ContentRef " + ref.kind() + " '" + ref.id() + "': file " + n +
                             " has no sha256 (64 lower-case hex digits)");
    }
  }
  if (ref.kind() == "scenario" && ref.files_size() != 2) {
    return InvalidArgument("ContentRef scenario '" + ref.id() +
                           "' must name two files (network, routes), names " +
                           std::to_string(ref.files_size()));
  }
  return Status::Ok();
}

ContentCache::Pin::Pin(Pin&& other) noexcept : dir_(std::move(other.dir_)), fd_(other.fd_) {
  other.fd_ = -1;
}
ContentCache::Pin& ContentCache::Pin::operator=(Pin&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) ::close(fd_);
    dir_ = std::move(other.dir_);
    fd_ = other.fd_;
    other.fd_ = -1;
  }
  return *this;
}
ContentCache::Pin::~Pin() {
  if (fd_ >= 0) ::close(fd_);  // releases the shared lock
}

ContentCache::ContentCache(std::string dir, uint64_t max_bytes)
    : dir_(std::move(dir)), max_bytes_(max_bytes) {}

std::string ContentCache::Key(const mtc::v1::ContentRef& ref) {
  std::string material = ref.kind() + "\n" + ref.id() + "\n";
  for (const auto& f : ref.files()) {
    material += f.name() + " " + f.sha256() + " " + std::to_string(f.size()) + "\n";
  }
  if (ref.has_scenario()) material += ToJson(ref.scenario(), JsonStyle{false, true, false});
  return Sha256Hex(material).substr(0, 40);
}

uint64_t ContentCache::SizeBytes() const {
  uint64_t n = 0;
  for (const auto& e : Entries(dir_)) n += e.bytes;
  return n;
}

CacheStats ContentCache::stats() const {
  std::lock_guard<std::mutex> lock(mu_);
  return stats_;
}

// Pins a complete entry: LOCK_SH on its .pin, then checks the entry was not
// evicted meanwhile (the evictor renames it away while holding LOCK_EX).
StatusOr<ContentCache::Pin> ContentCache::TryPin(const std::string& entry) {
  const std::string pin_path = entry + "/" + kPinFile;
  int fd = ::open(pin_path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return NotFound(pin_path);
  if (Flock(fd, LOCK_SH) != 0) {
    ::close(fd);
    return NotFound(Errno("flock " + pin_path));
  }
  struct stat held {}, now {};
  if (::fstat(fd, &held) != 0 || ::stat(pin_path.c_str(), &now) != 0 || held.st_ino != now.st_ino ||
      held.st_dev != now.st_dev) {
    ::close(fd);
    return NotFound(pin_path + " was evicted");
  }
  (void)::futimens(fd, nullptr);  // last use, for the LRU order
  Pin pin;
  pin.dir_ = entry;
  pin.fd_ = fd;
  return pin;
}

void ContentCache::Evict(uint64_t incoming) {
  // Leftovers first: trash of an eviction that was interrupted, and
  // transfers abandoned more than a day ago (their key lock free).
  std::error_code ec;
  const auto day_ago = fs::file_time_type::clock::now() - std::chrono::hours(24);
  for (const auto& e : fs::directory_iterator(fs::path(dir_) / ".staging", ec)) {
    const std::string name = e.path().filename().string();
    if (name.rfind("evicted-", 0) == 0) {
      fs::remove_all(e.path(), ec);
      continue;
    }
    if (fs::last_write_time(e.path(), ec) > day_ago || ec) continue;
    const std::string lock_path = (fs::path(dir_) / ".locks" / (name + ".lock")).string();
    int fd = ::open(lock_path.c_str(), O_RDWR | O_CLOEXEC);
    if (fd < 0) continue;
    if (Flock(fd, LOCK_EX | LOCK_NB) == 0) fs::remove_all(e.path(), ec);
    ::close(fd);
  }
  if (max_bytes_ == 0) return;
  auto entries = Entries(dir_);
  uint64_t total = incoming;
  for (const auto& e : entries) total += e.bytes;
  if (total <= max_bytes_) return;
  std::sort(entries.begin(), entries.end(),
            [](const EntryInfo& a, const EntryInfo& b) { return a.used < b.used; });
  for (const auto& e : entries) {
    if (total <= max_bytes_) break;
    const std::string pin_path = (e.path / kPinFile).string();
    int fd = ::open(pin_path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) continue;
    if (Flock(fd, LOCK_EX | LOCK_NB) != 0) {  // in use somewhere
      ::close(fd);
      continue;
    }
    ec.clear();
    const fs::path trash = fs::path(dir_) / ".staging" / ("evicted-" + RandomSuffix());
    fs::rename(e.path, trash, ec);
    ::close(fd);
    if (ec) continue;
    fs::remove_all(trash, ec);
    total -= std::min(total, e.bytes);
    std::lock_guard<std::mutex> lock(mu_);
    ++stats_.evictions;
  }
  if (total > max_bytes_) {
    spdlog::warn("content cache {}: {} MB in use by pinned entries exceed the cap of {} MB",
                 dir_, total >> 20, max_bytes_ >> 20);
  }
}

Status ContentCache::FetchFile(const mtc::v1::ContentRef& ref, const mtc::v1::ContentFile& file,
                               const std::string& staging, const ChunkFetcher& fetch) {
  const fs::path target = fs::path(staging) / file.name();
  std::error_code ec;
  if (fs::is_regular_file(target, ec)) return Status::Ok();  // verified earlier
  const std::string what = ref.kind() + " " + ref.id() + " file " + file.name();
  const std::string part = target.string() + ".part";
  // The server's own path, when this member can read it (a shared volume):
  // linked (or copied) as the partial file, then what was linked is hashed,
  // so a file replaced on the server meanwhile is never kept unverified.
  if (!file.server_path().empty() && ::access(file.server_path().c_str(), R_OK) == 0 &&
      fs::file_size(file.server_path(), ec) == file.size() && !ec) {
    fs::remove(part, ec);
    ec.clear();
    fs::create_hard_link(file.server_path(), part, ec);
    if (ec) {
      ec.clear();
      fs::copy_file(file.server_path(), part, fs::copy_options::overwrite_existing, ec);
    }
    auto sha = ec ? StatusOr<std::string>(DataLoss("copy failed")) : Sha256File(part);
    if (sha.ok() && *sha == file.sha256() && fs::file_size(part, ec) == file.size() && !ec) {
      fs::rename(part, target, ec);
      if (ec) return WriteError(dir_, "cannot rename " + part, ec.value());
      std::lock_guard<std::mutex> lock(mu_);
      ++stats_.files_linked;
      return Status::Ok();
    }
    fs::remove(part, ec);  // not the assigned file: fetched instead
    ec.clear();
  }
  uint64_t have = 0;
  if (fs::is_regular_file(part, ec)) have = fs::file_size(part, ec);
  if (ec || have > file.size()) have = 0;
  int fd = ::open(part.c_str(), O_WRONLY | O_CREAT | O_CLOEXEC | (have == 0 ? O_TRUNC : O_APPEND),
                  0644);
  if (fd < 0) return WriteError(dir_, "cannot write " + part, errno);
  auto fail = [&](Status st, bool drop) {
    ::close(fd);
    if (drop) fs::remove(part, ec);
    return st;
  };
  while (have < file.size()) {
    const uint32_t want =
        static_cast<uint32_t>(std::min<uint64_t>(kChunkBytes, file.size() - have));
    auto chunk = fetch(ref, file, have, want);
    if (!chunk.ok()) return fail(chunk.status(), false);  // resumable later
    const auto& c = *chunk;
    if (c.sha256() != file.sha256() || c.total_size() != file.size()) {
      return fail(DataLoss(what + ": the server now has a different file (sha256 " +
                           c.sha256().substr(0, 12) + ", " + std::to_string(c.total_size()) +
                           " bytes; assigned " + file.sha256().substr(0, 12) + ", " +
                           std::to_string(file.size()) + " bytes)"),
                  true);
    }
    if (c.offset() != have) {
      return fail(DataLoss(what + ": chunk at offset " + std::to_string(c.offset()) +
                           ", asked for " + std::to_string(have)),
                  true);
    }
    if (c.data().empty()) {
      return fail(DataLoss(what + ": truncated: no bytes at offset " + std::to_string(have) +
                           " of " + std::to_string(file.size())),
                  true);
    }
    if (c.data().size() > want) {
      return fail(DataLoss(what + ": chunk of " + std::to_string(c.data().size()) +
                           " bytes, asked for at most " + std::to_string(want)),
                  true);
    }
    if (int err = WriteAll(fd, c.data().data(), c.data().size()); err != 0) {
      return fail(WriteError(dir_, "cannot write " + part, err), false);
    }
    have += c.data().size();
    std::lock_guard<std::mutex> lock(mu_);
    stats_.bytes_fetched += c.data().size();
    ++stats_.chunks_fetched;
  }
  if (::fsync(fd) != 0 || ::close(fd) != 0) {
    const int err = errno;
    fs::remove(part, ec);
    return WriteError(dir_, "cannot write " + part, err);
  }
  auto sha = Sha256File(part);
  if (!sha.ok()) return sha.status();
  if (*sha != file.sha256()) {
    fs::remove(part, ec);
    return DataLoss(what + ": sha256 mismatch: got " + *sha + ", want " + file.sha256() +
                    " (corrupted in transfer; dropped)");
  }
  fs::rename(part, target, ec);
  if (ec) return WriteError(dir_, "cannot rename " + part, ec.value());
  return Status::Ok();
}

// The entry's files have the sizes of the ref (a hit checks no hash: this
// catches a file lost or cut short on the member's disk).
static bool Complete(const std::string& entry, const mtc::v1::ContentRef& ref) {
  std::error_code ec;
  for (const auto& f : ref.files()) {
    if (fs::file_size(fs::path(entry) / f.name(), ec) != f.size() || ec) return false;
  }
  return true;
}

StatusOr<ContentCache::Pin> ContentCache::Ensure(const mtc::v1::ContentRef& ref,
                                                 const ChunkFetcher& fetch) {
  MTC_RETURN_IF_ERROR(ValidateContentRef(ref));
  const std::string key = Key(ref);
  const std::string entry = (fs::path(dir_) / ref.kind() / key).string();
  if (auto pin = TryPin(entry); pin.ok() && Complete(entry, ref)) {
    std::lock_guard<std::mutex> lock(mu_);
    ++stats_.hits;
    return pin;
  }
  MTC_RETURN_IF_ERROR(MakeDirs(dir_, fs::path(dir_) / ".locks"));
  MTC_RETURN_IF_ERROR(MakeDirs(dir_, fs::path(dir_) / ref.kind()));
  // One transfer per key across processes; the loser finds the entry made.
  const std::string lock_path = (fs::path(dir_) / ".locks" / (key + ".lock")).string();
  int lock_fd = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (lock_fd < 0) return WriteError(dir_, "cannot create " + lock_path, errno);
  struct Unlock {
    int fd;
    ~Unlock() { ::close(fd); }
  } unlock{lock_fd};
  if (Flock(lock_fd, LOCK_EX) != 0) return WriteError(dir_, "cannot lock " + lock_path, errno);
  std::error_code ec;
  if (auto pin = TryPin(entry); pin.ok()) {
    if (Complete(entry, ref)) {
      std::lock_guard<std::mutex> lock(mu_);
      ++stats_.hits;
      return pin;
    }
    // A damaged entry (a file missing or cut short): replaced, unless some
    // process still uses it (then it is left and this one fails).
    spdlog::warn("content cache {}: {} {} is damaged; fetching it again", dir_, ref.kind(),
                 ref.id());
  }
  if (fs::exists(entry, ec)) {
    const std::string pin_path = entry + "/" + kPinFile;
    int fd = ::open(pin_path.c_str(), O_RDONLY | O_CLOEXEC);
    const bool unused = fd < 0 || Flock(fd, LOCK_EX | LOCK_NB) == 0;
    if (unused) {
      const fs::path trash = fs::path(dir_) / ".staging" / ("evicted-" + RandomSuffix());
      MTC_RETURN_IF_ERROR(MakeDirs(dir_, fs::path(dir_) / ".staging"));
      fs::rename(entry, trash, ec);
      fs::remove_all(trash, ec);
    }
    if (fd >= 0) ::close(fd);
    if (!unused) return Unavailable("content cache " + dir_ + ": " + ref.kind() + " " + ref.id() +
                                  " is damaged and in use elsewhere");
  }
  uint64_t incoming = 0;
  for (const auto& f : ref.files()) incoming += f.size();
  Evict(incoming);
  const std::string staging = (fs::path(dir_) / ".staging" / key).string();
  MTC_RETURN_IF_ERROR(MakeDirs(dir_, staging));
  for (const auto& f : ref.files()) MTC_RETURN_IF_ERROR(FetchFile(ref, f, staging, fetch));
  if (ref.kind() == "scenario") {
    mtc::v1::Scenario s = ref.scenario();
    s.set_id(s.id().empty() ? ref.id() : s.id());
    s.set_net_path(ref.files(0).name());
    s.set_route_path(ref.files(1).name());
    s.clear_dir();
    if (auto st = WriteFileAtomic(staging + "/scenario.json", ToJson(s)); !st.ok()) {
      return Unavailable("content cache " + dir_ + ": " + st.message());
    }
  }
  // Pinned before it is published: no evictor can take it in between
  // (flock follows the inode through the rename).
  const std::string pin_path = staging + "/" + kPinFile;
  int pfd = ::open(pin_path.c_str(), O_RDONLY | O_CREAT | O_CLOEXEC, 0644);
  if (pfd < 0) return WriteError(dir_, "cannot create " + pin_path, errno);
  if (Flock(pfd, LOCK_SH) != 0) {
    ::close(pfd);
    return WriteError(dir_, "cannot lock " + pin_path, errno);
  }
  fs::rename(staging, entry, ec);
  if (ec) {
    ::close(pfd);
    return WriteError(dir_, "cannot publish " + entry, ec.value());
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    ++stats_.misses;
  }
  Pin pin;
  pin.dir_ = entry;
  pin.fd_ = pfd;
  return pin;
}

}  // namespace mtc::cluster
