// What the server writes about its jobs and how it survives a store that
// cannot be written (disk full, I/O error): job events (in order), final
// job states, and the rows of each job's metrics.csv.
//
// While the store refuses writes ("degraded"), events and final states are
// kept in memory, in order, and written once it takes writes again (probed
// at most once a second by Retry()); reads see them as they will be stored
// (Shown, JobOf). The Server schedules nothing and takes no submissions
// while degraded. One thread, the Server's.
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <map>
#include <optional>
#include <string>

#include "common/status.h"
#include "mtc/v1/jobs.pb.h"
#include "server/artifacts.h"
#include "server/job_store.h"

namespace mtc::server {

// "succeeded" for JOB_STATE_SUCCEEDED: a state as events and reasons name it.
std::string StateWord(mtc::v1::JobState state);

// Fields of a metrics.csv row: a number as "%.6g"; a peer's text without
// quotes, commas or line breaks.
std::string CsvNum(double v);
std::string CsvText(const std::string& s);

class JobLog {
 public:
  // `store_path` names the store in messages; `artifacts` keeps metrics.csv.
  JobLog(std::string store_path, Artifacts& artifacts)
      : store_path_(std::move(store_path)), artifacts_(artifacts) {}
  void set_store(JobStore* store) { store_ = store; }

  // Appends an event to the job's log (state and progress from the stored
  // job unless `base` sets them); kept in memory while degraded.
  void Event(const std::string& job_id, const std::string& message,
             std::optional<mtc::v1::JobEvent> base = std::nullopt);
  // One row of the job's metrics.csv (Artifacts::kMetricsHeader's columns
  // by name; those not given stay empty). A row not written is counted
  // for its job (JobStatus.metrics_rows_dropped, stored when the job ends)
  // and told in the job's events at the 1st, 10th, 100th, ... failure.
  void MetricsRow(const std::string& job_id, const std::map<std::string, std::string>& fields);
  // Rows of metrics.csv not written for the job since this server started;
  // nullopt when none was counted.
  std::optional<uint64_t> RowsDropped(const std::string& job_id) const;

  // Stores a job's final state; kept (and shown) until the store takes it.
  void StoreFinal(const mtc::v1::JobStatus& job);
  // Keeps a final state the caller failed to store (and reported).
  void KeepFinal(const mtc::v1::JobStatus& job) { pending_final_[job.job_id()] = job; }

  // A store write failed: enter (or stay in) the degraded mode.
  void StoreFailed(const std::string& what, const Status& st);
  // Writes what is pending; true (and the degraded mode left) when the
  // store takes writes again.
  bool Retry();
  // Why the store cannot be written; empty when it can.
  const std::string& store_error() const { return store_error_; }

  // `job` as it will be stored: a pending final state instead, the rows
  // dropped counted in.
  mtc::v1::JobStatus Shown(mtc::v1::JobStatus job) const;
  // The job as stored, or as it will be stored once writes succeed again.
  StatusOr<mtc::v1::JobStatus> JobOf(const std::string& job_id) const;

 private:
  std::string store_path_;
  Artifacts& artifacts_;
  JobStore* store_ = nullptr;
  std::string store_error_;
  std::deque<mtc::v1::JobEvent> pending_events_;              // not yet stored, in order
  std::map<std::string, mtc::v1::JobStatus> pending_final_;  // final states not yet stored
  std::map<std::string, uint64_t> metrics_rows_dropped_;     // by job
  std::chrono::steady_clock::time_point next_retry_{};
};

}  // namespace mtc::server
