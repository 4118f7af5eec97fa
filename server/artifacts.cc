#include "server/artifacts.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstring>

#include "common/crc32.h"
#include "common/file_util.h"
#include "common/sha256.h"
#include "server/eval_plan.h"
#include "server/members.h"

namespace mtc::server {

namespace fs = std::filesystem;

bool RegularFileIn(const fs::path& dir, const fs::path& file) {
  std::error_code ec;
  if (!fs::is_regular_file(fs::symlink_status(file, ec))) return false;
  const fs::path base = fs::canonical(dir, ec);
  if (ec) return false;
  const fs::path parent = fs::canonical(file.parent_path(), ec);
  if (ec) return false;
  const fs::path rel = parent.lexically_relative(base);
  return !rel.empty() && *rel.begin() != "..";
}

namespace {

// What a policy file records of its training; empty fields for older files
// or an unreadable one (the worker reports those). Only a regular file of a
// policy's size is read.
mtc::v1::PolicyWeights PolicyRecord(const std::string& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec) || fs::file_size(path, ec) > kMaxPolicyFileBytes || ec) {
    return mtc::v1::PolicyWeights();
  }
  auto data = ReadFile(path);
  mtc::v1::PolicyWeights w;
  if (!data.ok() || !w.ParseFromString(*data)) return mtc::v1::PolicyWeights();
  mtc::v1::PolicyWeights record;
  record.set_rules(w.rules());
  record.set_observation(w.observation());
  record.set_obs_dim(w.obs_dim());
  return record;
}

// ckpt-<digits>.pb, policy-<digits>.pb.
bool Numbered(const std::string& f, const char* prefix) {
  const size_t n = std::strlen(prefix);
  if (f.size() <= n + 3 || f.compare(0, n, prefix) != 0 || f.compare(f.size() - 3, 3, ".pb") != 0)
    return false;
  for (size_t i = n; i + 3 < f.size(); ++i) {
    if (!std::isdigit(static_cast<unsigned char>(f[i]))) return false;
  }
  return true;
}

}  // namespace

Artifacts::Artifacts(std::string home, std::vector<std::string> policy_dirs)
    : home_(std::move(home)), policy_dirs_(std::move(policy_dirs)) {
  if (policy_dirs_.empty()) policy_dirs_.push_back((fs::path(home_) / "policies").string());
}

std::string Artifacts::Dir(const std::string& job_id) const {
  return (fs::path(home_) / "artifacts" / job_id).string();
}

namespace {
bool RealDir(const fs::path& p);  // below
}  // namespace

const char* const Artifacts::kMetricsHeader =
    "kind,unix_ms,wall_s,updates,env_steps,updates_per_s,critic_loss,actor_loss,alpha,mean_q,"
    "policy_lag,replay_size,dropped,worker,scenario_id,category,demand_veh_h,penetration,steps,"
    "return_per_step,return,throughput_e3,avg_wait_s,collisions,collisions_per_1000,arrivals,"
    "method,rv_collisions_per_1000";

Status Artifacts::AppendMetrics(const std::string& job_id, const std::string& row) const {
  const fs::path dir = Dir(job_id);
  std::error_code ec;
  fs::create_directories(dir, ec);
  // As Receive: the artifacts and the job's directory are real directories
  // (a learner on this host can write there), metrics.csv a plain file with
  // one link, opened without blocking (a FIFO planted there must not hang
  // the server's loop).
  const std::string path = (dir / "metrics.csv").string();
  if (!RealDir(fs::path(home_) / "artifacts") || !RealDir(dir)) {
    return Unavailable(path + ": its directory is not a plain directory of the server's");
  }
  const int fd = ::open(path.c_str(),
                        O_WRONLY | O_APPEND | O_CREAT | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC, 0644);
  if (fd < 0) return Unavailable(path + ": " + std::strerror(errno));
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode) || st.st_nlink != 1) {
    ::close(fd);
    return Unavailable(path + ": not a plain file with one link");
  }
  std::string text;
  if (st.st_size == 0) text = std::string(kMetricsHeader) + "\n";
  text += row + "\n";
  const int rc = WriteAll(fd, text.data(), text.size());
  const int err = errno;
  ::close(fd);
  if (rc != 0) return Unavailable(path + ": " + std::strerror(err));
  return Status::Ok();
}

