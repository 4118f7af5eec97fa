// A job's files under MTC_HOME/artifacts/<job>/, named by the server
// (README "Security": paths never travel from members to the server), and
// the policy and checkpoint references a client may name: job artifacts
// (job:<id>, job:<id>:best) or policy files under an allowed directory.
//
// Every file read or served on a member's behalf is a regular file, not a
// symlink, inside the job's own directory (RegularFileIn). One thread.
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "common/sha256.h"
#include "common/status.h"
#include "mtc/v1/cluster.pb.h"
#include "mtc/v1/learner.pb.h"
#include "mtc/v1/policy.pb.h"
#include "server/job_store.h"

namespace mtc::server {

// Policy files larger than this are refused (a [256, 256] policy is 0.36 MB).
inline constexpr uint64_t kMaxPolicyFileBytes = 64ull << 20;
// Checkpoints larger than this are not read (a [256, 256] one is 4.3 MB).
inline constexpr uint64_t kMaxCheckpointBytes = 256ull << 20;
// Uploaded checkpoints kept per job (older ones are removed as new ones come).
inline constexpr size_t kKeepCheckpoints = 3;
// Largest chunk of an upload, and all of a job's artifacts together.
inline constexpr uint64_t kMaxUploadChunkBytes = 1ull << 20;
inline constexpr uint64_t kMaxJobArtifactBytes = 16ull << 30;

// A regular file (not a symlink) in `dir` or below it, every directory on
// the way resolved: a learner can create files in its job's directory, so a
// symlink to a server file (policy.pb -> /etc/passwd) never counts.
bool RegularFileIn(const std::filesystem::path& dir, const std::filesystem::path& file);

// A policy an evaluation names, resolved once: the file (empty for a
// baseline) and what it records of its training (rules, observation,
// obs_dim; empty fields for older files).
struct ResolvedPolicy {
  std::string path;
  mtc::v1::PolicyWeights record;
};

class Artifacts {
 public:
  // `policy_dirs`: where policy files may be named by path (empty:
  // MTC_HOME/policies). `store` (not owned) keeps the artifact names.
  Artifacts(std::string home, std::vector<std::string> policy_dirs);
  void set_store(JobStore* store) { store_ = store; }

  std::string Dir(const std::string& job_id) const;
  // The stored artifact `name` of a job when it is a regular file in the
  // job's directory; for "checkpoint", the newest checkpoint on disk when
  // the stored one was rotated away.
  std::optional<std::string> Path(const std::string& job_id, const std::string& name) const;
  // The server's own path of an artifact a learner reports it wrote (field
  // `field` of LearnerProgress: checkpoint_path, snapshot_path, policy_path):
  // `reported` must be exactly that path, or that artifact's name in the
  // job's directory (what an uploading learner reports), and a regular
  // file, else
  // InvalidArgument naming the field and where the server keeps it.
  StatusOr<std::string> LearnerReported(const std::string& job_id, const std::string& field,
                                        const std::string& reported) const;
  // The path of an artifact a learner uploads (UploadArtifact.name):
  // "checkpoints/ckpt-<n>.pb", "snapshots/policy-<n>.pb" or "policy.pb" in
  // the job's directory; InvalidArgument naming the name otherwise.
  StatusOr<std::string> UploadPath(const std::string& job_id, const std::string& name) const;
  // One chunk of a learner's upload: appended to <path>.part when its
  // offset is the number of bytes the server holds (offset 0 starts the
  // transfer over); with the last chunk the file is kept under its name only
  // when its size and sha256 are the announced ones, else the partial file
  // is dropped and DataLoss says why. A chunk for a transfer that was not
  // started, at another offset, past total_size or beyond the size limit of
  // its kind is refused (InvalidArgument, naming what the server holds);
  // Unavailable when the server's disk cannot take it. A kept artifact is
  // replaced only by a complete, verified one.
  // The job's quota (job_quota_bytes) is checked on every chunk: the bytes
  // the job's directory holds (partial files included) plus what this
  // transfer still announces must fit. A chunk announcing another size or
  // hash than its transfer's first chunk is refused. The partial file
  // written is the one checked (fstat after open: same device and inode).
  // A probe (UploadArtifact.probe) changes nothing and answers the bytes
  // held of a transfer of this name, size and hash (0 when none, or after a
  // server restart, when the server cannot tell whose bytes it holds).
  // `kept_sha256` (optional): the hash of the file kept by the last chunk.
  StatusOr<mtc::v1::UploadReply> Receive(const std::string& job_id,
                                         const mtc::v1::UploadArtifact& chunk,
                                         std::string* kept_sha256 = nullptr) const;
  // Training metrics as data: one CSV per job (Dir/metrics.csv, the
  // artifact "metrics"), rows of three kinds in one schema (kMetricsHeader):
  // `learner` (each learner report), `episode` (each finished training
  // episode: worker, scenario, demand, penetration, return, the paper's
  // metrics) and `eval` (each periodic evaluation, the policy and TL).
  static const char* const kMetricsHeader;
  // All of a job's artifacts together (default kMaxJobArtifactBytes; tests
  // set less).
  void set_job_quota_bytes(uint64_t bytes) { job_quota_bytes_ = bytes; }
  // Appends `row` (no trailing newline) to the job's metrics.csv, writing the
  // header first when the file is new. Unavailable naming the file when the
  // disk refuses it (the caller logs; nothing else of the job depends on it).
  Status AppendMetrics(const std::string& job_id, const std::string& row) const;
  // The artifact names a job has now (for "known: ..." in refusals).
  std::vector<std::string> Known(const std::string& job_id) const;
  // policy.pb of a job when the learner wrote it.
  std::optional<std::string> FinalPolicy(const std::string& job_id) const;
  // Copies a periodic snapshot of the job to best_policy.pb; its path.
  StatusOr<std::string> KeepBest(const std::string& job_id, const std::string& snapshot) const;

