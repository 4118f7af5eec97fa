#include "server/job_log.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <vector>

#include "common/flags.h"
#include "common/transport.h"

namespace mtc::server {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

std::string StateWord(mtc::v1::JobState state) {
  std::string name = mtc::v1::JobState_Name(state);
  if (name.rfind("JOB_STATE_", 0) == 0) name = name.substr(10);
  for (auto& c : name) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return name;
}

std::string CsvNum(double v) {
  char b[40];
  std::snprintf(b, sizeof(b), "%.6g", v);
  return b;
}

std::string CsvText(const std::string& s) {
  std::string out;
  for (char c : s) out += (c == ',' || c == '"' || c == '\n' || c == '\r') ? ' ' : c;
  return out;
}

void JobLog::Event(const std::string& job_id, const std::string& message,
                   std::optional<mtc::v1::JobEvent> base) {
  mtc::v1::JobEvent e = base.value_or(mtc::v1::JobEvent());
  e.set_job_id(job_id);
  e.set_unix_ms(transport::NowUnixMs());
  e.set_message(message);
  if (e.state() == mtc::v1::JOB_STATE_UNSPECIFIED) {
    auto job = store_->GetJob(job_id);
    if (job.ok()) {
      e.set_state(job->state());
      if (e.progress() == 0) e.set_progress(job->progress());
    }
  }
  spdlog::info("[{}] {}", job_id, message);
  // Events keep their order: behind ones not yet stored, they wait too.
  if (pending_events_.empty()) {
    auto st = store_->AppendEvent(e);
    if (st.ok()) return;
    StoreFailed("event of " + job_id, st.status());
  }
  constexpr size_t kMaxPendingEvents = 100000;
  if (pending_events_.size() >= kMaxPendingEvents) {
    spdlog::error("{} events wait for the store: dropping the oldest ({})", kMaxPendingEvents,
                  pending_events_.front().message());
    pending_events_.pop_front();
  }
  pending_events_.push_back(std::move(e));
}

void JobLog::MetricsRow(const std::string& job_id,
                        const std::map<std::string, std::string>& fields) {
  static const std::vector<std::string> kColumns = SplitList(Artifacts::kMetricsHeader);
  std::string row;
  for (size_t i = 0; i < kColumns.size(); ++i) {
    if (i) row += ',';
    auto it = fields.find(kColumns[i]);
    if (it != fields.end()) row += it->second;
  }
  if (auto st = artifacts_.AppendMetrics(job_id, row); !st.ok()) {
    const uint64_t n = ++metrics_rows_dropped_[job_id];
    uint64_t tell = 1;
    while (tell * 10 <= n) tell *= 10;
    if (n == tell) {
      spdlog::warn("metrics.csv of {}: {} rows not written; last: {}", job_id, n, st.message());
      Event(job_id, "metrics.csv: " + std::to_string(n) + (n == 1 ? " row" : " rows") +
                        " not written (" + st.message() +
                        "); the job goes on, the count is in `mtc status`");
    }
  }
}

std::optional<uint64_t> JobLog::RowsDropped(const std::string& job_id) const {
  auto d = metrics_rows_dropped_.find(job_id);
  if (d == metrics_rows_dropped_.end()) return std::nullopt;
  return d->second;
}

void JobLog::StoreFinal(const mtc::v1::JobStatus& job) {
  if (auto st = store_->UpdateJob(job); !st.ok()) {
    // Kept until the store takes writes: the job is not resumed meanwhile
    // (nothing is scheduled) and GetJob/WatchJob already show this state.
    KeepFinal(job);
    StoreFailed("the final state of " + job.job_id(), st);
  }
}

void JobLog::StoreFailed(const std::string& what, const Status& st) {
  const bool first = store_error_.empty();
  store_error_ = "cannot write " + what + " into " + store_path_ + ": " + st.message();
  if (first) {
    spdlog::error("job store: {}; scheduling stops and submissions are refused until writes "
                  "succeed again (retried every second)",
                  store_error_);
  }
  next_retry_ = Clock::now() + 1s;
}

bool JobLog::Retry() {
  if (store_error_.empty()) return true;
  if (Clock::now() < next_retry_) return false;
  next_retry_ = Clock::now() + 1s;
  auto probe = store_->CheckWritable(transport::NowUnixMs());
  if (!probe.ok()) {
    spdlog::warn("job store still not writable: {}", probe.message());
    return false;
  }
  size_t events = 0, finals = 0;
  while (!pending_events_.empty()) {
    auto st = store_->AppendEvent(pending_events_.front());
    if (!st.ok()) {
      StoreFailed("event of " + pending_events_.front().job_id(), st.status());
      return false;
    }
    pending_events_.pop_front();
    ++events;
  }
  for (auto it = pending_final_.begin(); it != pending_final_.end();) {
    auto st = store_->UpdateJob(it->second);
    if (!st.ok()) {
      StoreFailed("the final state of " + it->first, st);
      return false;
    }
    it = pending_final_.erase(it);
    ++finals;
  }
  spdlog::warn("job store writable again: {} events and {} final job states written; "
               "scheduling resumes",
               events, finals);
  store_error_.clear();
  return true;
}

mtc::v1::JobStatus JobLog::Shown(mtc::v1::JobStatus job) const {
  if (auto pending = pending_final_.find(job.job_id()); pending != pending_final_.end()) {
    job = pending->second;
  }
  if (auto d = metrics_rows_dropped_.find(job.job_id()); d != metrics_rows_dropped_.end()) {
    job.set_metrics_rows_dropped(std::max(job.metrics_rows_dropped(), d->second));
  }
  return job;
}

StatusOr<mtc::v1::JobStatus> JobLog::JobOf(const std::string& job_id) const {
  auto it = pending_final_.find(job_id);
  StatusOr<mtc::v1::JobStatus> job = it != pending_final_.end()
                                         ? StatusOr<mtc::v1::JobStatus>(it->second)
                                         : store_->GetJob(job_id);
  if (!job.ok()) return job;
  return Shown(std::move(job).value());
}

}  // namespace mtc::server