std::vector<std::string> Artifacts::Known(const std::string& job_id) const {
  std::vector<std::string> out;
  for (const char* name : {"policy", "best", "checkpoint", "report", "metrics"}) {
    if (Path(job_id, name)) out.push_back(name);
  }
  return out;
}

std::optional<std::string> Artifacts::Path(const std::string& job_id,
                                           const std::string& name) const {
  const fs::path own = Dir(job_id);
  if (name == "metrics") {
    const fs::path m = own / "metrics.csv";
    if (RegularFileIn(own, m)) return m.string();
    return std::nullopt;
  }
  auto path = store_ ? store_->GetArtifact(job_id, name) : std::nullopt;
  if (path && RegularFileIn(own, *path)) return path;
  if (name != "checkpoint") return std::nullopt;
  // The learner keeps its newest few checkpoints and deletes older ones, so
  // the one it last reported may be gone: the newest one on disk replaces it
  // (names sort by update count).
  std::string newest;
  std::error_code ec;
  const fs::path dir = path ? fs::path(*path).parent_path() : own / "checkpoints";
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string f = e.path().filename().string();
    if (Numbered(f, "ckpt-") && e.path().string() > newest && RegularFileIn(own, e.path())) {
      newest = e.path().string();
    }
  }
  if (newest.empty()) return std::nullopt;
  return newest;
}

StatusOr<std::string> Artifacts::LearnerReported(const std::string& job_id,
                                                 const std::string& field,
                                                 const std::string& reported) const {
  const fs::path dir = Dir(job_id);
  const fs::path name = fs::path(reported).filename();
  const std::string f = name.string();
  fs::path want;
  if (field == "checkpoint_path" && Numbered(f, "ckpt-")) want = dir / "checkpoints" / name;
  if (field == "snapshot_path" && Numbered(f, "policy-")) want = dir / "snapshots" / name;
  if (field == "policy_path" && f == "policy.pb") want = dir / "policy.pb";
  const fs::path as_given = fs::path(reported).is_relative() ? dir / reported : fs::path(reported);
  if (want.empty() || as_given.lexically_normal() != want.lexically_normal()) {
    return InvalidArgument("LearnerProgress." + field + " '" + Printable(reported) +
                           "' is not where the server keeps that artifact of " + job_id + " (" +
                           (want.empty() ? (dir / "...").string() : want.string()) + ")");
  }
  if (!RegularFileIn(dir, want)) {
    return InvalidArgument("LearnerProgress." + field + ": " + want.string() +
                           " is not a regular file in the job's artifact directory");
  }
  return want.string();
}

StatusOr<std::string> Artifacts::UploadPath(const std::string& job_id,
                                            const std::string& name) const {
  const fs::path dir = Dir(job_id);
  const fs::path p(name);
  const std::string f = p.filename().string();
  const std::string parent = p.parent_path().string();
  fs::path want;
  if (parent == "checkpoints" && Numbered(f, "ckpt-")) want = dir / "checkpoints" / f;
  if (parent == "snapshots" && Numbered(f, "policy-")) want = dir / "snapshots" / f;
  if (parent.empty() && f == "policy.pb") want = dir / "policy.pb";
  if (want.empty()) {
    return InvalidArgument("UploadArtifact.name '" + Printable(name) +
                           "' is not an artifact a learner uploads (checkpoints/ckpt-<updates>.pb, "
                           "snapshots/policy-<updates>.pb, policy.pb)");
  }
  return want.string();
}

namespace {
// A directory that is a directory, not a symlink to one.
bool RealDir(const fs::path& p) {
  std::error_code ec;
  return fs::symlink_status(p, ec).type() == fs::file_type::directory;
}
// Bytes of the regular files under dir (symlinks not followed).
uint64_t BytesUnder(const fs::path& dir) {
  uint64_t n = 0;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (it->symlink_status(ec).type() == fs::file_type::regular) n += it->file_size(ec);
  }
  return n;
}
}  // namespace