  // A method of an evaluation: a baseline (empty path), job:<id>[:best], or
  // a file inside an allowed policy directory of at most kMaxPolicyFileBytes.
  // Refusals do not tell whether a file outside those directories exists.
  StatusOr<ResolvedPolicy> ResolvePolicy(const std::string& method) const;

  // Fine-tuning (TrainSpec.init_from = "job:<id>"): the newest valid
  // checkpoint of that job, read and checked (CRC-32). NotFound or DataLoss
  // naming the job and the file.
  StatusOr<mtc::v1::Checkpoint> InitCheckpoint(const std::string& ref, std::string* path) const;
  // Copies `source` into the job's checkpoints/ unless the job has a
  // checkpoint of its own already (a fine-tune resumed after a restart goes
  // on from its own). The path the learner will resume from.
  StatusOr<std::string> SeedCheckpoint(const std::string& job_id, const std::string& source) const;

 private:
  std::string home_;
  std::vector<std::string> policy_dirs_;
  JobStore* store_ = nullptr;
  uint64_t job_quota_bytes_ = kMaxJobArtifactBytes;
  // An upload in progress, by partial file: what its first chunk announced,
  // and its hash so far with the bytes that hash covers.
  struct Transfer {
    uint64_t total_size = 0;
    std::string sha256;
    Sha256 hash;
    uint64_t hashed = 0;
  };
  mutable std::map<std::string, Transfer> uploads_;
  // The partial file of an upload as lstat saw it before it was opened.
  struct PartFile {
    bool exists = false;
    uint64_t size = 0, dev = 0, ino = 0;
  };
  // Receive's phases: the partial file opened (created afresh at offset 0,
  // else appended to when it is the very file checked), then the chunk
  // written and, at the last one, the file verified and kept.
  StatusOr<int> OpenPart(const mtc::v1::UploadArtifact& u, const std::string& part,
                         const std::filesystem::path& parent, const PartFile& held,
                         const std::string& what) const;
  StatusOr<mtc::v1::UploadReply> WriteChunk(const mtc::v1::UploadArtifact& u, int fd,
                                            const std::string& part, const std::string& path,
                                            const std::string& what, std::string* kept_sha256,
                                            bool checkpoint) const;
};

}  // namespace mtc::server
