#include "server/server.h"

#include "common/flags.h"

#include "common/observation_layout.h"
#include "server/model_selection.h"

#include <google/protobuf/text_format.h>
#include <google/protobuf/util/json_util.h>

#include <optional>
#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cctype>
#include <cstring>
#include <tuple>
#include <filesystem>
#include <random>

#include "report/eval_report.h"
#include "common/file_util.h"
#include "mtc/v1/learner.pb.h"

namespace mtc::server {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

namespace {

std::string Num(double v) {
  char b[40];
  std::snprintf(b, sizeof(b), "%.6g", v);
  return b;
}

// A CSV field from a peer's text: no quotes, commas or line breaks kept.
std::string CsvText(const std::string& s) {
  std::string out;
  for (char c : s) out += (c == ',' || c == '"' || c == '\n' || c == '\r') ? ' ' : c;
  return out;
}

// The "all" row of TL's periodic episodes, if any.
std::optional<mtc::v1::EvalRow> TlReference(const std::vector<mtc::v1::EpisodeMetrics>& results) {
  std::vector<mtc::v1::EpisodeMetrics> tl;
  for (const auto& m : results) {
    if (m.method() == kPeriodicTlMethod) tl.push_back(m);
  }
  for (const auto& r : AggregateRows(tl)) {
    if (r.subset() == "all" && r.episodes() > 0) return r;
  }
  return std::nullopt;
}

// Names of TrainSpec/EvalSpec.env checked at submission (the worker checks
// the numbers again with the rest of the config).
Status ValidateEnvNames(const mtc::v1::EnvConfig& env) {
  if (!env.rules().empty() && env.rules() != "mtc" && env.rules() != "paper") {
    return InvalidArgument("env.rules: unknown rule set '" + env.rules() + "' (want mtc|paper)");
  }
  if (ObservationDimOf(env.observation()) < 0) {
    return InvalidArgument("env.observation: unknown observation '" + env.observation() +
                           "' (want paper|conflict)");
  }
  if (!env.safety().empty() && env.safety() != "off" && env.safety() != "shield") {
    return InvalidArgument("env.safety: unknown safety layer '" + env.safety() +
                           "' (want off|shield)");
  }
  if (env.has_shield_margin_s() &&
      !(env.shield_margin_s() >= 0 && std::isfinite(env.shield_margin_s()))) {
    return InvalidArgument("env.shield_margin_s must be a finite number >= 0 (got " +
                           std::to_string(env.shield_margin_s()) + ")");
  }
  if (!env.learning_reward().empty() && env.learning_reward() != "global" &&
      env.learning_reward() != "local") {
    return InvalidArgument("env.learning_reward: unknown '" + env.learning_reward() +
                           "' (want global|local)");
  }
  return Status::Ok();
}

}  // namespace

Server::Server(ServerOptions options, ScenarioResolver resolver)
    : options_(std::move(options)),
      resolver_(std::move(resolver)),
      members_(RandomHex(8), options_.heartbeat_interval, options_.liveness),
      artifacts_(options_.home, options_.policy_dirs) {}

Server::~Server() {
  if (home_lock_fd_ >= 0) close(home_lock_fd_);
}

Status Server::LockHome() {
  if (home_lock_fd_ >= 0) return Status::Ok();
  std::error_code mk;
  fs::create_directories(options_.home, mk);
  if (mk) return Unavailable("cannot create MTC_HOME " + options_.home + ": " + mk.message());
  const std::string path = (fs::path(options_.home) / "server.lock").string();
  int fd = open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) return Unavailable("cannot open " + path + ": " + std::strerror(errno));
  if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    char buf[32] = {0};
    const ssize_t n = pread(fd, buf, sizeof(buf) - 1, 0);
    close(fd);
    const std::string pid = n > 0 ? std::string(buf, static_cast<size_t>(n)) : "";
    if (err == EWOULDBLOCK) {
      return FailedPrecondition("MTC_HOME " + options_.home +
                                " is in use by another mtc-server (pid " +
                                (pid.empty() ? "unknown" : pid.substr(0, pid.find('\n'))) +
                                ", holding " + path + "): one server per home");
    }
    return Unavailable("cannot lock " + path + ": " + std::strerror(err));
  }
  const std::string pid = std::to_string(getpid()) + "\n";
  if (ftruncate(fd, 0) != 0 || pwrite(fd, pid.data(), pid.size(), 0) < 0) {
    spdlog::warn("cannot write the pid into {}: {}", path, std::strerror(errno));
  }
  home_lock_fd_ = fd;
  return Status::Ok();
}

Status Server::Init() {
  std::error_code ec;
  fs::create_directories(options_.home, ec);
  if (ec) return Unavailable("cannot create MTC_HOME " + options_.home + ": " + ec.message());
  MTC_RETURN_IF_ERROR(LockHome());
  auto store = JobStore::Open((fs::path(options_.home) / "jobs.sqlite").string(),
                              options_.init_store);
  if (!store.ok()) return store.status();
  store_ = std::move(store).value();
  artifacts_.set_store(store_.get());
  // A random id of this home, made once: learners keep a job's files under
  // it (LearnWork.storage_key), so that job ids of different servers never
  // meet in one learner's home.
  {
    const std::string path = (fs::path(options_.home) / "home-id").string();
    auto id = ReadFile(path);
    std::string v = id.ok() ? *id : "";
    while (!v.empty() && std::isspace(static_cast<unsigned char>(v.back()))) v.pop_back();
    if (v.size() != 16 || v.find_first_not_of("0123456789abcdef") != std::string::npos) {
      v = RandomHex(8);
      MTC_RETURN_IF_ERROR(WriteFileAtomic(path, v + "\n"));
    }
    home_id_ = v;
  }
  // CURVE (common/security.h): both APIs check their own allow-list.
  transport::SocketSecurity client_sec = options_.curve, cluster_sec = options_.curve;
  client_sec.zap_domain = transport::kClientsDomain;
  cluster_sec.zap_domain = transport::kMembersDomain;
  if (options_.curve.curve()) {
    auto zap = transport::ZapHandler::Start(ctx_);
    if (!zap.ok()) return zap.status();
    zap_ = std::move(zap).value();
    zap_->Allow(transport::kClientsDomain, options_.allowed_clients);
    zap_->Allow(transport::kMembersDomain, options_.allowed_members);
  }
  client_ = std::make_unique<transport::RouterServer>(ctx_, options_.client_endpoint, "client-api",
                                                      transport::kDefaultHwm, client_sec);
  MTC_RETURN_IF_ERROR(client_->status());
  // Members ask one request at a time per socket; a low high-water mark
  // bounds what a member that sends FetchContent requests without reading
  // the replies (1 MiB each) can make the server hold: 64 per connection.
  cluster_ = std::make_unique<transport::RouterServer>(
      ctx_, options_.cluster_endpoint, "cluster-api", kClusterHwm, cluster_sec);
  MTC_RETURN_IF_ERROR(cluster_->status());
  client_endpoint_ = client_->endpoint();
  cluster_endpoint_ = cluster_->endpoint();
  std::string json = "{\"client\":\"" + client_endpoint_ + "\",\"cluster\":\"" + cluster_endpoint_ +
                     "\",\"pid\":" + std::to_string(getpid()) + ",\"incarnation\":\"" +
                     members_.incarnation() + "\",\"curve_server_key\":\"" +
                     options_.curve.keys.public_key + "\"}\n";
  MTC_RETURN_IF_ERROR(WriteFileAtomic((fs::path(options_.home) / "server.json").string(), json));
  // Jobs that were running when the server stopped are queued again at the
  // front: the scheduler resumes them (train from the last checkpoint, eval
  // keeping the results already stored).
  for (auto& job : store_->ActiveJobs()) {
    if (job.state() == mtc::v1::JOB_STATE_RUNNING) {
      job.set_state(mtc::v1::JOB_STATE_QUEUED);
      if (auto st = store_->UpdateJob(job); !st.ok()) StoreFailed("the state of " + job.job_id(), st);
      Event(job.job_id(), "server restarted: job will resume");
    }
  }
  spdlog::info("mtc-server: client API {}, cluster API {}, home {}", client_endpoint_,
               cluster_endpoint_, options_.home);
  return Status::Ok();
}

void Server::Run(const std::atomic<bool>* stop) {
  while (!*stop) RunOnce(50ms);
}

void Server::RunOnce(std::chrono::milliseconds timeout) {
  zmq::pollitem_t items[] = {{client_->socket().handle(), 0, ZMQ_POLLIN, 0},
                             {cluster_->socket().handle(), 0, ZMQ_POLLIN, 0}};
  try {
    zmq::poll(items, 2, timeout);
  } catch (const zmq::error_t&) {
    return;
  }
  // Cluster first: heartbeats keep members alive under client load.
  for (int i = 0; i < 256; ++i) {
    auto req = cluster_->Receive(0ms);
    if (!req) break;
    HandleCluster(*req);
  }
  for (int i = 0; i < 64; ++i) {
    auto req = client_->Receive(0ms);
    if (!req) break;
    HandleClient(*req);
  }
  // A local child that exited is dead now: no need to wait for its heartbeats
  // (supervised children register under their supervisor name).
  for (const auto& [name, how] : supervisor_.Poll()) {
    Member* m = members_.Find(name);
    if (!m) continue;
    MemberLost(*m, "process exited: " + how);
    members_.Erase(name);
  }
  ExpireMembers();
  Schedule();
  UpdateLeases();
}