namespace {

// The chunk's own numbers: within the limits, inside its announced size,
// with a hash.
Status CheckChunk(const mtc::v1::UploadArtifact& u, uint64_t limit, const std::string& what) {
  if (u.total_size() > limit) {
    return InvalidArgument(what + ": " + std::to_string(u.total_size()) +
                           " bytes exceed the limit of " + std::to_string(limit));
  }
  if (u.data().size() > kMaxUploadChunkBytes) {
    return InvalidArgument(what + ": a chunk of " + std::to_string(u.data().size()) +
                           " bytes; at most " + std::to_string(kMaxUploadChunkBytes));
  }
  if (u.offset() > u.total_size() || u.data().size() > u.total_size() - u.offset()) {
    return InvalidArgument(what + ": chunk at " + std::to_string(u.offset()) + " of " +
                           std::to_string(u.data().size()) + " bytes runs past total_size " +
                           std::to_string(u.total_size()));
  }
  if (u.sha256().size() != 64) return InvalidArgument(what + ": sha256 is not 64 hex digits");
  return Status::Ok();
}

// The server's directories, made by the server; a symlink put in their
// place (a learner on this host can write here) is refused, not followed.
// Each level checked before the next is made inside it.
Status OwnDirs(const fs::path& artifacts, const fs::path& job_dir, const fs::path& parent,
               const std::string& what) {
  std::error_code ec;
  auto not_ours = [&](const fs::path& d) {
    return InvalidArgument(what + ": " + d.string() +
                           " is not the server's own directory (a symlink on the way)");
  };
  fs::create_directories(job_dir, ec);
  if (ec) return Unavailable(what + ": cannot create " + job_dir.string() + ": " + ec.message());
  if (!RealDir(artifacts)) return not_ours(artifacts);
  if (!RealDir(job_dir)) return not_ours(job_dir);
  if (parent != job_dir) {
    fs::create_directory(parent, ec);
    if (ec) return Unavailable(what + ": cannot create " + parent.string() + ": " + ec.message());
    if (!RealDir(parent)) return not_ours(parent);
  }
  return Status::Ok();
}

// As a learner does in its own directory: the newest kKeepCheckpoints,
// never the one just kept.
void PruneCheckpoints(const fs::path& parent, const std::string& kept) {
  std::error_code ec;
  std::vector<std::string> others;
  for (const auto& e : fs::directory_iterator(parent, ec)) {
    const std::string f = e.path().filename().string();
    if (Numbered(f, "ckpt-") && e.symlink_status(ec).type() == fs::file_type::regular &&
        e.path() != fs::path(kept)) {
      others.push_back(e.path().string());
    }
  }
  std::sort(others.begin(), others.end());  // zero-padded update counts
  for (size_t i = 0; i + kKeepCheckpoints < others.size() + 1; ++i) fs::remove(others[i], ec);
}

}  // namespace

StatusOr<mtc::v1::UploadReply> Artifacts::Receive(const std::string& job_id,
                                                  const mtc::v1::UploadArtifact& u,
                                                  std::string* kept_sha256) const {
  auto path = UploadPath(job_id, u.name());
  if (!path.ok()) return path.status();
  const bool checkpoint = u.name().rfind("checkpoints/", 0) == 0;
  const std::string what = "upload of " + u.name() + " (" + job_id + ")";
  MTC_RETURN_IF_ERROR(
      CheckChunk(u, checkpoint ? kMaxCheckpointBytes : kMaxPolicyFileBytes, what));
  const fs::path job_dir = Dir(job_id);
  const fs::path parent = fs::path(*path).parent_path();
  MTC_RETURN_IF_ERROR(OwnDirs(fs::path(home_) / "artifacts", job_dir, parent, what));
  const std::string part = *path + ".part";
  struct stat st {};
  PartFile held;
  held.exists = ::lstat(part.c_str(), &st) == 0;
  if (held.exists && (!S_ISREG(st.st_mode) || st.st_nlink != 1)) {
    return InvalidArgument(what + ": " + part + " is not a plain regular file");
  }
  held.size = held.exists ? static_cast<uint64_t>(st.st_size) : 0;
  held.dev = static_cast<uint64_t>(st.st_dev);
  held.ino = static_cast<uint64_t>(st.st_ino);
  auto transfer = uploads_.find(part);
  if (u.probe()) {
    // What the server holds of this very transfer (same size and hash);
    // a partial file the server cannot vouch for counts as none.
    mtc::v1::UploadReply reply;
    if (held.exists && transfer != uploads_.end() &&
        transfer->second.total_size == u.total_size() && transfer->second.sha256 == u.sha256() &&
        held.size <= u.total_size()) {
      reply.set_received(held.size);
    }
    return reply;
  }
  if (u.offset() > 0 && transfer != uploads_.end() &&
      (transfer->second.total_size != u.total_size() || transfer->second.sha256 != u.sha256())) {
    return InvalidArgument(what + ": chunk at " + std::to_string(u.offset()) + " announces " +
                           std::to_string(u.total_size()) + " bytes and sha256 " +
                           Printable(u.sha256().substr(0, 12)) + "..., its transfer began with " +
                           std::to_string(transfer->second.total_size) + " bytes and " +
                           transfer->second.sha256.substr(0, 12) + "... (restart at offset 0)");
  }
  // The job's quota, on every chunk: what the directory holds (this
  // transfer's partial file included, dropped at offset 0) plus what this
  // transfer still announces.
  const uint64_t used = BytesUnder(job_dir) - (u.offset() == 0 ? held.size : 0);
  const uint64_t to_come = u.total_size() - u.offset();
  if (used + to_come > job_quota_bytes_) {
    return InvalidArgument(what + ": the job's artifacts would exceed their quota of " +
                           std::to_string(job_quota_bytes_) + " bytes (" + std::to_string(used) +
                           " held, " + std::to_string(to_come) + " more announced at offset " +
                           std::to_string(u.offset()) + ")");
  }
  auto fd = OpenPart(u, part, parent, held, what);
  if (!fd.ok()) return fd.status();
  return WriteChunk(u, *fd, part, *path, what, kept_sha256, checkpoint);
}

