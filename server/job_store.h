// Durable job store in SQLite (MTC_HOME/jobs.sqlite): jobs, their progress
// events, evaluation results, artifacts and cluster members.
//
// Every mutating call is one transaction (WAL journal, synchronous=FULL), so
// a crash or restart loses nothing that a call returned OK for. Not
// thread-safe: owned by the server's event-loop thread.
#pragma once

#include <sqlite3.h>

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "common/status.h"
#include "mtc/v1/eval.pb.h"
#include "mtc/v1/jobs.pb.h"

namespace mtc::server {

class JobStore {
 public:
  // Opens or creates the database at `path` (":memory:" for tests). A
  // missing file is created. An existing one must be an intact store: a
  // 0-byte file, a file that is not SQLite, one whose pages fail
  // `PRAGMA quick_check`, or one without the jobs table is refused with
  // DataLoss naming the path and the reason, and left as it is. With
  // `replace_damaged` (mtc-server --init) such a file is moved aside to
  // `<path>.damaged-<unix s>` (with its -wal/-shm) and a new store created.
  static StatusOr<std::unique_ptr<JobStore>> Open(const std::string& path,
                                                  bool replace_damaged = false);
  ~JobStore();
  JobStore(const JobStore&) = delete;
  JobStore& operator=(const JobStore&) = delete;

  // Creates a queued job and returns it with its new id ("job-<n>").
  StatusOr<mtc::v1::JobStatus> CreateJob(const mtc::v1::SubmitJob& submit, int64_t now_ms);
  // Replaces the stored status of an existing job (NotFound otherwise).
  Status UpdateJob(const mtc::v1::JobStatus& status);
  StatusOr<mtc::v1::JobStatus> GetJob(const std::string& job_id) const;
  // Newest first, at most `limit` (0 = all).
  std::vector<mtc::v1::JobStatus> ListJobs(uint32_t limit) const;
  // Queued and running jobs, oldest first (the scheduler's queue).
  std::vector<mtc::v1::JobStatus> ActiveJobs() const;

  // Appends an event; its seq is assigned (1, 2, ...) and returned.
  StatusOr<uint64_t> AppendEvent(mtc::v1::JobEvent event);
  std::vector<mtc::v1::JobEvent> Events(const std::string& job_id, uint64_t after_seq,
                                        uint32_t limit = 1000) const;

  // Evaluation results, keyed by task (idempotent: a re-sent result replaces).
  Status PutResult(const std::string& job_id, const std::string& task_key,
                   const mtc::v1::EpisodeMetrics& metrics);
  std::vector<mtc::v1::EpisodeMetrics> Results(const std::string& job_id) const;
  std::vector<std::string> ResultKeys(const std::string& job_id) const;

  // Named artifact files of a job ("policy", "checkpoint", "report").
  Status PutArtifact(const std::string& job_id, const std::string& name, const std::string& path);
  std::optional<std::string> GetArtifact(const std::string& job_id, const std::string& name) const;

  // One small committed write (a probe row): OK when the store can be
  // written again after a failure (disk full).
  Status CheckWritable(int64_t now_ms);

 private:
  explicit JobStore(sqlite3* db) : db_(db) {}
  Status Exec(const std::string& sql);
  sqlite3* db_;
};

}  // namespace mtc::server