void Server::UpdateLeases() {
  if (!train_ || train_->learner.empty()) return;
  Member* learner = members_.Find(train_->learner);
  if (!learner || !learner->assignment || !learner->assignment->has_learn()) return;
  auto* learn = learner->assignment->mutable_learn();
  google::protobuf::RepeatedPtrField<mtc::v1::WorkerLease> want;
  for (const auto& [id, m] : members_.all()) {
    if (m.role == mtc::v1::MEMBER_ROLE_WORKER && m.assignment &&
        m.assignment->job_id() == train_->job_id && m.assignment->has_train()) {
      auto* l = want.Add();
      l->set_member_id(id);
      l->set_assignment_id(m.assignment->assignment_id());
    }
  }
  bool same = want.size() == learn->leases_size();
  for (int i = 0; same && i < want.size(); ++i) {
    same = want[i].member_id() == learn->leases(i).member_id() &&
           want[i].assignment_id() == learn->leases(i).assignment_id();
  }
  if (!same) *learn->mutable_leases() = std::move(want);
}

bool Server::LeaseVisible(const Member& m) const {
  if (!m.assignment || !m.assignment->has_train() || !train_ ||
      train_->job_id != m.assignment->job_id()) {
    return true;
  }
  const Member* learner = members_.Find(train_->learner);
  return !learner || learner->last_heartbeat > m.assigned_at;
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
  if (JobRun* r = running(); r && m.assignment && r->job_id == m.assignment->job_id() && r->job_id == job_id) {
    const uint64_t n = ++r->stale_events;
    if (n <= 20 || n % 100 == 0) Event(job_id, check.message);
  }
  cluster_->ReplyError(req, mtc::v1::ERROR_CODE_INVALID_ARGUMENT, check.message);
  return true;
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

void Server::Event(const std::string& job_id, const std::string& message,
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

void Server::StoreFailed(const std::string& what, const Status& st) {
  const bool first = store_error_.empty();
  store_error_ = "cannot write " + what + " into " +
                 (fs::path(options_.home) / "jobs.sqlite").string() + ": " + st.message();
  if (first) {
    spdlog::error("job store: {}; scheduling stops and submissions are refused until writes "
                  "succeed again (retried every second)",
                  store_error_);
  }
  next_store_retry_ = Clock::now() + 1s;
}

bool Server::RetryStore() {
  if (store_error_.empty()) return true;
  if (Clock::now() < next_store_retry_) return false;
  next_store_retry_ = Clock::now() + 1s;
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

StatusOr<mtc::v1::JobStatus> Server::JobOf(const std::string& job_id) const {
  auto it = pending_final_.find(job_id);
  StatusOr<mtc::v1::JobStatus> job = it != pending_final_.end()
                                         ? StatusOr<mtc::v1::JobStatus>(it->second)
                                         : store_->GetJob(job_id);
  if (auto d = metrics_rows_dropped_.find(job_id); job.ok() && d != metrics_rows_dropped_.end()) {
    job->set_metrics_rows_dropped(std::max(job->metrics_rows_dropped(), d->second));
  }
  return job;
}

// ------------------------------------------------------------------ client API

Status Server::ValidateSubmit(const mtc::v1::SubmitJob& submit) const {
  auto check_pen = [](const google::protobuf::RepeatedField<double>& ps) -> Status {
    for (double p : ps) {
      if (!(p >= 0.0 && p <= 1.0)) {
        return InvalidArgument("penetration " + std::to_string(p) + " is outside [0, 1]");
      }
    }
    return Status::Ok();
  };
  // Bounds on what a client may ask for (names are printed by `mtc list`).
  auto check_name = [](const std::string& name) -> Status {
    if (name.size() > 200) {
      return InvalidArgument("name is " + std::to_string(name.size()) +
                             " bytes long (at most 200)");
    }
    for (unsigned char c : name) {
      if (c < 0x20 || c == 0x7f) return InvalidArgument("name contains a control character");
    }
    return Status::Ok();
  };
  if (submit.has_train()) {
    const auto& t = submit.train();
    MTC_RETURN_IF_ERROR(check_name(t.name()));
    bool any_rv = t.penetrations_size() == 0;  // empty: 100 % RV
    for (double p : t.penetrations()) any_rv |= p > 0;
    if (!any_rv) {
      return InvalidArgument(
          "penetrations: at least one must be above 0 (without RVs there is no transition to "
          "learn from, and a budget of updates is never reached)");
    }
    if (t.sac().hidden_size() > 8) return InvalidArgument("sac.hidden: at most 8 layers");
    for (uint32_t h : t.sac().hidden()) {
      if (h == 0 || h > 4096) {
        return InvalidArgument("sac.hidden: layer size " + std::to_string(h) +
                               " is outside [1, 4096]");
      }
    }
    // The learner's memory, estimated before anything is started: actor
    // (weights + 2 Adam moments), two critics and their targets (+ Adam), the
    // replay (two observations, action, reward, done per transition), and
    // the batch. Refused above kMaxLearnerBytes, naming the estimate.
    {
      const double obs = t.sac().obs_dim() ? t.sac().obs_dim()
                                           : std::max(1, ObservationDimOf(t.env().observation()));
      const double act = t.sac().act_dim() ? t.sac().act_dim() : 1;
      std::vector<double> hidden(t.sac().hidden().begin(), t.sac().hidden().end());
      if (hidden.empty()) hidden = {256, 256};
      auto params = [&](double in, double out) {
        double p = 0, prev = in;
        for (double h : hidden) {
          p += (prev + 1) * h;
          prev = h;
        }
        return p + (prev + 1) * out;
      };
      const double replay = t.sac().replay_capacity() ? double(t.sac().replay_capacity()) : 1e6;
      const double batch = t.sac().batch_size() ? t.sac().batch_size() : 256;
      const double widest = *std::max_element(hidden.begin(), hidden.end());
      const double bytes = 4.0 * (3 * params(obs, 2 * act) + 2 * 5 * params(obs + act, 1) +
                                  replay * (2 * obs + act + 3) + 8 * batch * std::max(widest, obs));
      constexpr double kMaxLearnerBytes = 8.0 * (1ull << 30);
      if (bytes > kMaxLearnerBytes) {
        char msg[256];
        std::snprintf(msg, sizeof(msg),
                      "sac: the learner would need about %.1f GiB (networks %s, replay_capacity "
                      "%.0f, batch_size %.0f), more than the %.0f GiB a job may use",
                      bytes / (1ull << 30), "of sac.hidden", replay, batch,
                      kMaxLearnerBytes / (1ull << 30));
        return InvalidArgument(msg);
      }
      if (t.sac().batch_size() > 65536) return InvalidArgument("sac.batch_size: at most 65536");
      if (t.sac().obs_dim() > 4096) return InvalidArgument("sac.obs_dim: at most 4096");
      if (t.sac().act_dim() > 16) return InvalidArgument("sac.act_dim: at most 16");
    }
    if (t.workers() > 1024) return InvalidArgument("workers: at most 1024");
    if (t.episode_steps() > 1000000) return InvalidArgument("episode_steps: at most 1000000");
    if (t.max_wall_s() > 30 * 86400.0) {
      return InvalidArgument("max_wall_s: at most 30 days (2592000 s)");
    }
    if (t.max_updates() > (1ull << 40) || t.max_env_steps() > (1ull << 40)) {
      return InvalidArgument("max_updates and max_env_steps must be at most 2^40");
    }
    if (t.max_updates() == 0 && t.max_env_steps() == 0 && t.max_wall_s() <= 0) {
      return InvalidArgument("train spec needs a budget: max_updates, max_env_steps or max_wall_s");
    }
    MTC_RETURN_IF_ERROR(check_pen(t.penetrations()));
    if (t.max_wall_s() < 0) return InvalidArgument("max_wall_s must not be negative");
    MTC_RETURN_IF_ERROR(ValidateEnvNames(t.env()));
    const int dim = ObservationDimOf(t.env().observation());
    if (t.sac().obs_dim() != 0 && t.sac().obs_dim() != static_cast<uint32_t>(dim)) {
      return InvalidArgument("sac.obs_dim " + std::to_string(t.sac().obs_dim()) +
                             " does not match env.observation '" +
                             (t.env().observation().empty() ? "paper" : t.env().observation()) +
                             "' (" + std::to_string(dim) + " floats)");
    }
    if (!t.init_from().empty()) {
      // A fine-tune goes on with the checkpoint's networks and SAC settings:
      // the observation must be the one they were trained on.
      auto cp = artifacts_.InitCheckpoint(t.init_from(), nullptr);
      if (!cp.ok()) return cp.status();
      const std::string obs = t.env().observation().empty() ? "paper" : t.env().observation();
      if (cp->config().obs_dim() != static_cast<uint32_t>(dim)) {
        return InvalidArgument("init_from " + t.init_from() + " was trained on " +
                               std::to_string(cp->config().obs_dim()) +
                               "-float observations (its checkpoint's sac.obs_dim), but "
                               "env.observation '" + obs + "' gives " + std::to_string(dim));
      }
      auto sizes = [](const google::protobuf::RepeatedField<uint32_t>& h) {
        std::string out = "[";
        for (uint32_t v : h) {
          if (out.size() > 1) out += ',';
          out += std::to_string(v);
        }
        out += ']';
        return out;
      };
      if (t.sac().hidden_size() > 0 && sizes(t.sac().hidden()) != sizes(cp->config().hidden())) {
        return InvalidArgument("sac.hidden " + sizes(t.sac().hidden()) + " differs from init_from " +
                               t.init_from() + "'s " + sizes(cp->config().hidden()));
      }
      // Every other sac field the spec sets must equal the checkpoint's.
      const auto* refl = t.sac().GetReflection();
      std::vector<const google::protobuf::FieldDescriptor*> set;
      refl->ListFields(t.sac(), &set);
      for (const auto* f : set) {
        if (f->name() == "hidden" || f->name() == "obs_dim") continue;
        std::string a, b;
        google::protobuf::TextFormat::PrintFieldValueToString(t.sac(), f, -1, &a);
        google::protobuf::TextFormat::PrintFieldValueToString(cp->config(), f, -1, &b);
        if (a != b) {
          return InvalidArgument("sac." + f->name() + " " + a + " differs from init_from " +
                                 t.init_from() + "'s " + b +
                                 ": a fine-tune takes its SAC settings from the checkpoint");
        }
      }
    }
    if (auto sc = resolver_(t.scenarios()); !sc.ok()) {
      return Status(sc.status().code(), "scenarios: " + sc.status().message());
    }
    if (t.eval_every_updates() > 0) {
      if (auto sc = resolver_(PeriodicSelector(t)); !sc.ok()) {
        return Status(sc.status().code(), "eval_scenarios: " + sc.status().message());
      }
    }
    return Status::Ok();
  }
  if (submit.has_eval()) {
    const auto& e = submit.eval();
    MTC_RETURN_IF_ERROR(check_name(e.name()));
    if (e.methods_size() == 0) return InvalidArgument("eval spec needs at least one method");
    if (e.methods_size() > 64) return InvalidArgument("eval spec: at most 64 methods");
    for (const auto& m : e.methods()) {
      if (m.empty()) return InvalidArgument("eval spec has an empty method");
      if (m.size() > 4096) return InvalidArgument("eval spec: a method of more than 4096 bytes");
    }
    MTC_RETURN_IF_ERROR(check_pen(e.penetrations()));
    if (e.repeats() > 100) return InvalidArgument("repeats must be at most 100");
    if (e.workers() > 1024) return InvalidArgument("workers: at most 1024");
    if (e.horizon_steps() > 1000000) return InvalidArgument("horizon_steps too large");
    MTC_RETURN_IF_ERROR(ValidateEnvNames(e.env()));
    for (int i = 0; i < e.methods_size(); ++i) {
      auto p = artifacts_.ResolvePolicy(e.methods(i));
      if (!p.ok()) {
        return Status(p.status().code(),
                      "methods[" + std::to_string(i) + "]: " + p.status().message());
      }
      if (p->path.empty()) continue;
      // A policy runs under the rules and observation it was trained with.
      const mtc::v1::PolicyWeights& rec = p->record;
      const std::string obs = rec.observation().empty() && rec.obs_dim() == 60
                                  ? "paper"
                                  : rec.observation();
      if (!e.env().observation().empty() && !obs.empty() && obs != e.env().observation()) {
        return InvalidArgument("methods[" + std::to_string(i) + "]: policy " + e.methods(i) +
                               " was trained with observation '" + obs +
                               "', env.observation asks for '" + e.env().observation() + "'");
      }
      const std::string safety = rec.safety().empty() ? "off" : rec.safety();
      if (!e.env().safety().empty() && e.env().safety() != safety) {
        return InvalidArgument("methods[" + std::to_string(i) + "]: policy " + e.methods(i) +
                               " was trained with safety '" + safety +
                               "', env.safety asks for '" + e.env().safety() + "'");
      }
      if (!e.env().rules().empty() && !rec.rules().empty() && rec.rules() != e.env().rules()) {
        return InvalidArgument("methods[" + std::to_string(i) + "]: policy " + e.methods(i) +
                               " was trained with rules '" + rec.rules() +
                               "', env.rules asks for '" + e.env().rules() + "'");
      }
    }
    mtc::v1::ScenarioSelector sel = e.scenarios();
    if (sel.ids_size() == 0 && sel.split().empty()) sel.set_split("test");
    if (auto sc = resolver_(sel); !sc.ok()) {
      return Status(sc.status().code(), "scenarios: " + sc.status().message());
    }
    return Status::Ok();
  }
  return InvalidArgument("SubmitJob carries neither a train nor an eval spec");
}

void Server::HandleClient(const transport::Request& req) {
  // One handler per request type (server/client_api.cc), through a typed
  // route table: each unpacks its own message and returns its reply or a
  // Status that names what was wrong.
  static const ClientRoutes routes = MakeClientRoutes();
  const auto& type = req.envelope.payload_type();
  auto it = routes.find(type);
  if (it == routes.end()) {
    return client_->ReplyError(req, mtc::v1::ERROR_CODE_UNKNOWN_TYPE,
                               "the client API does not serve '" + type + "'");
  }
  auto reply = it->second(*this, req.envelope);
  if (!reply.ok()) {
    return client_->ReplyError(req, transport::ErrorCodeFromStatus(reply.status()),
                               reply.status().message());
  }
  client_->Reply(req, **reply);
}

// ----------------------------------------------------------------- cluster API

void Server::HandleCluster(const transport::Request& req) {
  const auto& type = req.envelope.payload_type();
  const auto now = Clock::now();
  mtc::v1::Ack ack;
  auto bad = [&](const Status& st) {
    cluster_->ReplyError(req, transport::ErrorCodeFromStatus(st), st.message());
  };
  if (type == "mtc.v1.Register") {
    mtc::v1::Register r;
    if (auto st = transport::Unpack(req.envelope, &r); !st.ok()) return bad(st);
    auto registered = members_.Register(r, now);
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
    return cluster_->Reply(req, reply);
  }
  if (type == "mtc.v1.Heartbeat") {
    mtc::v1::Heartbeat hb;
    if (auto st = transport::Unpack(req.envelope, &hb); !st.ok()) return bad(st);
    mtc::v1::HeartbeatReply reply;
    if (!members_.Find(hb.member_id())) {
      reply.set_unknown_member(true);
      return cluster_->Reply(req, reply);
    }
    Member* m = Authenticate(req, type, hb.member_id());
    if (!m) return;
    m->last_seen = m->last_heartbeat = now;
    if (m->assignment && LeaseVisible(*m)) {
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
    return cluster_->Reply(req, reply);
  }
  // Reports: only from known members carrying their session token, only for
  // their current assignment (checked per type below).
  auto member_of = [&](const std::string& id) -> Member* {
    Member* m = Authenticate(req, type, id);
    if (m) m->last_seen = now;
    return m;
  };
  // The running train or eval job, when a report names it (set per type).
  TrainRun* train = nullptr;
  EvalRun* eval = nullptr;
  if (type == "mtc.v1.LearnerReady") {
    mtc::v1::LearnerReady r;
    if (auto st = transport::Unpack(req.envelope, &r); !st.ok()) return bad(st);
    Member* m = member_of(r.member_id());
    if (!m) return;
    if (RefuseStale(req, *m, "LearnerReady", r.job_id(), r.assignment_id())) return;
    if (!m->assignment->has_learn()) {
      return Refuse(req, m->id,
                    InvalidArgument("LearnerReady from " + m->id + ": assignment " +
                                    r.assignment_id() + " is not a learner's"));
    }
    train = TrainOf(r.job_id());
    if (train && train->learner == r.member_id()) {
      train->endpoints = r.endpoints();
      train->learner_ready = true;
      Event(r.job_id(),
            "learner " + r.member_id() + " ready at " + Printable(r.endpoints().transitions()) +
                (r.resumed_from().empty()
                     ? std::string(" (fresh)")
                     : " (resumed at update " + std::to_string(r.resumed_from_updates()) +
                           " from " + Printable(r.resumed_from()) + ")"));
      // Workers of an earlier learner incarnation follow the new endpoints
      // under a new assignment (lease); their step counts so far are kept.
      for (auto& [id, w] : members_.all()) {
        if (w.role == mtc::v1::MEMBER_ROLE_WORKER && w.assignment &&
            w.assignment->job_id() == r.job_id() && w.assignment->has_train()) {
          *w.assignment->mutable_train()->mutable_learner() = r.endpoints();
          w.assignment->set_assignment_id(members_.NewAssignmentId());
          w.assigned_at = now;
          train->env_steps_done += w.env_steps;
          w.env_steps = w.episodes = w.transitions = 0;
        }
      }
    }
    return cluster_->Reply(req, ack);
  }
  if (type == "mtc.v1.LearnerProgress") {
    mtc::v1::LearnerProgress p;
    if (auto st = transport::Unpack(req.envelope, &p); !st.ok()) return bad(st);
    Member* m = member_of(p.member_id());
    if (!m) return;
    // The final report of a learner whose assignment was withdrawn because
    // the budget was met still counts (it names the final policy).
    train = TrainOf(p.job_id());
    const bool finishing_report = train && train->finishing &&
                                  !train->finishing_assignment.empty() &&
                                  p.assignment_id() == train->finishing_assignment &&
                                  p.member_id() == train->finishing_learner;
    if (!finishing_report) {
      if (RefuseStale(req, *m, "LearnerProgress", p.job_id(), p.assignment_id())) return;
      if (!m->assignment->has_learn()) {
        return Refuse(req, m->id,
                      InvalidArgument("LearnerProgress from " + m->id + ": assignment " +
                                      p.assignment_id() + " is not a learner's"));
      }
    }
    if (train && train->learner != p.member_id() && !finishing_report) {
      members_.CountStale();
      spdlog::warn("refused LearnerProgress from {}: the learner of {} is '{}'", p.member_id(),
                   p.job_id(), train->learner);
      return bad(InvalidArgument("stale LearnerProgress: " + p.member_id() +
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
    if (train) {
      for (auto [name, path] : {std::pair{"checkpoint", &checkpoint}, std::pair{"policy", &policy_file}}) {
        if (path->empty()) continue;
        if (auto st = store_->PutArtifact(p.job_id(), name, *path); !st.ok()) {
          StoreFailed(std::string("the ") + name + " artifact of " + p.job_id(), st);
        }
      }
      if (!snapshot.empty() && snapshot != train->newest_snapshot &&
          !train->eval_scenarios.empty()) {
        train->newest_snapshot = snapshot;
        train->newest_snapshot_updates = SnapshotUpdates(snapshot);
        MaybeStartPeriodic();
      }
      train->updates = p.metrics().updates();
      train->updates_per_s = p.metrics().updates_per_s();
      auto job = store_->GetJob(p.job_id());
      if (job.ok()) {
        const double elapsed = std::chrono::duration<double>(now - train->started).count();
        const auto tp = TrainProgressOf(job->train(), train->updates, JobEnvSteps(), elapsed,
                                        train->updates_per_s);
        const double progress = tp.progress, eta = tp.eta_s;
        job->set_progress(progress);
        if (auto st = store_->UpdateJob(*job); !st.ok()) StoreFailed("progress of " + p.job_id(), st);
        mtc::v1::JobEvent e;
        e.set_updates(train->updates);
        e.set_env_steps(JobEnvSteps());
        e.set_updates_per_s(train->updates_per_s);
        e.set_eta_s(std::max(0.0, eta));
        e.set_progress(progress);
        e.set_episode_return(p.metrics().mean_reward());
        char msg[256];
        std::snprintf(msg, sizeof(msg),
                      "updates %llu, env steps %llu, %.1f updates/s, replay %llu, critic loss "
                      "%.4g, alpha %.3g, mean Q %.3g, lag %.2f, stale batches %llu",
                      static_cast<unsigned long long>(train->updates),
                      static_cast<unsigned long long>(JobEnvSteps()), train->updates_per_s,
                      static_cast<unsigned long long>(p.metrics().replay_size()),
                      p.metrics().critic_loss(), p.metrics().alpha(), p.metrics().mean_q(),
                      p.metrics().mean_policy_lag(),
                      static_cast<unsigned long long>(p.metrics().stale_batches()));
        Event(p.job_id(), msg, e);
        const auto& lm = p.metrics();
        MetricsRow(p.job_id(), {{"kind", "learner"},
                                {"unix_ms", std::to_string(transport::NowUnixMs())},
                                {"wall_s", Num(elapsed)},
                                {"updates", std::to_string(train->updates)},
                                {"env_steps", std::to_string(JobEnvSteps())},
                                {"updates_per_s", Num(train->updates_per_s)},
                                {"critic_loss", Num(lm.critic_loss())},
                                {"actor_loss", Num(lm.actor_loss())},
                                {"alpha", Num(lm.alpha())},
                                {"mean_q", Num(lm.mean_q())},
                                {"policy_lag", Num(lm.mean_policy_lag())},
                                {"replay_size", std::to_string(lm.replay_size())},
                                {"dropped", std::to_string(lm.dropped())}});
      }
    }
    return cluster_->Reply(req, ack);
  }
  if (type == "mtc.v1.WorkerProgress") {
    mtc::v1::WorkerProgress p;
    if (auto st = transport::Unpack(req.envelope, &p); !st.ok()) return bad(st);
    Member* m = member_of(p.member_id());
    if (!m) return;
    if (RefuseStale(req, *m, "WorkerProgress", p.job_id(), p.assignment_id())) return;
    // A worker borrowed for a periodic evaluation may still send the last
    // progress of its training assignment: only a training member counts.
    train = TrainOf(p.job_id());
    if (train && m->assignment->has_train()) {
      m->env_steps = p.env_steps();
      m->transitions = p.transitions();
      // Periodic reports only move the step count; an event per finished episode.
      if (p.episodes() == m->episodes) return cluster_->Reply(req, ack);
      m->episodes = p.episodes();
      mtc::v1::JobEvent e;
      e.set_env_steps(JobEnvSteps());
      e.set_updates(train->updates);
      e.set_episode_return(p.last_episode_return());
      e.set_collisions(p.collisions());
      char msg[200];
      std::snprintf(msg, sizeof(msg), "worker %s: episode %llu done, return %.2f, collisions %u",
                    p.member_id().c_str(), static_cast<unsigned long long>(p.episodes()),
                    p.last_episode_return(), p.collisions());
      Event(p.job_id(), msg, e);
      std::map<std::string, std::string> row{
          {"kind", "episode"},
          {"unix_ms", std::to_string(transport::NowUnixMs())},
          {"wall_s", Num(std::chrono::duration<double>(now - train->started).count())},
          {"updates", std::to_string(train->updates)},
          {"env_steps", std::to_string(JobEnvSteps())},
          {"worker", CsvText(p.member_id())},
          {"return", Num(p.last_episode_return())},
          {"collisions", std::to_string(p.collisions())},
          {"method", "train"}};
      // The episode's figures only for a scenario of this job (the id is the
      // worker's word; the category is the server's own).
      const ResolvedScenario* scen = nullptr;
      if (p.has_last_episode()) {
        for (const auto& s : train->scenarios) {
          if (s.id == p.last_episode().scenario_id()) scen = &s;
        }
        if (!scen) {
          spdlog::debug("WorkerProgress from {}: scenario '{}' is not of {}: no episode figures",
                        p.member_id(), Printable(p.last_episode().scenario_id()), p.job_id());
        }
      }
      if (scen) {
        const auto& em = p.last_episode();
        row["scenario_id"] = CsvText(scen->id);
        row["category"] = CategoryName(scen->category);
        if (em.demand_veh_h() > 0) row["demand_veh_h"] = std::to_string(em.demand_veh_h());
        row["penetration"] = Num(em.penetration());
        row["steps"] = std::to_string(em.steps());
        if (em.steps() > 0) row["return_per_step"] = Num(p.last_episode_return() / em.steps());
        row["throughput_e3"] = Num(em.throughput_rate() * 1e3);
        row["avg_wait_s"] = Num(em.avg_wait_s());
        row["collisions_per_1000"] = Num(em.collisions_per_1000());
        row["rv_collisions_per_1000"] = Num(em.rv_collisions_per_1000());
        row["arrivals"] = std::to_string(em.arrived());
      }
      MetricsRow(p.job_id(), row);
    }
    return cluster_->Reply(req, ack);
  }
  if (type == "mtc.v1.EvalResult") {
    mtc::v1::EvalResult r;
    if (auto st = transport::Unpack(req.envelope, &r); !st.ok()) return bad(st);
    Member* m = member_of(r.member_id());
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
    mtc::v1::EpisodeMetrics metrics = r.metrics();
    // What was run is the task's, not the report's.
    metrics.set_scenario_id(task->scenario_id());
    metrics.set_penetration(task->penetration());
    metrics.set_seed(task->seed());
    metrics.set_method(task->method());
    if (IsPeriodicKey(r.task_key())) {
      metrics.set_method("policy@" + std::to_string(PeriodicUpdates(r.task_key())));
    } else if (IsPeriodicTlKey(r.task_key())) {
      metrics.set_method(kPeriodicTlMethod);
    } else if ((eval = EvalOf(r.job_id())) != nullptr) {
      for (const auto& t : eval->tasks) {
        if (t.task.task_key() == r.task_key() && !t.label.empty()) metrics.set_method(t.label);
      }
    }
    // Stored even when the job moved on: results are keyed and idempotent.
    auto st = store_->PutResult(r.job_id(), r.task_key(), metrics);
    if (!st.ok()) {
      // Not acknowledged: the worker reports it again (or the task is rerun).
      StoreFailed("a result of " + r.job_id(), st);
      return bad(Unavailable("result not stored: " + store_error_));
    }
    train = TrainOf(r.job_id());
    eval = EvalOf(r.job_id());
    if (train && (IsPeriodicKey(r.task_key()) || IsPeriodicTlKey(r.task_key()))) {
      bool all_done = !train->periodic.empty();
      for (auto& t : train->periodic) {
        if (t.task.task_key() == r.task_key()) t.done = true;
        all_done &= t.done;
      }
      cluster_->Reply(req, ack);
      if (all_done) CompletePeriodic();
      return;
    }
    if (eval) {
      size_t done = 0;
      for (auto& t : eval->tasks) {
        if (t.task.task_key() == r.task_key()) t.done = true;
        done += t.done;
      }
      auto job = store_->GetJob(r.job_id());
      if (job.ok()) {
        job->set_progress(double(done) / eval->tasks.size());
        if (auto w = store_->UpdateJob(*job); !w.ok()) StoreFailed("progress of " + r.job_id(), w);
      }
      mtc::v1::JobEvent e;
      e.set_progress(double(done) / eval->tasks.size());
      e.set_collisions(metrics.collisions());
      char msg[300];
      std::snprintf(msg, sizeof(msg), "%zu/%zu episodes: %s %s rv=%.0f%% seed %llu: %s", done,
                    eval->tasks.size(), metrics.scenario_id().c_str(), metrics.method().c_str(),
                    metrics.penetration() * 100, static_cast<unsigned long long>(metrics.seed()),
                    metrics.failed() ? ("failed: " + Printable(metrics.error())).c_str() : "ok");
      Event(r.job_id(), msg, e);
    }
    return cluster_->Reply(req, ack);
  }
  if (type == "mtc.v1.Release") {
    mtc::v1::Release r;
    if (auto st = transport::Unpack(req.envelope, &r); !st.ok()) return bad(st);
    Member* m = member_of(r.member_id());
    if (!m) return;
    cluster_->Reply(req, ack);
    train = TrainOf(r.job_id());
    eval = EvalOf(r.job_id());
    if (train && train->finishing && !train->finishing_assignment.empty() &&
        r.assignment_id() == train->finishing_assignment && r.member_id() == train->finishing_learner) {
      // The learner wrapped up after the server's budget was reached.
      if (r.failed()) return FinishJob(mtc::v1::JOB_STATE_FAILED, "learner failed: " + r.reason());
      return TrainingDone();
    }
    if (!m->assignment || m->assignment->assignment_id() != r.assignment_id()) return;  // stale
    mtc::v1::Assignment a = *m->assignment;
    m->assignment.reset();
    if (!train && !eval) return;
    if (a.has_learn() && train) {
      train->learner.clear();
      train->learner_ready = false;
      if (!r.failed()) {
        TrainingDone();
      } else if (++train->learner_restarts > options_.max_learner_restarts) {
        FinishJob(mtc::v1::JOB_STATE_FAILED, "learner failed: " + r.reason());
      } else {
        Event(r.job_id(), "learner failed (" + r.reason() + "); restarting from last checkpoint");
      }
    } else if (a.has_train() && train) {
      train->env_steps_done += m->env_steps;
      m->env_steps = 0;
      if (r.failed()) {
        Event(r.job_id(), "worker " + r.member_id() + " failed: " + r.reason());
        size_t pool = std::max<size_t>(1, a.train().spec().workers());
        if (++train->worker_failures > options_.max_task_attempts * pool) {
          FinishJob(mtc::v1::JOB_STATE_FAILED, "workers keep failing: " + r.reason());
        }
      }
    } else if (a.has_eval() && train) {
      // A periodic evaluation task: retried, then given up (the training
      // job goes on; the evaluation reports the episodes it has).
      bool all_done = !train->periodic.empty();
      for (auto& t : train->periodic) {
        for (const auto& at : a.eval().tasks()) {
          if (t.task.task_key() != at.task_key()) continue;
          t.member.clear();
          if (r.failed() && !t.done && ++t.attempts >= options_.max_task_attempts) {
            Event(r.job_id(),
                  "periodic evaluation task " + t.task.task_key() + " given up: " + r.reason());
            t.done = true;
          }
        }
        all_done &= t.done;
      }
      if (all_done) CompletePeriodic();
    } else if (a.has_eval() && eval) {
      for (auto& t : eval->tasks) {
        for (const auto& at : a.eval().tasks()) {
          if (t.task.task_key() != at.task_key()) continue;
          t.member.clear();
          if (r.failed()) {
            t.failed_on.insert(r.member_id());
            Event(r.job_id(), "task " + t.task.task_key() + " failed on " + r.member_id() + ": " +
                                  Printable(r.reason(), 400));
          }
          // A task whose result the server could not store (its own disk
          // full) is run again without counting against the task.
          const bool ours = !store_error_.empty();
          // A member that could not get the task's content (its cache full
          // or read-only: UNAVAILABLE) does not use up an attempt while a
          // live worker the task has not failed on remains: it goes there.
          const bool member_side = r.reason().rfind("UNAVAILABLE:", 0) == 0 && WorkerBesides(t);
          if (r.failed() && !t.done && !ours && !member_side &&
              ++t.attempts >= options_.max_task_attempts) {
            FinishJob(mtc::v1::JOB_STATE_FAILED,
                      "evaluation task " + t.task.task_key() + " failed: " + r.reason());
            return;
          }
        }
      }
    }
    return;
  }
  if (type == "mtc.v1.FetchContent" || type == "mtc.v1.UploadArtifact") return HandleContent(req);
  cluster_->ReplyError(req, mtc::v1::ERROR_CODE_UNKNOWN_TYPE,
                       "the cluster API does not serve '" + type + "'");
}

std::string Server::ContentId(const std::string& path) const {
  const fs::path rel = fs::path(path).lexically_relative(options_.home);
  if (!rel.empty() && rel.native().rfind("..", 0) != 0) return rel.string();
  return fs::path(path).filename().string();
}

Status Server::AttachContent(mtc::v1::EvalTask* task) {
  // Described at every assignment (a stat per file; hashed only when the
  // file changed), so a retried task names the file as it is now.
  if (!task->scenario_dir().empty()) {
    auto ref = content_.Scenario(task->scenario_id(), task->scenario_dir());
    if (!ref.ok()) return ref.status();
    *task->mutable_scenario() = std::move(ref).value();
  }
  if (!task->policy_path().empty()) {
    auto ref = content_.File("policy", ContentId(task->policy_path()), task->policy_path());
    if (!ref.ok()) return ref.status();
    *task->mutable_policy() = std::move(ref).value();
  }
  return Status::Ok();
}

void Server::HandleContent(const transport::Request& req) {
  const auto& type = req.envelope.payload_type();
  auto bad = [&](const Status& st) {
    cluster_->ReplyError(req, transport::ErrorCodeFromStatus(st), st.message());
  };
  if (type == "mtc.v1.FetchContent") {
    mtc::v1::FetchContent f;
    if (auto st = transport::Unpack(req.envelope, &f); !st.ok()) return bad(st);
    Member* m = Authenticate(req, type, f.member_id());
    if (!m) return;
    m->last_seen = Clock::now();
    if (RefuseStale(req, *m, "FetchContent", f.job_id(), f.assignment_id())) return;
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
      return bad(Status(chunk.status().code(), Printable(f.kind()) + " '" + Printable(f.id()) +
                                                   "': " + chunk.status().message()));
    }
    return cluster_->Reply(req, *chunk);
  }
  mtc::v1::UploadArtifact u;
  if (auto st = transport::Unpack(req.envelope, &u); !st.ok()) return bad(st);
  Member* m = Authenticate(req, type, u.member_id());
  if (!m) return;
  m->last_seen = Clock::now();
  // The learner of a job whose budget was met uploads its final policy
  // after its assignment was withdrawn (as with LearnerProgress).
  TrainRun* train = TrainOf(u.job_id());
  const bool finishing = train && train->finishing && !train->finishing_assignment.empty() &&
                         u.assignment_id() == train->finishing_assignment &&
                         u.member_id() == train->finishing_learner;
  if (!finishing) {
    if (RefuseStale(req, *m, "UploadArtifact", u.job_id(), u.assignment_id())) return;
    if (!m->assignment->has_learn() || !train || train->learner != m->id) {
      return Refuse(req, m->id,
                    InvalidArgument("UploadArtifact from " + m->id + ": it is not the learner of " +
                                    Printable(u.job_id())));
    }
  }
  std::string kept_sha;
  auto reply = artifacts_.Receive(u.job_id(), u, &kept_sha);
  if (!reply.ok()) {
    // A malformed transfer is counted against the member. The server's own
    // trouble (its disk full) is not; it fails the job, naming the path, as
    // the job's checkpoints and policy could not be kept (those stored stay).
    if (reply.status().code() != StatusCode::kUnavailable) return Refuse(req, m->id, reply.status());
    bad(reply.status());
    if (train_ && train_->job_id == u.job_id()) {
      FinishJob(mtc::v1::JOB_STATE_FAILED, "cannot store the learner's artifact: " +
                                               reply.status().message());
    }
    return;
  }
  if (reply->complete()) {
    // Hashed as it came: offering it to the next learner costs no re-read.
    if (auto path = artifacts_.UploadPath(u.job_id(), u.name()); path.ok()) {
      content_.Remember(*path, kept_sha);
    }
  }
  return cluster_->Reply(req, *reply);
}

// ------------------------------------------------------------------ scheduling

void Server::MetricsRow(const std::string& job_id,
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

uint64_t Server::JobEnvSteps() const {
  if (!train_) return 0;
  uint64_t n = train_->env_steps_done;
  for (const auto& [id, m] : members_.all()) {
    if (m.assignment && m.assignment->job_id() == train_->job_id) n += m.env_steps;
  }
  return n;
}

void Server::MemberLost(Member& m, const std::string& why) {
  if (!m.assignment) return;
  mtc::v1::Assignment a = *m.assignment;
  m.assignment.reset();
  if (!Running(a.job_id())) return;
  if (a.has_learn() && train_) {
    train_->learner.clear();
    train_->learner_ready = false;
    if (train_->finishing) {
      bool has_policy = artifacts_.FinalPolicy(a.job_id()).has_value();
      FinishJob(has_policy ? mtc::v1::JOB_STATE_SUCCEEDED : mtc::v1::JOB_STATE_FAILED,
                has_policy ? "learner lost while finishing; last policy kept"
                           : "learner lost while finishing, no policy written");
      return;
    }
    if (++train_->learner_restarts > options_.max_learner_restarts) {
      FinishJob(mtc::v1::JOB_STATE_FAILED, "learner " + m.id + " lost (" + why + ") too often");
      return;
    }
    Event(a.job_id(), "learner " + m.id + " lost (" + why + "); restarting from last checkpoint");
  } else if (a.has_train() && train_) {
    train_->env_steps_done += m.env_steps;
    Event(a.job_id(), "worker " + m.id + " lost (" + why + "); assignment " + a.assignment_id() +
                          " had reported " + std::to_string(m.transitions) +
                          " transitions produced; its share goes to another worker");
  } else if (a.has_eval()) {
    auto* tasks = train_ ? &train_->periodic : &eval_->tasks;
    {
      for (auto& t : *tasks) {
        for (const auto& at : a.eval().tasks()) {
          if (t.task.task_key() == at.task_key()) t.member.clear();
        }
      }
    }
    Event(a.job_id(), "worker " + m.id + " lost (" + why + "); its episodes are reassigned");
  }
}

void Server::ExpireMembers() {
  for (Member& dead : members_.Expire(Clock::now())) {
    spdlog::warn("member {} missed {} heartbeats: declared dead", dead.id, options_.liveness);
    MemberLost(dead, "missed heartbeats");
  }
}

void Server::WithdrawAll() {
  const JobRun* r = running();
  if (!r) return;
  for (auto& [id, m] : members_.all()) {
    if (m.assignment && m.assignment->job_id() == r->job_id) m.assignment.reset();
  }
}

void Server::FinishJob(mtc::v1::JobState state, const std::string& reason) {
  if (!running()) return;
  std::string job_id = running()->job_id;
  WithdrawAll();
  train_.reset();
  eval_.reset();
  auto job = store_->GetJob(job_id);
  if (!job.ok()) return;
  job->set_state(state);
  job->set_reason(reason);
  job->set_finished_unix_ms(transport::NowUnixMs());
  if (auto d = metrics_rows_dropped_.find(job_id); d != metrics_rows_dropped_.end()) {
    job->set_metrics_rows_dropped(d->second);
  }
  if (state == mtc::v1::JOB_STATE_SUCCEEDED) job->set_progress(1.0);
  if (auto st = store_->UpdateJob(*job); !st.ok()) {
    // Kept until the store takes writes: the job is not resumed meanwhile
    // (nothing is scheduled) and GetJob/WatchJob already show this state.
    pending_final_[job_id] = *job;
    StoreFailed("the final state of " + job_id, st);
  }
  // "job succeeded", not the enum's name.
  std::string state_name = mtc::v1::JobState_Name(state);
  if (state_name.rfind("JOB_STATE_", 0) == 0) state_name = state_name.substr(10);
  for (auto& c : state_name) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  std::string dropped;
  if (job->metrics_rows_dropped() > 0) {
    dropped =
        " (metrics.csv: " + std::to_string(job->metrics_rows_dropped()) + " rows not written)";
  }
  Event(job_id, "job " + state_name + (reason.empty() ? "" : ": " + reason) + dropped);
}

Status Server::StartJob(mtc::v1::JobStatus& job) {
  JobRun base;
  base.job_id = job.job_id();
  base.started = Clock::now();
  // A resumed job keeps its wall-clock budget: time counts from its first
  // start (server downtime included), so restarts cannot stretch it.
  if (job.started_unix_ms() > 0 && job.started_unix_ms() <= transport::NowUnixMs()) {
    base.started -= std::chrono::milliseconds(transport::NowUnixMs() - job.started_unix_ms());
  }
  std::error_code ec;
  fs::create_directories(artifacts_.Dir(job.job_id()), ec);
  if (ec) return Unavailable("cannot create artifact dir: " + ec.message());
  return job.kind() == "train" ? StartTrain(job, std::move(base)) : StartEval(job, std::move(base));
}

Status Server::StartTrain(const mtc::v1::JobStatus& job, JobRun base) {
  TrainRun run;
  static_cast<JobRun&>(run) = std::move(base);
  auto sc = resolver_(job.train().scenarios());
  if (!sc.ok()) return sc.status();
  run.scenarios = std::move(sc).value();
  for (const auto& s : run.scenarios) {
    auto ref = content_.Scenario(s.id, s.dir);
    if (!ref.ok()) return Status(ref.status().code(), "scenario " + s.id + ": " + ref.status().message());
    run.scenario_refs.push_back(std::move(ref).value());
  }
  if (!job.train().init_from().empty()) {
    // A fine-tune: the learner resumes from a copy of the earlier job's
    // checkpoint in this job's own directory (or from this job's own
    // newer one after a restart).
    std::string source;
    auto cp = artifacts_.InitCheckpoint(job.train().init_from(), &source);
    if (!cp.ok()) return cp.status();
    auto seeded = artifacts_.SeedCheckpoint(job.job_id(), source);
    if (!seeded.ok()) return seeded.status();
    Event(job.job_id(), "fine-tune: starts from " + job.train().init_from() + " at update " +
                            std::to_string(cp->updates()) + " (" + source + ")");
  }
  if (job.train().eval_every_updates() > 0) {
    auto ev = resolver_(PeriodicSelector(job.train()));
    if (!ev.ok()) return Status(ev.status().code(), "eval_scenarios: " + ev.status().message());
    run.eval_scenarios = Spread(std::move(ev).value(), kMaxPeriodicScenarios);
    // A resumed job keeps the best score of the evaluations already stored.
    std::map<std::string, std::vector<mtc::v1::EpisodeMetrics>> by_method;
    for (auto& m : store_->Results(job.job_id())) by_method[m.method()].push_back(m);
    const auto tl = TlReference(by_method[kPeriodicTlMethod]);
    by_method.erase(kPeriodicTlMethod);
    for (const auto& [method, eps] : by_method) {
      for (const auto& row : AggregateRows(eps)) {
        if (row.subset() != "all" || row.episodes() == 0) continue;
        const auto at = method.rfind('@');
        if (at != std::string::npos) {
          run.evaluated_updates = std::max<uint64_t>(
              run.evaluated_updates, std::strtoull(method.c_str() + at + 1, nullptr, 10));
        }
        // The same rule as CompletePeriodic.
        const int tier = SnapshotTier(row, tl ? &*tl : nullptr);
        if (BetterSnapshot(tier, row, run.has_best, run.best_tier, run.best_throughput,
                           run.best_wait, run.best_collisions)) {
          run.has_best = true;
          run.best_tier = tier;
          run.best_collisions = row.collisions_per_1000();
          run.best_throughput = row.throughput_rate_e3();
          run.best_wait = row.avg_wait_s();
        }
      }
    }
  }
  train_ = std::move(run);
  return Status::Ok();
}

Status Server::StartEval(const mtc::v1::JobStatus& job, JobRun base) {
  EvalRun run;
  static_cast<JobRun&>(run) = std::move(base);
  mtc::v1::EvalSpec spec = job.eval();
  mtc::v1::ScenarioSelector sel = spec.scenarios();
  if (sel.ids_size() == 0 && sel.split().empty()) sel.set_split("test");
  auto sc = resolver_(sel);
  if (!sc.ok()) return sc.status();
  uint32_t repeats = spec.repeats() ? spec.repeats() : 5;
  uint32_t horizon = spec.horizon_steps() ? spec.horizon_steps() : 3000;
  std::vector<double> pens(spec.penetrations().begin(), spec.penetrations().end());
  if (pens.empty()) pens = {1.0};
  // Each method resolved (and its policy file read) once.
  std::vector<ResolvedPolicy> policies;
  size_t files = 0;
  for (const auto& method : spec.methods()) {
    auto policy = artifacts_.ResolvePolicy(method);
    if (!policy.ok()) return policy.status();
    files += !policy->path.empty();
    policies.push_back(std::move(policy).value());
  }
  // Baselines run under the same rule set as the policies: when the spec
  // names none, the first policy's recorded rules (else the default, mtc).
  mtc::v1::EnvConfig env = spec.env();
  if (env.rules().empty()) {
    for (const auto& p : policies) {
      if (!p.record.rules().empty()) {
        env.set_rules(p.record.rules());
        break;
      }
    }
  }
  // Results name a policy "policy" when the job evaluates one; with several
  // (e.g. job:<id> and job:<id>:best) each keeps its reference as its name.
  for (int i = 0; i < spec.methods_size(); ++i) {
    const std::string& method = spec.methods(i);
    std::string label = IsBaseline(method) ? method : files > 1 ? method : "policy";
    std::vector<double> ps = (method == "notl" || method == "tl") ? std::vector<double>{0.0} : pens;
    for (const auto& s : *sc) {
      for (double p : ps) {
        for (uint32_t r = 0; r < repeats; ++r) {
          EvalTaskState t;
          t.task.set_scenario_id(s.id);
          t.task.set_scenario_dir(s.dir);
          t.task.set_method(IsBaseline(method) ? method : "policy");
          t.label = label;
          t.task.set_penetration(p);
          t.task.set_seed(spec.seed() + r);
          t.task.set_horizon_steps(horizon);
          t.task.set_policy_path(policies[static_cast<size_t>(i)].path);
          *t.task.mutable_env() = env;
          t.task.set_task_key(s.id + "|" + method + "|" + PenetrationKey(p) + "|" +
                              std::to_string(spec.seed() + r));
          run.tasks.push_back(std::move(t));
        }
      }
    }
  }
  // Results already stored (a restarted server) count as done.
  std::set<std::string> stored;
  for (auto& k : store_->ResultKeys(job.job_id())) stored.insert(k);
  for (auto& t : run.tasks) t.done = stored.count(t.task.task_key()) > 0;
  eval_ = std::move(run);
  return Status::Ok();
}

void Server::Schedule() {
  if (!RetryStore()) return;  // nothing is scheduled while the store cannot be written
  if (!running()) {
    for (auto& job : store_->ActiveJobs()) {
      if (job.state() != mtc::v1::JOB_STATE_QUEUED && job.state() != mtc::v1::JOB_STATE_RUNNING) {
        continue;
      }
      // Jobs start, strictly oldest first, once the members they need exist:
      // a train job a learner and a worker, an eval job a worker.
      size_t learners = 0, workers = 0;
      for (const auto& [id, m] : members_.all()) {
        if (m.assignment) continue;
        learners += m.role == mtc::v1::MEMBER_ROLE_LEARNER;
        workers += m.role == mtc::v1::MEMBER_ROLE_WORKER;
      }
      if (workers == 0 || (job.kind() == "train" && learners == 0)) break;
      auto st = StartJob(job);
      bool resumed = job.started_unix_ms() != 0;
      job.set_state(st.ok() ? mtc::v1::JOB_STATE_RUNNING : mtc::v1::JOB_STATE_FAILED);
      if (!resumed) job.set_started_unix_ms(transport::NowUnixMs());
      if (!st.ok()) {
        job.set_reason(st.message());
        job.set_finished_unix_ms(transport::NowUnixMs());
      }
      if (auto w = store_->UpdateJob(job); !w.ok()) {
        if (!st.ok()) pending_final_[job.job_id()] = job;
        StoreFailed("the state of " + job.job_id(), w);
      }
      if (!st.ok()) {
        Event(job.job_id(), "job failed: " + st.message());
        continue;
      }
      Event(job.job_id(), resumed ? "job resumed" : "job started");
      break;
    }
  }
  if (train_) ScheduleTrain();
  if (eval_) ScheduleEval();
}

void Server::ScheduleTrain() {
  auto job = store_->GetJob(train_->job_id);
  if (!job.ok()) return;
  const auto& spec = job->train();
  // Budgets the server watches (the learner enforces updates and wall time
  // itself): env steps, and wall time as a backstop.
  double elapsed = std::chrono::duration<double>(Clock::now() - train_->started).count();
  bool over = (spec.max_env_steps() > 0 && JobEnvSteps() >= spec.max_env_steps()) ||
              (spec.max_wall_s() > 0 && elapsed > spec.max_wall_s() + 120);
  if (over && !train_->finishing && !train_->learner.empty()) {
    train_->finishing = true;
    Event(train_->job_id, "budget reached: asking the learner to finish");
    // Withdrawing the learner's assignment makes it write its final
    // checkpoint and policy and release; the release completes the job.
    for (auto& [id, m] : members_.all()) {
      if (m.assignment && m.assignment->job_id() == train_->job_id) {
        if (m.assignment->has_learn()) {
          train_->finishing_assignment = m.assignment->assignment_id();
          train_->finishing_learner = id;
        }
        m.assignment.reset();
      }
    }
  }
  if (train_->final_eval) return SchedulePeriodic();
  if (train_->finishing) return;
  if (train_->learner.empty()) {
    for (auto& [id, m] : members_.all()) {
      if (m.role != mtc::v1::MEMBER_ROLE_LEARNER || m.assignment) continue;
      mtc::v1::Assignment a;
      a.set_job_id(train_->job_id);
      a.set_assignment_id(members_.NewAssignmentId());
      a.set_incarnation(members_.incarnation());
      auto* learn = a.mutable_learn();
      *learn->mutable_spec() = spec;
      learn->set_leases_enforced(true);
      learn->set_artifact_dir(artifacts_.Dir(train_->job_id));
      learn->set_storage_key(home_id_ + "-" + train_->job_id);
      for (const auto& [key, name] : options_.allowed_members)
        learn->add_curve_allowed_members(key);
      if (spec.max_wall_s() > 0)
        learn->set_max_wall_s_left(std::max(1.0, spec.max_wall_s() - elapsed));
      if (auto ckpt = artifacts_.Path(train_->job_id, "checkpoint")) {
        learn->set_checkpoint_path(*ckpt);
        // The learner may be on another host: the checkpoint by hash.
        auto ref = content_.File("checkpoint", ContentId(*ckpt), *ckpt);
        if (ref.ok()) {
          *learn->mutable_checkpoint() = std::move(ref).value();
        } else {
          spdlog::warn("checkpoint of {} not offered: {}", train_->job_id, ref.status().ToString());
        }
      }
      m.assignment = a;
      train_->learner = id;
      train_->learner_ready = false;
      Event(train_->job_id, "learner " + id + " assigned" +
                              (learn->checkpoint_path().empty()
                                   ? ""
                                   : " (resuming from " + learn->checkpoint_path() + ")"));
      break;
    }
    return;
  }
  if (!train_->learner_ready) return;
  SchedulePeriodic();
  if (!train_) return;
  size_t want = spec.workers() ? spec.workers() : members_.size();
  size_t have = 0;
  for (auto& [id, m] : members_.all()) {
    if (m.assignment && m.assignment->job_id() == train_->job_id && m.assignment->has_train()) ++have;
  }
  for (auto& [id, m] : members_.all()) {
    if (have >= want) break;
    if (m.role != mtc::v1::MEMBER_ROLE_WORKER || m.assignment) continue;
    mtc::v1::Assignment a;
    a.set_job_id(train_->job_id);
    a.set_assignment_id(members_.NewAssignmentId());
    a.set_incarnation(members_.incarnation());
    auto* tw = a.mutable_train();
    *tw->mutable_spec() = spec;
    for (const auto& s : train_->scenarios) tw->add_scenario_dirs(s.dir);
    for (const auto& r : train_->scenario_refs) *tw->add_scenarios() = r;
    *tw->mutable_learner() = train_->endpoints;
    tw->set_seed(spec.seed() * 1000ULL + (++train_->worker_seq));
    m.assignment = a;
    m.assigned_at = Clock::now();
    m.env_steps = 0;
    m.episodes = 0;
    m.transitions = 0;
    ++have;
    Event(train_->job_id,
          "worker " + id + " assigned " + std::to_string(train_->scenarios.size()) + " scenarios");
  }
}

bool Server::WorkerBesides(const EvalTaskState& t) const {
  for (const auto& [id, w] : members_.all()) {
    if (w.role == mtc::v1::MEMBER_ROLE_WORKER && !t.failed_on.count(id)) return true;
  }
  return false;
}

void Server::ScheduleEval() {
  bool all_done = true;
  for (auto& t : eval_->tasks) all_done &= t.done;
  if (all_done) return CompleteEval();
  auto job = store_->GetJob(eval_->job_id);
  if (!job.ok()) return;
  size_t want = job->eval().workers() ? job->eval().workers() : members_.size();
  size_t busy = 0;
  for (auto& [id, m] : members_.all()) {
    if (m.assignment && m.assignment->job_id() == eval_->job_id) ++busy;
  }
  // Live workers a task has not failed on (members that left do not count).
  for (auto& [id, m] : members_.all()) {
    if (busy >= want) break;
    if (m.role != mtc::v1::MEMBER_ROLE_WORKER || m.assignment) continue;
    // A task that failed on this member goes to another one while there is
    // a worker it has not failed on.
    EvalTaskState* next = nullptr;
    bool pending = false;
    for (auto& t : eval_->tasks) {
      if (t.done || !t.member.empty()) continue;
      pending = true;
      if (t.failed_on.count(id) && WorkerBesides(t)) continue;
      next = &t;
      break;
    }
    if (!pending) break;
    if (!next) continue;
    mtc::v1::Assignment a;
    a.set_job_id(eval_->job_id);
    a.set_assignment_id(members_.NewAssignmentId());
    a.set_incarnation(members_.incarnation());
    auto* ew = a.mutable_eval();
    *ew->mutable_spec() = job->eval();
    if (auto st = AttachContent(&next->task); !st.ok()) {
      return FinishJob(mtc::v1::JOB_STATE_FAILED,
                       "evaluation task " + next->task.task_key() + ": " + st.message());
    }
    *ew->add_tasks() = next->task;
    next->member = id;
    m.assignment = a;
    ++busy;
  }
}

void Server::MaybeStartPeriodic() {
  if (!train_ || !train_->periodic.empty() || train_->newest_snapshot.empty() ||
      train_->newest_snapshot_updates <= train_->evaluated_updates) {
    return;
  }
  auto job = store_->GetJob(train_->job_id);
  if (!job.ok()) return;
  const auto& spec = job->train();
  train_->periodic_updates = train_->newest_snapshot_updates;
  train_->periodic_policy = train_->newest_snapshot;
  const std::string u = std::to_string(train_->periodic_updates);
  for (auto& planned : PeriodicTasks(spec, train_->eval_scenarios, train_->periodic_updates,
                                     train_->periodic_policy)) {
    EvalTaskState t;
    t.task = std::move(planned.task);
    t.label = std::move(planned.label);
    train_->periodic.push_back(std::move(t));
  }
  if (!train_->tl_reference_started) {
    // TL once, unless a resumed job has its results already.
    bool stored = false;
    for (const auto& m : store_->Results(train_->job_id)) stored |= m.method() == kPeriodicTlMethod;
    train_->tl_reference_started = true;
    if (!stored) {
      for (auto& planned : PeriodicTlTasks(spec, train_->eval_scenarios)) {
        EvalTaskState t;
        t.task = std::move(planned.task);
        t.label = std::move(planned.label);
        train_->periodic.push_back(std::move(t));
      }
    }
  }
  Event(train_->job_id, "periodic evaluation of the policy at " + u +
                          " updates: " + std::to_string(train_->periodic.size()) + " episodes on " +
                          std::to_string(train_->eval_scenarios.size()) + " scenarios");
}

void Server::SchedulePeriodic() {
  if (train_->periodic.empty()) return;
  EvalTaskState* next = nullptr;
  for (auto& t : train_->periodic) {
    if (!t.member.empty()) return;  // one episode at a time, on one worker
    if (!t.done && !next) next = &t;
  }
  if (!next) return;
  if (auto st = AttachContent(&next->task); !st.ok()) {
    Event(train_->job_id,
          "periodic evaluation task " + next->task.task_key() + " given up: " + st.message());
    next->done = true;
    bool all_done = true;
    for (const auto& t : train_->periodic) all_done &= t.done;
    if (all_done) CompletePeriodic();
    return;
  }
  // An idle worker if there is one; else one is borrowed from training (its
  // share of the env steps so far is kept) and given back afterwards.
  Member* chosen = nullptr;
  for (auto& [id, m] : members_.all()) {
    if (m.role == mtc::v1::MEMBER_ROLE_WORKER && !m.assignment) {
      chosen = &m;
      break;
    }
  }
  if (!chosen) {
    for (auto it = members_.all().rbegin(); it != members_.all().rend(); ++it) {
      auto& m = it->second;
      if (m.assignment && m.assignment->job_id() == train_->job_id && m.assignment->has_train()) {
        chosen = &m;
        break;
      }
    }
    if (!chosen) return;
    train_->env_steps_done += chosen->env_steps;
    chosen->env_steps = 0;
  }
  auto job = store_->GetJob(train_->job_id);
  if (!job.ok()) return;
  mtc::v1::Assignment a;
  a.set_job_id(train_->job_id);
  a.set_assignment_id(members_.NewAssignmentId());
  a.set_incarnation(members_.incarnation());
  auto* ew = a.mutable_eval();
  ew->mutable_spec()->set_horizon_steps(next->task.horizon_steps());
  *ew->mutable_spec()->mutable_env() = job->train().env();
  *ew->add_tasks() = next->task;
  next->member = chosen->id;
  chosen->assignment = a;
}

void Server::CompletePeriodic() {
  std::vector<mtc::v1::EpisodeMetrics> eps;
  auto results = store_->Results(train_->job_id);
  const std::string label = "policy@" + std::to_string(train_->periodic_updates);
  for (auto& m : results) {
    if (m.method() == label) eps.push_back(std::move(m));
  }
  const uint64_t updates = train_->periodic_updates;
  const std::string policy = train_->periodic_policy;
  train_->periodic.clear();
  train_->evaluated_updates = std::max(train_->evaluated_updates, updates);
  const mtc::v1::EvalRow* all = nullptr;
  auto rows = AggregateRows(eps);
  for (const auto& r : rows) {
    if (r.subset() == "all" && r.episodes() > 0) all = &r;
  }
  char msg[300];
  if (!all) {
    std::snprintf(msg, sizeof(msg),
                  "periodic evaluation at %llu updates: no successful episode (%zu run)",
                  static_cast<unsigned long long>(updates), eps.size());
    Event(train_->job_id, msg);
    return NextPeriodic();
  }
  // TL on the same scenarios: the bar a snapshot must meet.
  const auto tl = TlReference(results);
  const int tier = SnapshotTier(*all, tl ? &*tl : nullptr);
  const bool better = BetterSnapshot(tier, *all, train_->has_best, train_->best_tier,
                                     train_->best_throughput, train_->best_wait,
                                     train_->best_collisions);
  char tl_text[96] = "TL not measured";
  if (tl) {
    std::snprintf(tl_text, sizeof(tl_text), "TL %.2f e-3, %.2f s, %.1f /1000",
                  tl->throughput_rate_e3(), tl->avg_wait_s(), tl->collisions_per_1000());
  }
  static const char* kTierText[] = {" (fewest collisions so far; none as safe as TL yet)",
                                    " (best so far: as safe as TL)",
                                    " (best so far: beats TL on all three)"};
  char msg2[400];
  std::snprintf(msg2, sizeof(msg2),
                "periodic evaluation at %llu updates: throughput %.2f e-3, wait %.2f s, "
                "collisions %.1f /1000 (%s) over %u episodes%s",
                static_cast<unsigned long long>(updates), all->throughput_rate_e3(),
                all->avg_wait_s(), all->collisions_per_1000(), tl_text, all->episodes(),
                better ? kTierText[tier] : "");
  mtc::v1::JobEvent e;
  e.set_updates(updates);
  Event(train_->job_id, msg2, e);
  for (const auto* r : {all, tl ? &*tl : nullptr}) {
    if (!r) continue;
    MetricsRow(train_->job_id,
               {{"kind", "eval"},
                {"unix_ms", std::to_string(transport::NowUnixMs())},
                {"wall_s", Num(std::chrono::duration<double>(std::chrono::steady_clock::now() -
                                                             train_->started)
                                   .count())},
                {"updates", std::to_string(updates)},
                {"env_steps", std::to_string(JobEnvSteps())},
                {"scenario_id", "held-out"},
                {"penetration", Num(r->penetration())},
                {"throughput_e3", Num(r->throughput_rate_e3())},
                {"avg_wait_s", Num(r->avg_wait_s())},
                {"collisions_per_1000", Num(r->collisions_per_1000())},
                {"rv_collisions_per_1000", Num(r->rv_collisions_per_1000())},
                {"method", r == all ? "policy" : "tl"}});
  }
  if (better) {
    // The best snapshot is copied (snapshots are the learner's files) and
    // becomes the "best" artifact, resolvable as job:<id>:best.
    auto best = artifacts_.KeepBest(train_->job_id, policy);
    if (!best.ok()) return FinishJob(mtc::v1::JOB_STATE_FAILED, best.status().message());
    if (auto w = store_->PutArtifact(train_->job_id, "best", *best); !w.ok()) {
      StoreFailed("the best artifact of " + train_->job_id, w);
    }
    train_->has_best = true;
    train_->best_tier = tier;
    train_->best_collisions = all->collisions_per_1000();
    train_->best_throughput = all->throughput_rate_e3();
    train_->best_wait = all->avg_wait_s();
  }
  NextPeriodic();
}

void Server::NextPeriodic() {
  if (!train_) return;
  MaybeStartPeriodic();
  if (train_->final_eval && train_->periodic.empty()) FinishJob(mtc::v1::JOB_STATE_SUCCEEDED, "");
}

void Server::TrainingDone() {
  const auto final_policy = artifacts_.FinalPolicy(train_->job_id);
  const bool has_policy = final_policy.has_value();
  const std::string policy = final_policy.value_or("");
  if (has_policy) {
    if (auto w = store_->PutArtifact(train_->job_id, "policy", policy); !w.ok()) {
      StoreFailed("the policy artifact of " + train_->job_id, w);
    }
  }
  train_->learner.clear();
  train_->learner_ready = false;
  // A train job's result is its final policy: training that ended without
  // one stored (its upload refused or lost) is no success.
  if (!has_policy) {
    return FinishJob(mtc::v1::JOB_STATE_FAILED,
                     "training ended but its final policy (artifact policy.pb) is not stored on "
                     "the server");
  }
  if (train_->eval_scenarios.empty()) return FinishJob(mtc::v1::JOB_STATE_SUCCEEDED, "");
  // Training workers stop; an evaluation episode in flight goes on.
  for (auto& [id, m] : members_.all()) {
    if (m.assignment && m.assignment->job_id() == train_->job_id && m.assignment->has_train()) {
      train_->env_steps_done += m.env_steps;
      m.env_steps = 0;
      m.assignment.reset();
    }
  }
  train_->final_eval = true;
  if (train_->updates > train_->newest_snapshot_updates) {
    train_->newest_snapshot = policy;
    train_->newest_snapshot_updates = train_->updates;
  }
  Event(train_->job_id, "training finished after " + std::to_string(train_->updates) +
                          " updates: evaluating the final policy");
  NextPeriodic();
}

void Server::CompleteEval() {
  mtc::v1::EvalReport report;
  report.set_job_id(eval_->job_id);
  for (auto& m : store_->Results(eval_->job_id)) *report.add_episodes() = std::move(m);
  FillRows(&report);
  std::string dir = artifacts_.Dir(eval_->job_id);
  std::string pb = (fs::path(dir) / "report.pb").string();
  std::string md = (fs::path(dir) / "report.md").string();
  auto st = WriteFileAtomic(pb, report.SerializeAsString());
  if (st.ok()) st = WriteFileAtomic(md, FormatMarkdown(report, true));
  if (!st.ok()) return FinishJob(mtc::v1::JOB_STATE_FAILED, "cannot write report: " + st.message());
  if (auto w = store_->PutArtifact(eval_->job_id, "report", md); !w.ok()) {
    StoreFailed("the report artifact of " + eval_->job_id, w);
  }
  size_t failed = 0;
  std::string first_error, which;
  for (const auto& e : report.episodes()) {
    if (!e.failed()) continue;
    if (first_error.empty()) first_error = e.scenario_id() + ": " + e.error();
    // The missing episodes by name (the first few): scenario, method, RV share, seed.
    if (++failed <= 5) {
      char pen[16];
      std::snprintf(pen, sizeof(pen), "%.0f", e.penetration() * 100);
      which += std::string(which.empty() ? "" : ", ") + e.scenario_id() + " " + e.method() + " " +
               pen + "% seed " + std::to_string(e.seed());
    }
  }
  if (failed > 5) which += ", ...";
  // An evaluation is a result only when most of its episodes ran: more than
  // half failed (all, when a worker cannot read its scenarios) is a failure.
  if (failed > 0 && 2 * failed > static_cast<size_t>(report.episodes_size())) {
    return FinishJob(mtc::v1::JOB_STATE_FAILED,
                     std::to_string(failed) + " of " + std::to_string(report.episodes_size()) +
                         " episodes failed (more than half); first: " + Printable(first_error));
  }
  // Otherwise it succeeds saying which episodes are missing; every table
  // of its results shows episodes n/N per cell.
  FinishJob(mtc::v1::JOB_STATE_SUCCEEDED,
            failed ? std::to_string(failed) + " of " + std::to_string(report.episodes_size()) +
                         " episodes failed, left out of the means (tables show episodes n/N): " +
                         Printable(which) + "; first error: " + Printable(first_error)
                   : "");
}

}  // namespace mtc::server