StatusOr<int> Artifacts::OpenPart(const mtc::v1::UploadArtifact& u, const std::string& part,
                                  const fs::path& parent, const PartFile& held,
                                  const std::string& what) const {
  std::error_code ec;
  int fd = -1;
  if (u.offset() == 0) {
    // A new transfer: one partial file per directory (an earlier one is
    // dropped), created afresh (O_EXCL).
    for (const auto& e : fs::directory_iterator(parent, ec)) {
      const std::string f = e.path().filename().string();
      if (f.size() > 5 && f.compare(f.size() - 5, 5, ".part") == 0) {
        fs::remove(e.path(), ec);
        uploads_.erase(e.path().string());
      }
    }
    uploads_.erase(part);
    fd = ::open(part.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC | O_NOFOLLOW, 0644);
    if (fd >= 0) {
      Transfer t;
      t.total_size = u.total_size();
      t.sha256 = u.sha256();
      uploads_[part] = std::move(t);
    }
  } else {
    if (!held.exists) {
      return InvalidArgument(what + ": no transfer of it was started (a transfer begins at offset 0)");
    }
    if (u.offset() != held.size) {
      return InvalidArgument(what + ": chunk at offset " + std::to_string(u.offset()) +
                             ", the server holds " + std::to_string(held.size) + " bytes");
    }
    fd = ::open(part.c_str(), O_WRONLY | O_APPEND | O_CLOEXEC | O_NOFOLLOW);
  }
  if (fd >= 0) {
    // What was opened is what was checked: a regular file with one link,
    // and for a transfer going on the very file lstat saw, of the size the
    // offset was checked against (nothing swapped in between).
    struct stat opened {};
    const bool same = ::fstat(fd, &opened) == 0 && S_ISREG(opened.st_mode) &&
                      opened.st_nlink == 1 &&
                      (u.offset() == 0 ? opened.st_size == 0
                                       : static_cast<uint64_t>(opened.st_dev) == held.dev &&
                                             static_cast<uint64_t>(opened.st_ino) == held.ino &&
                                             static_cast<uint64_t>(opened.st_size) == held.size);
    if (!same) {
      ::close(fd);
      uploads_.erase(part);
      return InvalidArgument(what + ": " + part +
                             " changed between its check and its opening (not the file checked)");
    }
  }
  if (fd < 0) return Unavailable(what + ": cannot write " + part + ": " + std::strerror(errno));
  return fd;
}

