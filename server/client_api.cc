// The client API of mtc-server (issue 14, "the server split along its
// seams"): one handler per request type over the store and the scheduler
// state, registered in a typed route table. Handlers see decoded messages
// and return the reply or a Status naming what was wrong; sockets stay in
// Server::HandleClient. Same thread rules as the rest of Server.
#include <algorithm>
#include <cctype>
#include <fstream>

#include "common/file_util.h"
#include "report/eval_report.h"
#include "server/server.h"

namespace mtc::server {

namespace {

using Reply = std::unique_ptr<google::protobuf::Message>;

// Adapts `StatusOr<Rep> Server::fn(const Req&)` to a route: unpacks Req
// (a wrong payload is refused naming both types), calls, boxes the reply.
template <typename Req, typename Rep>
Server::ClientRoute Typed(StatusOr<Rep> (Server::*fn)(const Req&)) {
  return [fn](Server& server, const mtc::v1::Envelope& env) -> StatusOr<Reply> {
    Req request;
    if (auto st = transport::Unpack(env, &request); !st.ok()) return st;
    auto reply = (server.*fn)(request);
    if (!reply.ok()) return reply.status();
    return Reply(new Rep(std::move(reply).value()));
  };
}

}  // namespace

Server::ClientRoutes Server::MakeClientRoutes() {
  ClientRoutes routes;
  routes[mtc::v1::SubmitJob().GetTypeName()] = Typed(&Server::OnSubmitJob);
  routes[mtc::v1::ListJobs().GetTypeName()] = Typed(&Server::OnListJobs);
  routes[mtc::v1::GetJob().GetTypeName()] = Typed(&Server::OnGetJob);
  routes[mtc::v1::CancelJob().GetTypeName()] = Typed(&Server::OnCancelJob);
  routes[mtc::v1::WatchJob().GetTypeName()] = Typed(&Server::OnWatchJob);
  routes[mtc::v1::GetResults().GetTypeName()] = Typed(&Server::OnGetResults);
  routes[mtc::v1::DownloadArtifact().GetTypeName()] = Typed(&Server::OnDownloadArtifact);
  return routes;
}

StatusOr<mtc::v1::SubmitJobReply> Server::OnSubmitJob(const mtc::v1::SubmitJob& submit) {
  if (!log_.store_error().empty()) {
    return Unavailable("the server takes no jobs now: " + log_.store_error() +
                       " (reads are served; retry when space is freed)");
  }
  MTC_RETURN_IF_ERROR(ValidateSubmit(submit, artifacts_, resolver_));
  auto job = store_->CreateJob(submit, transport::NowUnixMs());
  if (!job.ok()) {
    log_.StoreFailed("a new job", job.status());
    return Unavailable("the job was not stored: " + log_.store_error());
  }
  log_.Event(job->job_id(), "submitted " + job->kind() + " job" +
                           (job->name().empty() ? "" : " '" + job->name() + "'"));
  mtc::v1::SubmitJobReply reply;
  reply.set_job_id(job->job_id());
  return reply;
}

StatusOr<mtc::v1::ListJobsReply> Server::OnListJobs(const mtc::v1::ListJobs& q) {
  mtc::v1::ListJobsReply reply;
  for (auto& j : store_->ListJobs(q.limit())) {
    // A final state not yet stored (degraded store) is shown as it will be.
    auto* shown = reply.add_jobs();
    *shown = log_.Shown(std::move(j));
    ExplainQueued(shown);
  }
  return reply;
}

// A queued job says what it waits for (not stored: it changes as jobs run).
void Server::ExplainQueued(mtc::v1::JobStatus* j) const {
  if (j->state() != mtc::v1::JOB_STATE_QUEUED || !j->reason().empty()) return;
  if (const JobRun* r = jobs_.running()) {
    j->set_reason("waiting for " + r->job_id + " (running) to end: one job runs at a time");
  } else {
    j->set_reason(j->kind() == "train"
                      ? "waiting for a learner and an idle worker to register"
                      : "waiting for an idle worker to register");
  }
}

StatusOr<mtc::v1::JobStatus> Server::OnGetJob(const mtc::v1::GetJob& q) {
  auto job = log_.JobOf(q.job_id());
  if (job.ok()) ExplainQueued(&*job);
  return job;
}

StatusOr<mtc::v1::JobStatus> Server::OnCancelJob(const mtc::v1::CancelJob& q) {
  auto job = store_->GetJob(q.job_id());
  if (!job.ok()) return job.status();
  if (job->state() == mtc::v1::JOB_STATE_QUEUED || job->state() == mtc::v1::JOB_STATE_RUNNING) {
    if (jobs_.Running(q.job_id())) {
      jobs_.FinishJob(mtc::v1::JOB_STATE_CANCELLED, "cancelled by the client");
    } else {
      job->set_state(mtc::v1::JOB_STATE_CANCELLED);
      job->set_reason("cancelled by the client");
      job->set_finished_unix_ms(transport::NowUnixMs());
      log_.StoreFinal(*job);
      log_.Event(job->job_id(), "cancelled by the client");
    }
  }
  return log_.JobOf(q.job_id());
}

StatusOr<mtc::v1::WatchJobReply> Server::OnWatchJob(const mtc::v1::WatchJob& q) {
  auto job = log_.JobOf(q.job_id());
  if (!job.ok()) return job.status();
  mtc::v1::WatchJobReply reply;
  *reply.mutable_status() = *job;
  for (auto& e : store_->Events(q.job_id(), q.after_seq(), 200)) *reply.add_events() = std::move(e);
  return reply;
}

StatusOr<mtc::v1::GetResultsReply> Server::OnGetResults(const mtc::v1::GetResults& q) {
  auto job = store_->GetJob(q.job_id());
  if (!job.ok()) return job.status();
  if (job->kind() == "train" && job->train().eval_every_updates() == 0) {
    return InvalidArgument(q.job_id() +
                           " is a train job without periodic evaluation (eval_every_updates 0); "
                           "results belong to eval jobs");
  }
  // A train job's results are its periodic evaluations, one method row
  // "policy@<updates>" per snapshot evaluated.
  mtc::v1::GetResultsReply reply;
  auto* report = reply.mutable_report();
  report->set_job_id(q.job_id());
  for (auto& m : store_->Results(q.job_id())) *report->add_episodes() = std::move(m);
  FillRows(report);
  // What is not the job's final result says so: a job still running (or
  // queued) gives what is complete; one that ended otherwise than
  // succeeded gives what it left.
  if (job->state() != mtc::v1::JOB_STATE_SUCCEEDED) {
    report->set_partial(true);
    if (const EvalRun* eval = jobs_.EvalOf(q.job_id())) {
      report->set_episodes_planned(static_cast<uint32_t>(eval->tasks.size()));
    }
    const std::string state = StateWord(job->state());
    std::string done = std::to_string(report->episodes_size());
    if (report->episodes_planned() > 0) done += " of " + std::to_string(report->episodes_planned());
    const bool going =
        job->state() == mtc::v1::JOB_STATE_RUNNING || job->state() == mtc::v1::JOB_STATE_QUEUED;
    report->set_partial_reason("job " + q.job_id() + " is " + (going ? "still " : "") + state +
                               (job->reason().empty() || going ? "" : " (" + job->reason() + ")") +
                               ": " + done + " episodes complete; the rows hold only those");
  }
  return reply;
}

StatusOr<mtc::v1::DownloadArtifactReply> Server::OnDownloadArtifact(
    const mtc::v1::DownloadArtifact& q) {
  auto job = store_->GetJob(q.job_id());
  if (!job.ok()) return job.status();
  auto path = artifacts_.Path(q.job_id(), q.name());
  if (!path) {
    std::string has;
    for (const auto& n : artifacts_.Known(q.job_id())) has += (has.empty() ? "" : ", ") + n;
    return NotFound("job " + q.job_id() + " (" + job->kind() + ") has no artifact '" + q.name() +
                    "' (it has: " + (has.empty() ? "none yet" : has) +
                    "; names: policy, best, checkpoint, metrics for train jobs, report for "
                    "eval jobs)");
  }
  // Only the asked chunk is read (a size probe past the end reads nothing).
  std::ifstream in(*path, std::ios::binary | std::ios::ate);
  if (!in) return NotFound(*path + ": cannot read it");
  const auto size = static_cast<uint64_t>(in.tellg());
  constexpr uint64_t kChunk = 1 << 20;
  mtc::v1::DownloadArtifactReply reply;
  const uint64_t off = std::min<uint64_t>(q.offset(), size);
  const uint64_t n = std::min(kChunk, size - off);
  std::string chunk(n, '\0');
  if (n > 0) {
    in.seekg(static_cast<std::streamoff>(off));
    if (!in.read(chunk.data(), static_cast<std::streamsize>(n))) {
      return DataLoss(*path + ": short read at " + std::to_string(off));
    }
  }
  reply.set_data(std::move(chunk));
  reply.set_total_size(size);
  reply.set_last(off + n >= size);
  return reply;
}

}  // namespace mtc::server
