// The cluster API of mtc-server: one handler per message type, registered
// in a typed route table (as the client API, server/client_api.cc). Every
// message but Register goes through one shared check: Sender() (the member
// a message names must carry its session token) and, for reports,
// Reporter()/RefuseStale() (it must name the member's current assignment).
// Refusals are counted against the member named (Members::CountRefusal).
// Same thread rules as the rest of Server.
#include <spdlog/spdlog.h>

#include <tuple>

#include "server/server.h"

namespace mtc::server {

using Clock = std::chrono::steady_clock;

namespace {

// Adapts `void Server::fn(const Request&, const Msg&)` to a route: unpacks
// Msg (a wrong payload is answered with the unpack error), then calls.
template <typename Msg>
Server::ClusterRoute Typed(void (Server::*fn)(const transport::Request&, const Msg&)) {
  return [fn](Server& server, const transport::Request& req) {
    Msg msg;
    if (auto st = transport::Unpack(req.envelope, &msg); !st.ok()) {
      return server.ReplyStatus(req, st);
    }
    (server.*fn)(req, msg);
  };
}

}  // namespace

Server::ClusterRoutes Server::MakeClusterRoutes() {
  ClusterRoutes routes;
  routes[mtc::v1::Register().GetTypeName()] = Typed(&Server::OnRegister);
  routes[mtc::v1::Heartbeat().GetTypeName()] = Typed(&Server::OnHeartbeat);
  routes[mtc::v1::LearnerReady().GetTypeName()] = Typed(&Server::OnLearnerReady);
  routes[mtc::v1::LearnerProgress().GetTypeName()] = Typed(&Server::OnLearnerProgress);
  routes[mtc::v1::WorkerProgress().GetTypeName()] = Typed(&Server::OnWorkerProgress);
  routes[mtc::v1::EvalResult().GetTypeName()] = Typed(&Server::OnEvalResult);
  routes[mtc::v1::Release().GetTypeName()] = Typed(&Server::OnRelease);
  routes[mtc::v1::FetchContent().GetTypeName()] = Typed(&Server::OnFetchContent);
  routes[mtc::v1::UploadArtifact().GetTypeName()] = Typed(&Server::OnUploadArtifact);
  return routes;
}

void Server::HandleCluster(const transport::Request& req) {
  static const ClusterRoutes routes = MakeClusterRoutes();
  const auto& type = req.envelope.payload_type();
  auto it = routes.find(type);
  if (it == routes.end()) {
    return cluster_->ReplyError(req, mtc::v1::ERROR_CODE_UNKNOWN_TYPE,
                                "the cluster API does not serve '" + type + "'");
  }
  it->second(*this, req);
}

// ------------------------------------------------- the shared checks

void Server::ReplyStatus(const transport::Request& req, const Status& st) {
  cluster_->ReplyError(req, transport::ErrorCodeFromStatus(st), st.message());
}

void Server::Refuse(const transport::Request& req, const std::string& member_id, const Status& st,
                    mtc::v1::ErrorCode code) {
  const uint64_t total = members_.CountRefusal(member_id);
  // Logged at first, then every 100th: a flood does not flood the log.
  if (total <= 20 || total % 100 == 0) {
    spdlog::warn("cluster API: {} ({} refused so far)", st.message(), total);
  }
  cluster_->ReplyError(
      req, code == mtc::v1::ERROR_CODE_UNSPECIFIED ? transport::ErrorCodeFromStatus(st) : code,
      st.message());
}

Member* Server::Authenticate(const transport::Request& req, const std::string& kind,
                             const std::string& member_id) {
  Refusal why;
  Member* m = members_.Authenticate(kind, member_id, req.envelope.session(), &why);
  if (!m) Refuse(req, member_id, why.status, why.code);
  return m;
}

Member* Server::Sender(const transport::Request& req, const std::string& member_id) {
  Member* m = Authenticate(req, req.envelope.payload_type(), member_id);
  if (m) m->last_seen = Clock::now();
  return m;
}

Member* Server::Reporter(const transport::Request& req, const std::string& member_id,
                         const std::string& kind, const std::string& job_id,
                         const std::string& assignment_id) {
  Member* m = Sender(req, member_id);
  if (!m || RefuseStale(req, *m, kind, job_id, assignment_id)) return nullptr;
  return m;
}

bool Server::RefuseStale(const transport::Request& req, const Member& m, const std::string& kind,
                         const std::string& job_id, const std::string& assignment_id) {
  const ReportCheck check = members_.CheckReport(m, kind, job_id, assignment_id);
  if (check.kind == ReportCheck::kCurrent) return false;
  if (check.kind == ReportCheck::kRefused) {
    Refuse(req, m.id, InvalidArgument(check.message));
    return true;
  }
  spdlog::info("{}", check.message);  // routine after a reassignment (was warn)
  // Only the member's own job hears of it (a foreign job id is not believed).
  // Bounded: the first 20 per job, then every 100th, so that a member cannot
  // grow the job's event log without limit.
  if (JobRun* r = jobs_.running();
      r && m.assignment && r->job_id == m.assignment->job_id() && r->job_id == job_id) {
    const uint64_t n = ++r->stale_events;
    if (n <= 20 || n % 100 == 0) log_.Event(job_id, check.message);
  }
  cluster_->ReplyError(req, mtc::v1::ERROR_CODE_INVALID_ARGUMENT, check.message);
  return true;
}

// ------------------------------------------------- membership

void Server::OnRegister(const transport::Request& req, const mtc::v1::Register& r) {
  auto registered = members_.Register(r, Clock::now());
  if (!registered.ok()) {
    // A live member's id is counted against it; a malformed one against none.
    const bool named = !r.member_id().empty() && r.member_id().size() <= 256 &&
                       members_.Find(r.member_id()) != nullptr;
    return Refuse(req, named || r.role() == mtc::v1::MEMBER_ROLE_UNSPECIFIED ? r.member_id() : "",
                  registered.status());
  }
  const Member& m = **registered;
  spdlog::info("member {} registered ({}, host {}, pid {})", m.id,
               mtc::v1::MemberRole_Name(m.role), Printable(r.host()), r.pid());
  mtc::v1::RegisterReply reply;
  reply.set_heartbeat_interval_ms(static_cast<uint32_t>(options_.heartbeat_interval.count()));
  reply.set_liveness(options_.liveness);
  reply.set_session(m.session);
  reply.set_incarnation(members_.incarnation());
  cluster_->Reply(req, reply);
}

void Server::OnHeartbeat(const transport::Request& req, const mtc::v1::Heartbeat& hb) {
  mtc::v1::HeartbeatReply reply;
  if (!members_.Find(hb.member_id())) {
    reply.set_unknown_member(true);
    return cluster_->Reply(req, reply);
  }
  Member* m = Sender(req, hb.member_id());
  if (!m) return;
  m->last_heartbeat = m->last_seen;
  if (m->assignment && jobs_.LeaseVisible(*m)) {
    auto* a = reply.mutable_assignment();
    if (m->assignment->has_train() && !hb.have_scenarios_of().empty() &&
        hb.have_scenarios_of() == m->assignment->assignment_id()) {
      // The member has this assignment's scenario lists: the rest only.
      mtc::v1::Assignment light = *m->assignment;
      light.mutable_train()->clear_scenarios();
      light.mutable_train()->clear_scenario_dirs();
      light.mutable_train()->set_scenarios_omitted(true);
      *a = std::move(light);
    } else {
      *a = *m->assignment;
    }
  }
  cluster_->Reply(req, reply);
}

// ------------------------------------------------- the learner's reports

void Server::OnLearnerReady(const transport::Request& req, const mtc::v1::LearnerReady& r) {
  Member* m = Reporter(req, r.member_id(), "LearnerReady", r.job_id(), r.assignment_id());
  if (!m) return;
  if (!m->assignment->has_learn()) {
    return Refuse(req, m->id,
                  InvalidArgument("LearnerReady from " + m->id + ": assignment " +
                                  r.assignment_id() + " is not a learner's"));
  }
  TrainRun* train = jobs_.TrainOf(r.job_id());
  if (train && train->learner == r.member_id()) jobs_.LearnerReady(*train, r);
  cluster_->Reply(req, mtc::v1::Ack());
}

// A report from the learner of the running train job `train` (or of the
// one that wrapped up: its final report still counts, as it names the final
// policy); else refused and false.
bool Server::FromLearner(const transport::Request& req, const Member& m, const std::string& kind,
                         const std::string& job_id, const std::string& assignment_id,
                         const TrainRun* train) {
  if (train && train->IsFinishingReport(m.id, assignment_id)) return true;
  if (RefuseStale(req, m, kind, job_id, assignment_id)) return false;
  if (!m.assignment->has_learn()) {
    Refuse(req, m.id,
           InvalidArgument(kind + " from " + m.id + ": assignment " + assignment_id +
                           " is not a learner's"));
    return false;
  }
  return true;
}

void Server::OnLearnerProgress(const transport::Request& req, const mtc::v1::LearnerProgress& p) {
  Member* m = Sender(req, p.member_id());
  if (!m) return;
  TrainRun* train = jobs_.TrainOf(p.job_id());
  if (!FromLearner(req, *m, "LearnerProgress", p.job_id(), p.assignment_id(), train)) return;
  if (train && train->learner != p.member_id() &&
      !train->IsFinishingReport(p.member_id(), p.assignment_id())) {
    members_.CountStale();
    spdlog::warn("refused LearnerProgress from {}: the learner of {} is '{}'", p.member_id(),
                 p.job_id(), train->learner);
    return ReplyStatus(req, InvalidArgument("stale LearnerProgress: " + p.member_id() +
                                            " is not the learner of " + p.job_id()));
  }
  // Paths are the server's: each reported one must be the server's own
  // name of that artifact, else nothing of the report is taken.
  std::string checkpoint, policy_file, snapshot;
  for (auto [field, value, out] :
       {std::tuple{"checkpoint_path", &p.checkpoint_path(), &checkpoint},
        std::tuple{"policy_path", &p.policy_path(), &policy_file},
        std::tuple{"snapshot_path", &p.snapshot_path(), &snapshot}}) {
    if (value->empty()) continue;
    auto path = artifacts_.LearnerReported(p.job_id(), field, *value);
    if (!path.ok()) return Refuse(req, m->id, path.status());
    *out = *path;
  }
  if (train) jobs_.LearnerProgress(*train, p, checkpoint, policy_file, snapshot);
  cluster_->Reply(req, mtc::v1::Ack());
}

// ------------------------------------------------- the workers' reports

void Server::OnWorkerProgress(const transport::Request& req, const mtc::v1::WorkerProgress& p) {
  Member* m = Reporter(req, p.member_id(), "WorkerProgress", p.job_id(), p.assignment_id());
  if (!m) return;
  // A worker borrowed for a periodic evaluation may still send the last
  // progress of its training assignment: only a training member counts.
  TrainRun* train = jobs_.TrainOf(p.job_id());
  if (train && m->assignment->has_train()) jobs_.WorkerProgress(*train, *m, p);
  cluster_->Reply(req, mtc::v1::Ack());
}

void Server::OnEvalResult(const transport::Request& req, const mtc::v1::EvalResult& r) {
  Member* m = Sender(req, r.member_id());
  if (!m) return;
  if (r.task_key().empty()) {
    return Refuse(req, m->id, InvalidArgument("EvalResult without task_key"));
  }
  if (RefuseStale(req, *m, "EvalResult", r.job_id(), r.assignment_id())) return;
  // Only a task of the member's own (evaluation) assignment is answered.
  const mtc::v1::EvalTask* task = nullptr;
  if (m->assignment->has_eval()) {
    for (const auto& t : m->assignment->eval().tasks()) {
      if (t.task_key() == r.task_key()) task = &t;
    }
  }
  if (!task) {
    return Refuse(req, m->id,
                  InvalidArgument("EvalResult from " + m->id + ": task_key '" +
                                  Printable(r.task_key()) + "' is not a task of assignment " +
                                  r.assignment_id()));
  }
  const mtc::v1::EpisodeMetrics metrics = jobs_.TaskMetrics(*task, r);
  // Stored even when the job moved on: results are keyed and idempotent.
  if (auto st = store_->PutResult(r.job_id(), r.task_key(), metrics); !st.ok()) {
    // Not acknowledged: the worker reports it again (or the task is rerun).
    log_.StoreFailed("a result of " + r.job_id(), st);
    return ReplyStatus(req, Unavailable("result not stored: " + log_.store_error()));
  }
  const bool periodic_done = jobs_.ResultStored(r.job_id(), r.task_key(), metrics);
  cluster_->Reply(req, mtc::v1::Ack());
  if (periodic_done) jobs_.CompletePeriodic();
}

// ------------------------------------------------- releases

void Server::OnRelease(const transport::Request& req, const mtc::v1::Release& r) {
  Member* m = Sender(req, r.member_id());
  if (!m) return;
  cluster_->Reply(req, mtc::v1::Ack());
  jobs_.Released(*m, r);
}

// ------------------------------------------------- content

void Server::OnFetchContent(const transport::Request& req, const mtc::v1::FetchContent& f) {
  Member* m = Reporter(req, f.member_id(), "FetchContent", f.job_id(), f.assignment_id());
  if (!m) return;
  // Only content of the member's own current assignment, as the server
  // made it: the request names it, the server's copy says where it is.
  const mtc::v1::ContentFile* file = FindContent(*m->assignment, f.kind(), f.id(), f.file());
  if (!file) {
    return Refuse(req, m->id,
                  InvalidArgument("FetchContent from " + m->id + ": " + Printable(f.kind()) +
                                  " '" + Printable(f.id()) + "' file '" + Printable(f.file()) +
                                  "' is not content of assignment " + f.assignment_id()));
  }
  auto chunk = content_.ReadChunk(*file, f.offset(), f.max_bytes());
  if (!chunk.ok()) {
    return ReplyStatus(req, Status(chunk.status().code(), Printable(f.kind()) + " '" +
                                                              Printable(f.id()) +
                                                              "': " + chunk.status().message()));
  }
  cluster_->Reply(req, *chunk);
}

void Server::OnUploadArtifact(const transport::Request& req, const mtc::v1::UploadArtifact& u) {
  Member* m = Sender(req, u.member_id());
  if (!m) return;
  // The learner of a job whose budget was met uploads its final policy
  // after its assignment was withdrawn (as with LearnerProgress).
  TrainRun* train = jobs_.TrainOf(u.job_id());
  if (!(train && train->IsFinishingReport(u.member_id(), u.assignment_id()))) {
    if (RefuseStale(req, *m, "UploadArtifact", u.job_id(), u.assignment_id())) return;
    if (!m->assignment->has_learn() || !train || train->learner != m->id) {
      return Refuse(req, m->id,
                    InvalidArgument("UploadArtifact from " + m->id +
                                    ": it is not the learner of " + Printable(u.job_id())));
    }
  }
  std::string kept_sha;
  auto reply = artifacts_.Receive(u.job_id(), u, &kept_sha);
  if (!reply.ok()) {
    // A malformed transfer is counted against the member. The server's own
    // trouble (its disk full) is not; it fails the job, naming the path, as
    // the job's checkpoints and policy could not be kept (those stored stay).
    if (reply.status().code() != StatusCode::kUnavailable) return Refuse(req, m->id, reply.status());
    ReplyStatus(req, reply.status());
    if (jobs_.TrainOf(u.job_id())) {
      jobs_.FinishJob(mtc::v1::JOB_STATE_FAILED,
                      "cannot store the learner's artifact: " + reply.status().message());
    }
    return;
  }
  if (reply->complete()) {
    // Hashed as it came: offering it to the next learner costs no re-read.
    if (auto path = artifacts_.UploadPath(u.job_id(), u.name()); path.ok()) {
      content_.Remember(*path, kept_sha);
    }
  }
  cluster_->Reply(req, *reply);
}

}  // namespace mtc::server