StatusOr<mtc::v1::UploadReply> Artifacts::WriteChunk(const mtc::v1::UploadArtifact& u, int fd,
                                                     const std::string& part,
                                                     const std::string& path,
                                                     const std::string& what,
                                                     std::string* kept_sha256,
                                                     bool checkpoint) const {
  std::error_code ec;
  if (int err = WriteAll(fd, u.data().data(), u.data().size()); err != 0) {
    ::close(fd);
    // Back to what was held: the transfer can go on from there.
    (void)::truncate(part.c_str(), static_cast<off_t>(u.offset()));
    return Unavailable(what + ": cannot write " + part + ": " + std::strerror(err));
  }
  // The hash as the bytes come (a server restarted mid-transfer hashes the
  // file at the end instead).
  auto hashing = uploads_.find(part);
  if (hashing != uploads_.end() && hashing->second.hashed == u.offset()) {
    hashing->second.hash.Update(u.data());
    hashing->second.hashed += u.data().size();
  } else if (hashing != uploads_.end()) {
    uploads_.erase(hashing);
    hashing = uploads_.end();
  }
  const uint64_t now = u.offset() + u.data().size();
  mtc::v1::UploadReply reply;
  reply.set_received(now);
  if (now < u.total_size()) {
    ::close(fd);
    return reply;
  }
  if (::fsync(fd) != 0) {
    const int err = errno;
    ::close(fd);
    fs::remove(part, ec);
    uploads_.erase(part);
    return Unavailable(what + ": cannot write " + part + ": " + std::strerror(err));
  }
  ::close(fd);
  StatusOr<std::string> sha = std::string();
  if (hashing != uploads_.end() && hashing->second.hashed == now) {
    sha = Sha256Hex(hashing->second.hash);
  } else {
    sha = Sha256File(part);
  }
  uploads_.erase(part);
  if (!sha.ok() || *sha != u.sha256()) {
    fs::remove(part, ec);
    return DataLoss(what + ": sha256 mismatch: got " + (sha.ok() ? *sha : sha.status().message()) +
                    ", announced " + Printable(u.sha256()) + " (dropped; nothing replaced)");
  }
  fs::rename(part, path, ec);
  if (ec) return Unavailable(what + ": cannot rename " + part + ": " + ec.message());
  reply.set_complete(true);
  if (kept_sha256) *kept_sha256 = *sha;
  if (checkpoint) PruneCheckpoints(fs::path(path).parent_path(), path);
  return reply;
}

std::optional<std::string> Artifacts::FinalPolicy(const std::string& job_id) const {
  const std::string policy = (fs::path(Dir(job_id)) / "policy.pb").string();
  if (!RegularFileIn(Dir(job_id), policy)) return std::nullopt;
  return policy;
}

StatusOr<std::string> Artifacts::KeepBest(const std::string& job_id,
                                          const std::string& snapshot) const {
  const std::string best = (fs::path(Dir(job_id)) / "best_policy.pb").string();
  if (!RegularFileIn(Dir(job_id), snapshot)) {
    return InvalidArgument("cannot write the best policy " + best + ": " + snapshot +
                           " is not a regular file in the job's artifact directory");
  }
  auto data = ReadFile(snapshot);
  Status st = data.ok() ? WriteFileAtomic(best, *data) : data.status();
  if (!st.ok()) return Unavailable("cannot write the best policy " + best + ": " + st.message());
  return best;
}

StatusOr<ResolvedPolicy> Artifacts::ResolvePolicy(const std::string& method) const {
  if (IsBaseline(method)) return ResolvedPolicy{};
  if (method.rfind("job:", 0) == 0) {
    std::string ref = method.substr(4);
    const auto colon = ref.find(':');
    std::string job_id = ref.substr(0, colon);
    std::string which = colon == std::string::npos ? "" : ref.substr(colon + 1);
    if (!which.empty() && which != "best") {
      return InvalidArgument("policy " + Printable(method) + ": unknown suffix '" +
                             Printable(which) +
                             "' (use job:<id> for the final policy or job:<id>:best)");
    }
    if (!store_ || !store_->GetJob(job_id).ok()) {
      return NotFound("policy " + Printable(method) + ": no job '" + Printable(job_id) + "'");
    }
    auto path = Path(job_id, which.empty() ? "policy" : "best");
    if (!path) {
      return NotFound("policy " + Printable(method) + ": job " + job_id +
                      (which.empty() ? " has no policy yet"
                                     : " has no best policy (it needs eval_every_updates and a "
                                       "finished periodic evaluation)"));
    }
    return ResolvedPolicy{*path, PolicyRecord(*path)};
  }
  // A file: only inside an allowed policy directory (symlinks resolved), a
  // regular file of a policy's size. Nothing else on the server's disk is
  // opened, and a refusal does not tell whether such a file exists.
  std::error_code ec;
  const fs::path file = fs::weakly_canonical(fs::absolute(method, ec), ec);
  bool inside = false;
  std::string allowed;
  for (const auto& d : policy_dirs_) {
    allowed += (allowed.empty() ? "" : ", ") + d;
    std::error_code dec;
    const fs::path dir = fs::canonical(d, dec);
    if (dec) continue;
    auto rel = file.lexically_relative(dir);
    if (!rel.empty() && *rel.begin() != ".." && rel != ".") inside = true;
  }
  if (!inside) {
    return InvalidArgument("policy '" + Printable(method) +
                           "' is neither a baseline (notl, tl, random, full-throttle, shielded-full-throttle), a job "
                           "reference (job:<id>) nor a file in an allowed policy directory (" +
                           allowed + "; mtc-server --policy-dir)");
  }
  if (!fs::is_regular_file(file, ec)) {
    return NotFound("policy '" + Printable(method) + "': no such regular file in " + allowed);
  }
  const auto size = fs::file_size(file, ec);
  if (ec || size > kMaxPolicyFileBytes) {
    return InvalidArgument("policy '" + Printable(method) + "' is " + std::to_string(size) +
                           " bytes, more than the " + std::to_string(kMaxPolicyFileBytes) +
                           " a policy file may have");
  }
  return ResolvedPolicy{file.string(), PolicyRecord(file.string())};
}

StatusOr<mtc::v1::Checkpoint> Artifacts::InitCheckpoint(const std::string& ref,
                                                        std::string* path) const {
  if (ref.rfind("job:", 0) != 0 || ref.size() == 4 || ref.find(':', 4) != std::string::npos) {
    return InvalidArgument("init_from '" + Printable(ref) +
                           "': a fine-tune starts from an earlier train job, named job:<id>");
  }
  const std::string job_id = ref.substr(4);
  auto job = store_ ? store_->GetJob(job_id) : StatusOr<mtc::v1::JobStatus>(NotFound(""));
  if (!job.ok()) return NotFound("init_from " + Printable(ref) + ": no job '" + Printable(job_id) + "'");
  if (job->kind() != "train") {
    return InvalidArgument("init_from " + Printable(ref) + ": job " + job_id +
                           " is an evaluation, not a train job");
  }
  auto file = Path(job_id, "checkpoint");
  if (!file) return NotFound("init_from " + Printable(ref) + ": job " + job_id + " has no checkpoint");
  std::error_code ec;
  const auto size = fs::file_size(*file, ec);
  if (ec || size > kMaxCheckpointBytes) {
    return InvalidArgument("init_from " + Printable(ref) + ": " + *file + " is " +
                           std::to_string(size) + " bytes, more than a checkpoint may have (" +
                           std::to_string(kMaxCheckpointBytes) + ")");
  }
  auto bytes = ReadFile(*file);
  if (!bytes.ok()) return bytes.status();
  mtc::v1::Checkpoint cp;
  if (bytes->empty() || !cp.ParseFromString(*bytes)) {
    return DataLoss("init_from " + Printable(ref) + ": " + *file +
                    " is not a serialized mtc.v1.Checkpoint");
  }
  const uint32_t stored = cp.checksum();
  cp.set_checksum(0);
  std::string again;
  cp.SerializeToString(&again);
  if (Crc32(again.data(), again.size()) != stored) {
    return DataLoss("init_from " + Printable(ref) + ": " + *file +
                    " fails its checksum (truncated or corrupt)");
  }
  cp.set_checksum(stored);
  if (path) *path = *file;
  return cp;
}

StatusOr<std::string> Artifacts::SeedCheckpoint(const std::string& job_id,
                                                const std::string& source) const {
  if (auto own = Path(job_id, "checkpoint")) return *own;
  const fs::path dir = fs::path(Dir(job_id)) / "checkpoints";
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return Unavailable("cannot create " + dir.string() + ": " + ec.message());
  auto data = ReadFile(source);
  if (!data.ok()) return data.status();
  const fs::path dest = dir / fs::path(source).filename();
  MTC_RETURN_IF_ERROR(WriteFileAtomic(dest.string(), *data));
  return dest.string();
}

}  // namespace mtc::server
