#include "server/server.h"

#include "common/observation_layout.h"
#include "server/model_selection.h"

#include <google/protobuf/util/json_util.h>

#include <optional>
#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cstring>
#include <tuple>
#include <filesystem>
#include <random>

#include "common/eval_report.h"
#include "common/file_util.h"
#include "mtc/v1/learner.pb.h"

namespace mtc::server {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

namespace {

// Random hex of `bytes` bytes from the OS (std::random_device reads
// getrandom(2) on Linux): session tokens, incarnation and assignment ids.
std::string RandomHex(size_t bytes) {
  static std::random_device rd;
  static const char* kHex = "0123456789abcdef";
  std::string out;
  while (out.size() < 2 * bytes) {
    uint32_t v = rd();
    for (int i = 0; i < 4 && out.size() < 2 * bytes; ++i, v >>= 8) {
      out += kHex[(v >> 4) & 0xf];
      out += kHex[v & 0xf];
    }
  }
  return out;
}

// Member ids and other peer-given names as they may appear in a log line or
// an event: printable ASCII, at most 128 bytes.
std::string Printable(const std::string& s) {
  std::string out;
  for (unsigned char c : s.substr(0, 128)) out += (c >= 0x20 && c < 0x7f) ? char(c) : '?';
  if (s.size() > 128) out += "...";
  return out;
}

// A file of a job that the server reads or serves on a learner's behalf: a
// regular file, not a symlink, in `dir` or below it with every directory on
// the way resolved (a symlinked subdirectory leading out does not count). A
// learner can create files there, so a symlink to a server file (policy.pb
// -> /etc/passwd) must never be downloaded, copied or evaluated.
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

// The "all" row of TL's periodic episodes, if any.
std::optional<mtc::v1::EvalRow> TlReference(const std::vector<mtc::v1::EpisodeMetrics>& results) {
  std::vector<mtc::v1::EpisodeMetrics> tl;
  for (const auto& m : results) {
    if (m.method() == kPeriodicTlMethod) tl.push_back(m);
  }
  for (const auto& r : AggregateRows(tl)) {
    if (r.subset() == "all") return r;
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
  if (!env.learning_reward().empty() && env.learning_reward() != "global" &&
      env.learning_reward() != "local") {
    return InvalidArgument("env.learning_reward: unknown '" + env.learning_reward() +
                           "' (want global|local)");
  }
  return Status::Ok();
}

// What a policy file records of its training (rules, observation); empty
// fields for older files or an unreadable one (the worker reports those).
mtc::v1::PolicyWeights PolicyRecord(const std::string& path) {
  mtc::v1::PolicyWeights w;
  // Only a regular file of a policy's size (2 MB is typical; 64 MiB bounds
  // it) is read: a device or a huge file named as a method is not.
  std::error_code ec;
  if (!fs::is_regular_file(path, ec) || fs::file_size(path, ec) > (64u << 20) || ec) {
    return mtc::v1::PolicyWeights();
  }
  auto data = ReadFile(path);
  if (!data.ok() || !w.ParseFromString(*data)) return mtc::v1::PolicyWeights();
  mtc::v1::PolicyWeights record;
  record.set_rules(w.rules());
  record.set_observation(w.observation());
  record.set_obs_dim(w.obs_dim());
  return record;
}

}  // namespace

Server::Server(ServerOptions options, ScenarioResolver resolver)
    : options_(std::move(options)), resolver_(std::move(resolver)), incarnation_(RandomHex(8)) {}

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

std::string Server::ArtifactDir(const std::string& job_id) const {
  return (fs::path(options_.home) / "artifacts" / job_id).string();
}

std::optional<std::string> Server::ArtifactPath(const std::string& job_id,
                                                const std::string& name) const {
  auto path = store_->GetArtifact(job_id, name);
  std::error_code ec;
  const fs::path own = ArtifactDir(job_id);
  if (path && RegularFileIn(own, *path)) return path;
  if (name != "checkpoint") return std::nullopt;
  // The learner keeps its newest few checkpoints and deletes older ones, so
  // the one it last reported may be gone: the newest one on disk replaces it
  // (names sort by update count).
  std::string newest;
  const fs::path dir =
      path ? fs::path(*path).parent_path() : fs::path(ArtifactDir(job_id)) / "checkpoints";
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string f = e.path().filename().string();
    if (f.rfind("ckpt-", 0) == 0 && e.path().extension() == ".pb" &&
        f.find(".tmp.") == std::string::npos && e.path().string() > newest &&
        RegularFileIn(own, e.path())) {
      newest = e.path().string();
    }
  }
  if (newest.empty()) return std::nullopt;
  return newest;
}

std::string Server::NewAssignmentId() {
  // a<seq>-<incarnation>-<random>: unique across server restarts, and not
  // guessable by a peer that was not given it.
  std::string id = "a";
  id += std::to_string(++assignment_seq_);
  id += '-';
  id += incarnation_;
  id += '-';
  id += RandomHex(8);
  return id;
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
  cluster_ = std::make_unique<transport::RouterServer>(
      ctx_, options_.cluster_endpoint, "cluster-api", transport::kDefaultHwm, cluster_sec);
  MTC_RETURN_IF_ERROR(cluster_->status());
  client_endpoint_ = client_->endpoint();
  cluster_endpoint_ = cluster_->endpoint();
  std::string json = "{\"client\":\"" + client_endpoint_ + "\",\"cluster\":\"" + cluster_endpoint_ +
                     "\",\"pid\":" + std::to_string(getpid()) + ",\"incarnation\":\"" +
                     incarnation_ + "\",\"curve_server_key\":\"" +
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
    auto it = members_.find(name);
    if (it == members_.end()) continue;
    MemberLost(it->second, "process exited: " + how);
    members_.erase(it);
  }
  ExpireMembers();
  Schedule();
  UpdateLeases();
}

void Server::UpdateLeases() {
  if (!run_ || !run_->is_train || run_->learner.empty()) return;
  auto it = members_.find(run_->learner);
  if (it == members_.end() || !it->second.assignment || !it->second.assignment->has_learn()) {
    return;
  }
  auto* learn = it->second.assignment->mutable_learn();
  google::protobuf::RepeatedPtrField<mtc::v1::WorkerLease> want;
  for (const auto& [id, m] : members_) {
    if (m.role == mtc::v1::MEMBER_ROLE_WORKER && m.assignment &&
        m.assignment->job_id() == run_->job_id && m.assignment->has_train()) {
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
  if (!m.assignment || !m.assignment->has_train() || !run_ ||
      run_->job_id != m.assignment->job_id()) {
    return true;
  }
  auto it = members_.find(run_->learner);
  return it == members_.end() || it->second.last_heartbeat > m.assigned_at;
}

bool Server::RefuseStale(const transport::Request& req, const Member& m, const std::string& kind,
                         const std::string& job_id, const std::string& assignment_id) {
  if (assignment_id.empty()) {
    Refuse(req, m.id,
           InvalidArgument(kind + " from " + Printable(m.id) +
                           " names no assignment_id: reports are accepted only for the "
                           "sender's current assignment"));
    return true;
  }
  if (m.assignment && m.assignment->assignment_id() == assignment_id) {
    if (m.assignment->job_id() == job_id) return false;
    Refuse(req, m.id,
           InvalidArgument(kind + " from " + Printable(m.id) + ": job_id '" + Printable(job_id) +
                           "' is not the job of assignment " + assignment_id + " (" +
                           m.assignment->job_id() + ")"));
    return true;
  }
  ++stale_reports_;
  std::string msg = "refused stale " + kind + " from " + Printable(m.id) + " (assignment " +
                    Printable(assignment_id) + ", current " +
                    (m.assignment ? m.assignment->assignment_id() : "none") + "; " +
                    std::to_string(stale_reports_) + " stale reports so far)";
  spdlog::warn("{}", msg);
  // Only the member's own job hears of it (a foreign job id is not believed).
  // Bounded: the first 20 per job, then every 100th, so that a member cannot
  // grow the job's event log without limit.
  if (run_ && m.assignment && run_->job_id == m.assignment->job_id() && run_->job_id == job_id) {
    const uint64_t n = ++run_->stale_events;
    if (n <= 20 || n % 100 == 0) Event(job_id, msg);
  }
  cluster_->ReplyError(req, mtc::v1::ERROR_CODE_INVALID_ARGUMENT, msg);
  return true;
}

void Server::Refuse(const transport::Request& req, const std::string& member_id, const Status& st,
                    mtc::v1::ErrorCode code) {
  ++refused_total_;
  // Bounded: a peer inventing ids cannot grow the map without limit.
  if (refused_by_member_.size() < 4096 || refused_by_member_.count(member_id)) {
    ++refused_by_member_[member_id];
  }
  // Logged at first, then every 100th: a flood does not flood the log.
  if (refused_total_ <= 20 || refused_total_ % 100 == 0) {
    spdlog::warn("cluster API: {} ({} refused so far)", st.message(), refused_total_);
  }
  cluster_->ReplyError(
      req, code == mtc::v1::ERROR_CODE_UNSPECIFIED ? transport::ErrorCodeFromStatus(st) : code,
      st.message());
}

Server::Member* Server::Authenticate(const transport::Request& req, const std::string& kind,
                                     const std::string& member_id) {
  auto it = members_.find(member_id);
  if (it == members_.end()) {
    // A member declared dead, of an earlier server incarnation, or never
    // registered: nothing it reports counts.
    ++stale_reports_;
    Refuse(req, member_id,
           NotFound("refused " + kind + " from unknown member '" + Printable(member_id) +
                    "' (not registered with this server incarnation " + incarnation_ + ")"));
    return nullptr;
  }
  if (req.envelope.session().empty() || req.envelope.session() != it->second.session) {
    Refuse(req, member_id,
           InvalidArgument("refused " + kind + ": it names member '" + Printable(member_id) +
                           "' but " +
                           (req.envelope.session().empty() ? "carries no session token"
                                                           : "carries a wrong session token") +
                           " (Envelope.session must be the one its RegisterReply gave)"),
           mtc::v1::ERROR_CODE_UNAUTHENTICATED);
    return nullptr;
  }
  return &it->second;
}

StatusOr<std::string> Server::LearnerArtifact(const std::string& job_id, const std::string& field,
                                              const std::string& reported) const {
  const fs::path dir = ArtifactDir(job_id);
  const fs::path name = fs::path(reported).filename();
  const std::string f = name.string();
  auto numbered = [&](const char* prefix) {
    const size_t n = std::strlen(prefix);
    if (f.size() <= n + 3 || f.compare(0, n, prefix) != 0 || f.compare(f.size() - 3, 3, ".pb") != 0)
      return false;
    for (size_t i = n; i + 3 < f.size(); ++i) {
      if (!std::isdigit(static_cast<unsigned char>(f[i]))) return false;
    }
    return true;
  };
  fs::path want;
  if (field == "checkpoint_path" && numbered("ckpt-")) want = dir / "checkpoints" / name;
  if (field == "snapshot_path" && numbered("policy-")) want = dir / "snapshots" / name;
  if (field == "policy_path" && f == "policy.pb") want = dir / "policy.pb";
  if (want.empty() || fs::path(reported).lexically_normal() != want.lexically_normal()) {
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
  if (it != pending_final_.end()) return it->second;
  return store_->GetJob(job_id);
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
      auto p = ResolvePolicy(e.methods(i));
      if (!p.ok()) {
        return Status(p.status().code(),
                      "methods[" + std::to_string(i) + "]: " + p.status().message());
      }
      if (p->empty()) continue;
      // A policy runs under the rules and observation it was trained with.
      const mtc::v1::PolicyWeights rec = PolicyRecord(*p);
      const std::string obs = rec.observation().empty() && rec.obs_dim() == 60
                                  ? "paper"
                                  : rec.observation();
      if (!e.env().observation().empty() && !obs.empty() && obs != e.env().observation()) {
        return InvalidArgument("methods[" + std::to_string(i) + "]: policy " + e.methods(i) +
                               " was trained with observation '" + obs +
                               "', env.observation asks for '" + e.env().observation() + "'");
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
    if (r.member_id().empty() || r.role() == mtc::v1::MEMBER_ROLE_UNSPECIFIED) {
      return Refuse(req, r.member_id(), InvalidArgument("Register needs member_id and role"));
    }
    if (r.member_id().size() > 256) {
      return Refuse(req, "", InvalidArgument("Register: member_id is longer than 256 bytes"));
    }
    for (unsigned char c : r.member_id()) {
      if (c < 0x20 || c >= 0x7f) {
        return Refuse(req, "", InvalidArgument("Register: member_id must be printable ASCII"));
      }
    }
    auto it = members_.find(r.member_id());
    if (it != members_.end()) {
      // A live member keeps its id: a second registration under it (a peer
      // taking over another's work) is refused until the holder is declared
      // dead (missed heartbeats) or its process exits.
      const auto deadline = options_.heartbeat_interval * options_.liveness;
      return Refuse(req, r.member_id(),
                    InvalidArgument("Register: member id '" + r.member_id() +
                                    "' is held by a live member (last heard " +
                                    std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(
                                                       now - it->second.last_seen)
                                                       .count()) +
                                    " ms ago); it can be registered again once that member "
                                    "misses its heartbeats for " +
                                    std::to_string(deadline.count()) + " ms"));
    }
    Member& m = members_[r.member_id()];
    m = Member{};
    m.id = r.member_id();
    m.role = r.role();
    m.last_seen = now;
    m.session = RandomHex(16);
    spdlog::info("member {} registered ({}, host {}, pid {})", m.id,
                 mtc::v1::MemberRole_Name(m.role), Printable(r.host()), r.pid());
    mtc::v1::RegisterReply reply;
    reply.set_heartbeat_interval_ms(static_cast<uint32_t>(options_.heartbeat_interval.count()));
    reply.set_liveness(options_.liveness);
    reply.set_session(m.session);
    reply.set_incarnation(incarnation_);
    return cluster_->Reply(req, reply);
  }
  if (type == "mtc.v1.Heartbeat") {
    mtc::v1::Heartbeat hb;
    if (auto st = transport::Unpack(req.envelope, &hb); !st.ok()) return bad(st);
    mtc::v1::HeartbeatReply reply;
    auto it = members_.find(hb.member_id());
    if (it == members_.end()) {
      reply.set_unknown_member(true);
      return cluster_->Reply(req, reply);
    }
    if (!Authenticate(req, type, hb.member_id())) return;
    it->second.last_seen = it->second.last_heartbeat = now;
    if (it->second.assignment && LeaseVisible(it->second)) {
      *reply.mutable_assignment() = *it->second.assignment;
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
  auto current = [&](const std::string& job_id) { return run_ && run_->job_id == job_id; };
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
    if (current(r.job_id()) && run_->is_train && run_->learner == r.member_id()) {
      run_->endpoints = r.endpoints();
      run_->learner_ready = true;
      Event(r.job_id(),
            "learner " + r.member_id() + " ready at " + Printable(r.endpoints().transitions()) +
                (r.resumed_from().empty()
                     ? std::string(" (fresh)")
                     : " (resumed at update " + std::to_string(r.resumed_from_updates()) +
                           " from " + Printable(r.resumed_from()) + ")"));
      // Workers of an earlier learner incarnation follow the new endpoints
      // under a new assignment (lease); their step counts so far are kept.
      for (auto& [id, w] : members_) {
        if (w.role == mtc::v1::MEMBER_ROLE_WORKER && w.assignment &&
            w.assignment->job_id() == r.job_id() && w.assignment->has_train()) {
          *w.assignment->mutable_train()->mutable_learner() = r.endpoints();
          w.assignment->set_assignment_id(NewAssignmentId());
          w.assigned_at = now;
          run_->env_steps_done += w.env_steps;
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
    const bool finishing_report = run_ && run_->finishing && run_->job_id == p.job_id() &&
                                  !run_->finishing_assignment.empty() &&
                                  p.assignment_id() == run_->finishing_assignment &&
                                  p.member_id() == run_->finishing_learner;
    if (!finishing_report) {
      if (RefuseStale(req, *m, "LearnerProgress", p.job_id(), p.assignment_id())) return;
      if (!m->assignment->has_learn()) {
        return Refuse(req, m->id,
                      InvalidArgument("LearnerProgress from " + m->id + ": assignment " +
                                      p.assignment_id() + " is not a learner's"));
      }
    }
    if (current(p.job_id()) && run_->is_train && run_->learner != p.member_id() &&
        !finishing_report) {
      ++stale_reports_;
      spdlog::warn("refused LearnerProgress from {}: the learner of {} is '{}'", p.member_id(),
                   p.job_id(), run_->learner);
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
      auto path = LearnerArtifact(p.job_id(), field, *value);
      if (!path.ok()) return Refuse(req, m->id, path.status());
      *out = *path;
    }
    if (current(p.job_id()) && run_->is_train) {
      for (auto [name, path] : {std::pair{"checkpoint", &checkpoint}, std::pair{"policy", &policy_file}}) {
        if (path->empty()) continue;
        if (auto st = store_->PutArtifact(p.job_id(), name, *path); !st.ok()) {
          StoreFailed(std::string("the ") + name + " artifact of " + p.job_id(), st);
        }
      }
      if (!snapshot.empty() && snapshot != run_->newest_snapshot &&
          !run_->eval_scenarios.empty()) {
        run_->newest_snapshot = snapshot;
        run_->newest_snapshot_updates = SnapshotUpdates(snapshot);
        MaybeStartPeriodic();
      }
      run_->updates = p.metrics().updates();
      run_->updates_per_s = p.metrics().updates_per_s();
      auto job = store_->GetJob(p.job_id());
      if (job.ok()) {
        const double elapsed = std::chrono::duration<double>(now - run_->started).count();
        const auto tp = TrainProgressOf(job->train(), run_->updates, JobEnvSteps(), elapsed,
                                        run_->updates_per_s);
        const double progress = tp.progress, eta = tp.eta_s;
        job->set_progress(progress);
        if (auto st = store_->UpdateJob(*job); !st.ok()) StoreFailed("progress of " + p.job_id(), st);
        mtc::v1::JobEvent e;
        e.set_updates(run_->updates);
        e.set_env_steps(JobEnvSteps());
        e.set_updates_per_s(run_->updates_per_s);
        e.set_eta_s(std::max(0.0, eta));
        e.set_progress(progress);
        e.set_episode_return(p.metrics().mean_reward());
        char msg[256];
        std::snprintf(msg, sizeof(msg),
                      "updates %llu, env steps %llu, %.1f updates/s, replay %llu, critic loss "
                      "%.4g, alpha %.3g, mean Q %.3g, lag %.2f, stale batches %llu",
                      static_cast<unsigned long long>(run_->updates),
                      static_cast<unsigned long long>(JobEnvSteps()), run_->updates_per_s,
                      static_cast<unsigned long long>(p.metrics().replay_size()),
                      p.metrics().critic_loss(), p.metrics().alpha(), p.metrics().mean_q(),
                      p.metrics().mean_policy_lag(),
                      static_cast<unsigned long long>(p.metrics().stale_batches()));
        Event(p.job_id(), msg, e);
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
    if (current(p.job_id()) && run_->is_train && m->assignment && m->assignment->has_train()) {
      m->env_steps = p.env_steps();
      m->transitions = p.transitions();
      // Periodic reports only move the step count; an event per finished episode.
      if (p.episodes() == m->episodes) return cluster_->Reply(req, ack);
      m->episodes = p.episodes();
      mtc::v1::JobEvent e;
      e.set_env_steps(JobEnvSteps());
      e.set_updates(run_->updates);
      e.set_episode_return(p.last_episode_return());
      e.set_collisions(p.collisions());
      char msg[200];
      std::snprintf(msg, sizeof(msg), "worker %s: episode %llu done, return %.2f, collisions %u",
                    p.member_id().c_str(), static_cast<unsigned long long>(p.episodes()),
                    p.last_episode_return(), p.collisions());
      Event(p.job_id(), msg, e);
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
    } else if (current(r.job_id()) && !run_->is_train) {
      for (const auto& t : run_->tasks) {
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
    if (current(r.job_id()) && run_->is_train &&
        (IsPeriodicKey(r.task_key()) || IsPeriodicTlKey(r.task_key()))) {
      bool all_done = !run_->periodic.empty();
      for (auto& t : run_->periodic) {
        if (t.task.task_key() == r.task_key()) t.done = true;
        all_done &= t.done;
      }
      cluster_->Reply(req, ack);
      if (all_done) CompletePeriodic();
      return;
    }
    if (current(r.job_id()) && !run_->is_train) {
      size_t done = 0;
      for (auto& t : run_->tasks) {
        if (t.task.task_key() == r.task_key()) t.done = true;
        done += t.done;
      }
      auto job = store_->GetJob(r.job_id());
      if (job.ok()) {
        job->set_progress(double(done) / run_->tasks.size());
        if (auto w = store_->UpdateJob(*job); !w.ok()) StoreFailed("progress of " + r.job_id(), w);
      }
      mtc::v1::JobEvent e;
      e.set_progress(double(done) / run_->tasks.size());
      e.set_collisions(metrics.collisions());
      char msg[300];
      std::snprintf(msg, sizeof(msg), "%zu/%zu episodes: %s %s rv=%.0f%% seed %llu: %s", done,
                    run_->tasks.size(), metrics.scenario_id().c_str(), metrics.method().c_str(),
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
    if (current(r.job_id()) && run_->finishing && !run_->finishing_assignment.empty() &&
        r.assignment_id() == run_->finishing_assignment && r.member_id() == run_->finishing_learner) {
      // The learner wrapped up after the server's budget was reached.
      if (r.failed()) return FinishJob(mtc::v1::JOB_STATE_FAILED, "learner failed: " + r.reason());
      return TrainingDone();
    }
    if (!m->assignment || m->assignment->assignment_id() != r.assignment_id()) return;  // stale
    mtc::v1::Assignment a = *m->assignment;
    m->assignment.reset();
    if (!current(r.job_id())) return;
    if (a.has_learn()) {
      run_->learner.clear();
      run_->learner_ready = false;
      if (!r.failed()) {
        TrainingDone();
      } else if (++run_->learner_restarts > options_.max_learner_restarts) {
        FinishJob(mtc::v1::JOB_STATE_FAILED, "learner failed: " + r.reason());
      } else {
        Event(r.job_id(), "learner failed (" + r.reason() + "); restarting from last checkpoint");
      }
    } else if (a.has_train()) {
      run_->env_steps_done += m->env_steps;
      m->env_steps = 0;
      if (r.failed()) {
        Event(r.job_id(), "worker " + r.member_id() + " failed: " + r.reason());
        size_t pool = std::max<size_t>(1, a.train().spec().workers());
        if (++run_->worker_failures > options_.max_task_attempts * pool) {
          FinishJob(mtc::v1::JOB_STATE_FAILED, "workers keep failing: " + r.reason());
        }
      }
    } else if (a.has_eval() && run_->is_train) {
      // A periodic evaluation task: retried, then given up (the training
      // job goes on; the evaluation reports the episodes it has).
      bool all_done = !run_->periodic.empty();
      for (auto& t : run_->periodic) {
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
    } else if (a.has_eval()) {
      for (auto& t : run_->tasks) {
        for (const auto& at : a.eval().tasks()) {
          if (t.task.task_key() != at.task_key()) continue;
          t.member.clear();
          if (r.failed() && !t.done && ++t.attempts >= options_.max_task_attempts) {
            FinishJob(mtc::v1::JOB_STATE_FAILED,
                      "evaluation task " + t.task.task_key() + " failed: " + r.reason());
            return;
          }
        }
      }
    }
    return;
  }
  cluster_->ReplyError(req, mtc::v1::ERROR_CODE_UNKNOWN_TYPE,
                       "the cluster API does not serve '" + type + "'");
}

// ------------------------------------------------------------------ scheduling

uint64_t Server::JobEnvSteps() const {
  if (!run_) return 0;
  uint64_t n = run_->env_steps_done;
  for (const auto& [id, m] : members_) {
    if (m.assignment && m.assignment->job_id() == run_->job_id) n += m.env_steps;
  }
  return n;
}

void Server::MemberLost(Member& m, const std::string& why) {
  if (!m.assignment) return;
  mtc::v1::Assignment a = *m.assignment;
  m.assignment.reset();
  if (!run_ || run_->job_id != a.job_id()) return;
  if (a.has_learn()) {
    run_->learner.clear();
    run_->learner_ready = false;
    if (run_->finishing) {
      bool has_policy = ArtifactPath(a.job_id(), "policy").has_value();
      FinishJob(has_policy ? mtc::v1::JOB_STATE_SUCCEEDED : mtc::v1::JOB_STATE_FAILED,
                has_policy ? "learner lost while finishing; last policy kept"
                           : "learner lost while finishing, no policy written");
      return;
    }
    if (++run_->learner_restarts > options_.max_learner_restarts) {
      FinishJob(mtc::v1::JOB_STATE_FAILED, "learner " + m.id + " lost (" + why + ") too often");
      return;
    }
    Event(a.job_id(), "learner " + m.id + " lost (" + why + "); restarting from last checkpoint");
  } else if (a.has_train()) {
    run_->env_steps_done += m.env_steps;
    Event(a.job_id(), "worker " + m.id + " lost (" + why + "); assignment " + a.assignment_id() +
                          " had reported " + std::to_string(m.transitions) +
                          " transitions produced; its share goes to another worker");
  } else if (a.has_eval()) {
    for (auto* tasks : {&run_->tasks, &run_->periodic}) {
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
  const auto deadline = options_.heartbeat_interval * options_.liveness;
  const auto now = Clock::now();
  for (auto it = members_.begin(); it != members_.end();) {
    if (now - it->second.last_seen > deadline) {
      spdlog::warn("member {} missed {} heartbeats: declared dead", it->first, options_.liveness);
      MemberLost(it->second, "missed heartbeats");
      it = members_.erase(it);
    } else {
      ++it;
    }
  }
}

void Server::WithdrawAll() {
  if (!run_) return;
  for (auto& [id, m] : members_) {
    if (m.assignment && m.assignment->job_id() == run_->job_id) m.assignment.reset();
  }
}

void Server::FinishJob(mtc::v1::JobState state, const std::string& reason) {
  if (!run_) return;
  std::string job_id = run_->job_id;
  WithdrawAll();
  run_.reset();
  auto job = store_->GetJob(job_id);
  if (!job.ok()) return;
  job->set_state(state);
  job->set_reason(reason);
  job->set_finished_unix_ms(transport::NowUnixMs());
  if (state == mtc::v1::JOB_STATE_SUCCEEDED) job->set_progress(1.0);
  if (auto st = store_->UpdateJob(*job); !st.ok()) {
    // Kept until the store takes writes: the job is not resumed meanwhile
    // (nothing is scheduled) and GetJob/WatchJob already show this state.
    pending_final_[job_id] = *job;
    StoreFailed("the final state of " + job_id, st);
  }
  Event(job_id, std::string("job ") + mtc::v1::JobState_Name(state) +
                    (reason.empty() ? "" : ": " + reason));
}

StatusOr<std::string> Server::ResolvePolicy(const std::string& method) const {
  if (IsBaseline(method)) return std::string();
  if (method.rfind("job:", 0) == 0) {
    std::string ref = method.substr(4);
    const auto colon = ref.find(':');
    std::string job_id = ref.substr(0, colon);
    std::string which = colon == std::string::npos ? "" : ref.substr(colon + 1);
    if (!which.empty() && which != "best") {
      return InvalidArgument("policy " + method + ": unknown suffix '" + which +
                             "' (use job:<id> for the final policy or job:<id>:best)");
    }
    auto job = store_->GetJob(job_id);
    if (!job.ok()) return NotFound("policy " + method + ": no job '" + job_id + "'");
    const std::string artifact = which.empty() ? "policy" : "best";
    auto path = ArtifactPath(job_id, artifact);
    if (!path || !fs::exists(*path)) {
      return NotFound("policy " + method + ": job " + job_id +
                      (which.empty() ? " has no policy yet"
                                     : " has no best policy (it needs eval_every_updates and a "
                                       "finished periodic evaluation)"));
    }
    return *path;
  }
  // A file: only inside an allowed policy directory (symlinks resolved), a
  // regular file of a policy's size. Nothing else on the server's disk is
  // opened, and a refusal does not tell whether such a file exists.
  std::vector<std::string> dirs = options_.policy_dirs;
  if (dirs.empty()) dirs.push_back((fs::path(options_.home) / "policies").string());
  std::error_code ec;
  const fs::path file = fs::weakly_canonical(fs::absolute(method, ec), ec);
  bool inside = false;
  for (const auto& d : dirs) {
    std::error_code dec;
    const fs::path dir = fs::canonical(d, dec);
    if (dec) continue;
    auto rel = file.lexically_relative(dir);
    if (!rel.empty() && *rel.begin() != ".." && rel != ".") inside = true;
  }
  std::string allowed;
  for (const auto& d : dirs) allowed += (allowed.empty() ? "" : ", ") + d;
  if (!inside) {
    return InvalidArgument("policy '" + Printable(method) +
                           "' is neither a baseline (notl, tl, random, full-throttle), a job "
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
  return file.string();
}

Status Server::StartJob(mtc::v1::JobStatus& job) {
  RunState run;
  run.job_id = job.job_id();
  run.started = Clock::now();
  // A resumed job keeps its wall-clock budget: time counts from its first
  // start (server downtime included), so restarts cannot stretch it.
  if (job.started_unix_ms() > 0 && job.started_unix_ms() <= transport::NowUnixMs()) {
    run.started -= std::chrono::milliseconds(transport::NowUnixMs() - job.started_unix_ms());
  }
  std::error_code ec;
  fs::create_directories(ArtifactDir(job.job_id()), ec);
  if (ec) return Unavailable("cannot create artifact dir: " + ec.message());
  if (job.kind() == "train") {
    run.is_train = true;
    auto sc = resolver_(job.train().scenarios());
    if (!sc.ok()) return sc.status();
    run.scenarios = std::move(sc).value();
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
          if (row.subset() != "all") continue;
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
    run_ = std::move(run);
    return Status::Ok();
  }
  mtc::v1::EvalSpec spec = job.eval();
  mtc::v1::ScenarioSelector sel = spec.scenarios();
  if (sel.ids_size() == 0 && sel.split().empty()) sel.set_split("test");
  auto sc = resolver_(sel);
  if (!sc.ok()) return sc.status();
  uint32_t repeats = spec.repeats() ? spec.repeats() : 5;
  uint32_t horizon = spec.horizon_steps() ? spec.horizon_steps() : 3000;
  std::vector<double> pens(spec.penetrations().begin(), spec.penetrations().end());
  if (pens.empty()) pens = {1.0};
  // Results name a policy "policy" when the job evaluates one; with several
  // (e.g. job:<id> and job:<id>:best) each keeps its reference as its name.
  size_t policies = 0;
  for (const auto& method : spec.methods()) policies += !IsBaseline(method);
  // Baselines run under the same rule set as the policies: when the spec
  // names none, the first policy's recorded rules (else the default, mtc).
  mtc::v1::EnvConfig env = spec.env();
  if (env.rules().empty()) {
    for (const auto& method : spec.methods()) {
      auto policy = ResolvePolicy(method);
      if (!policy.ok() || policy->empty()) continue;
      const std::string rules = PolicyRecord(*policy).rules();
      if (!rules.empty()) {
        env.set_rules(rules);
        break;
      }
    }
  }
  for (const auto& method : spec.methods()) {
    auto policy = ResolvePolicy(method);
    if (!policy.ok()) return policy.status();
    std::string label = IsBaseline(method) ? method : policies > 1 ? method : "policy";
    std::vector<double> ps = (method == "notl" || method == "tl") ? std::vector<double>{0.0} : pens;
    for (const auto& s : *sc) {
      run.scenario_by_id[s.id] = s;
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
          t.task.set_policy_path(*policy);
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
  run_ = std::move(run);
  return Status::Ok();
}

void Server::Schedule() {
  if (!RetryStore()) return;  // nothing is scheduled while the store cannot be written
  if (!run_) {
    for (auto& job : store_->ActiveJobs()) {
      if (job.state() != mtc::v1::JOB_STATE_QUEUED && job.state() != mtc::v1::JOB_STATE_RUNNING) {
        continue;
      }
      // Jobs start, strictly oldest first, once the members they need exist:
      // a train job a learner and a worker, an eval job a worker.
      size_t learners = 0, workers = 0;
      for (const auto& [id, m] : members_) {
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
  if (!run_) return;
  if (run_->is_train)
    ScheduleTrain();
  else
    ScheduleEval();
}

void Server::ScheduleTrain() {
  auto job = store_->GetJob(run_->job_id);
  if (!job.ok()) return;
  const auto& spec = job->train();
  // Budgets the server watches (the learner enforces updates and wall time
  // itself): env steps, and wall time as a backstop.
  double elapsed = std::chrono::duration<double>(Clock::now() - run_->started).count();
  bool over = (spec.max_env_steps() > 0 && JobEnvSteps() >= spec.max_env_steps()) ||
              (spec.max_wall_s() > 0 && elapsed > spec.max_wall_s() + 120);
  if (over && !run_->finishing && !run_->learner.empty()) {
    run_->finishing = true;
    Event(run_->job_id, "budget reached: asking the learner to finish");
    // Withdrawing the learner's assignment makes it write its final
    // checkpoint and policy and release; the release completes the job.
    for (auto& [id, m] : members_) {
      if (m.assignment && m.assignment->job_id() == run_->job_id) {
        if (m.assignment->has_learn()) {
          run_->finishing_assignment = m.assignment->assignment_id();
          run_->finishing_learner = id;
        }
        m.assignment.reset();
      }
    }
  }
  if (run_->final_eval) return SchedulePeriodic();
  if (run_->finishing) return;
  if (run_->learner.empty()) {
    for (auto& [id, m] : members_) {
      if (m.role != mtc::v1::MEMBER_ROLE_LEARNER || m.assignment) continue;
      mtc::v1::Assignment a;
      a.set_job_id(run_->job_id);
      a.set_assignment_id(NewAssignmentId());
      a.set_incarnation(incarnation_);
      auto* learn = a.mutable_learn();
      *learn->mutable_spec() = spec;
      learn->set_leases_enforced(true);
      learn->set_artifact_dir(ArtifactDir(run_->job_id));
      for (const auto& [key, name] : options_.allowed_members)
        learn->add_curve_allowed_members(key);
      if (spec.max_wall_s() > 0)
        learn->set_max_wall_s_left(std::max(1.0, spec.max_wall_s() - elapsed));
      if (auto ckpt = ArtifactPath(run_->job_id, "checkpoint"); ckpt && fs::exists(*ckpt)) {
        learn->set_checkpoint_path(*ckpt);
      }
      m.assignment = a;
      run_->learner = id;
      run_->learner_ready = false;
      Event(run_->job_id, "learner " + id + " assigned" +
                              (learn->checkpoint_path().empty()
                                   ? ""
                                   : " (resuming from " + learn->checkpoint_path() + ")"));
      break;
    }
    return;
  }
  if (!run_->learner_ready) return;
  SchedulePeriodic();
  if (!run_) return;
  size_t want = spec.workers() ? spec.workers() : members_.size();
  size_t have = 0;
  for (auto& [id, m] : members_) {
    if (m.assignment && m.assignment->job_id() == run_->job_id && m.assignment->has_train()) ++have;
  }
  for (auto& [id, m] : members_) {
    if (have >= want) break;
    if (m.role != mtc::v1::MEMBER_ROLE_WORKER || m.assignment) continue;
    mtc::v1::Assignment a;
    a.set_job_id(run_->job_id);
    a.set_assignment_id(NewAssignmentId());
    a.set_incarnation(incarnation_);
    auto* tw = a.mutable_train();
    *tw->mutable_spec() = spec;
    for (const auto& s : run_->scenarios) tw->add_scenario_dirs(s.dir);
    *tw->mutable_learner() = run_->endpoints;
    tw->set_seed(spec.seed() * 1000ULL + (++run_->worker_seq));
    m.assignment = a;
    m.assigned_at = Clock::now();
    m.env_steps = 0;
    m.episodes = 0;
    m.transitions = 0;
    ++have;
    Event(run_->job_id,
          "worker " + id + " assigned " + std::to_string(run_->scenarios.size()) + " scenarios");
  }
}

void Server::ScheduleEval() {
  bool all_done = true;
  for (auto& t : run_->tasks) all_done &= t.done;
  if (all_done) return CompleteEval();
  auto job = store_->GetJob(run_->job_id);
  if (!job.ok()) return;
  size_t want = job->eval().workers() ? job->eval().workers() : members_.size();
  size_t busy = 0;
  for (auto& [id, m] : members_) {
    if (m.assignment && m.assignment->job_id() == run_->job_id) ++busy;
  }
  for (auto& [id, m] : members_) {
    if (busy >= want) break;
    if (m.role != mtc::v1::MEMBER_ROLE_WORKER || m.assignment) continue;
    EvalTaskState* next = nullptr;
    for (auto& t : run_->tasks) {
      if (!t.done && t.member.empty()) {
        next = &t;
        break;
      }
    }
    if (!next) break;
    mtc::v1::Assignment a;
    a.set_job_id(run_->job_id);
    a.set_assignment_id(NewAssignmentId());
    a.set_incarnation(incarnation_);
    auto* ew = a.mutable_eval();
    *ew->mutable_spec() = job->eval();
    *ew->add_tasks() = next->task;
    next->member = id;
    m.assignment = a;
    ++busy;
  }
}

void Server::MaybeStartPeriodic() {
  if (!run_ || !run_->periodic.empty() || run_->newest_snapshot.empty() ||
      run_->newest_snapshot_updates <= run_->evaluated_updates) {
    return;
  }
  auto job = store_->GetJob(run_->job_id);
  if (!job.ok()) return;
  const auto& spec = job->train();
  run_->periodic_updates = run_->newest_snapshot_updates;
  run_->periodic_policy = run_->newest_snapshot;
  const std::string u = std::to_string(run_->periodic_updates);
  for (const auto& s : run_->eval_scenarios) run_->scenario_by_id[s.id] = s;
  for (auto& planned : PeriodicTasks(spec, run_->eval_scenarios, run_->periodic_updates,
                                     run_->periodic_policy)) {
    EvalTaskState t;
    t.task = std::move(planned.task);
    t.label = std::move(planned.label);
    run_->periodic.push_back(std::move(t));
  }
  if (!run_->tl_reference_started) {
    // TL once, unless a resumed job has its results already.
    bool stored = false;
    for (const auto& m : store_->Results(run_->job_id)) stored |= m.method() == kPeriodicTlMethod;
    run_->tl_reference_started = true;
    if (!stored) {
      for (auto& planned : PeriodicTlTasks(spec, run_->eval_scenarios)) {
        EvalTaskState t;
        t.task = std::move(planned.task);
        t.label = std::move(planned.label);
        run_->periodic.push_back(std::move(t));
      }
    }
  }
  Event(run_->job_id, "periodic evaluation of the policy at " + u +
                          " updates: " + std::to_string(run_->periodic.size()) + " episodes on " +
                          std::to_string(run_->eval_scenarios.size()) + " scenarios");
}

void Server::SchedulePeriodic() {
  if (run_->periodic.empty()) return;
  EvalTaskState* next = nullptr;
  for (auto& t : run_->periodic) {
    if (!t.member.empty()) return;  // one episode at a time, on one worker
    if (!t.done && !next) next = &t;
  }
  if (!next) return;
  // An idle worker if there is one; else one is borrowed from training (its
  // share of the env steps so far is kept) and given back afterwards.
  Member* chosen = nullptr;
  for (auto& [id, m] : members_) {
    if (m.role == mtc::v1::MEMBER_ROLE_WORKER && !m.assignment) {
      chosen = &m;
      break;
    }
  }
  if (!chosen) {
    for (auto it = members_.rbegin(); it != members_.rend(); ++it) {
      auto& m = it->second;
      if (m.assignment && m.assignment->job_id() == run_->job_id && m.assignment->has_train()) {
        chosen = &m;
        break;
      }
    }
    if (!chosen) return;
    run_->env_steps_done += chosen->env_steps;
    chosen->env_steps = 0;
  }
  auto job = store_->GetJob(run_->job_id);
  if (!job.ok()) return;
  mtc::v1::Assignment a;
  a.set_job_id(run_->job_id);
  a.set_assignment_id(NewAssignmentId());
  a.set_incarnation(incarnation_);
  auto* ew = a.mutable_eval();
  ew->mutable_spec()->set_horizon_steps(next->task.horizon_steps());
  *ew->mutable_spec()->mutable_env() = job->train().env();
  *ew->add_tasks() = next->task;
  next->member = chosen->id;
  chosen->assignment = a;
}

void Server::CompletePeriodic() {
  std::vector<mtc::v1::EpisodeMetrics> eps;
  auto results = store_->Results(run_->job_id);
  const std::string label = "policy@" + std::to_string(run_->periodic_updates);
  for (auto& m : results) {
    if (m.method() == label) eps.push_back(std::move(m));
  }
  const uint64_t updates = run_->periodic_updates;
  const std::string policy = run_->periodic_policy;
  run_->periodic.clear();
  run_->evaluated_updates = std::max(run_->evaluated_updates, updates);
  const mtc::v1::EvalRow* all = nullptr;
  auto rows = AggregateRows(eps);
  for (const auto& r : rows) {
    if (r.subset() == "all") all = &r;
  }
  char msg[300];
  if (!all) {
    std::snprintf(msg, sizeof(msg),
                  "periodic evaluation at %llu updates: no successful episode (%zu run)",
                  static_cast<unsigned long long>(updates), eps.size());
    Event(run_->job_id, msg);
    return NextPeriodic();
  }
  // TL on the same scenarios: the bar a snapshot must meet.
  const auto tl = TlReference(results);
  const int tier = SnapshotTier(*all, tl ? &*tl : nullptr);
  const bool better = BetterSnapshot(tier, *all, run_->has_best, run_->best_tier,
                                     run_->best_throughput, run_->best_wait,
                                     run_->best_collisions);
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
  Event(run_->job_id, msg2, e);
  if (better) {
    // The best snapshot is copied (snapshots are the learner's files) and
    // becomes the "best" artifact, resolvable as job:<id>:best.
    const std::string best = (fs::path(ArtifactDir(run_->job_id)) / "best_policy.pb").string();
    auto data = RegularFileIn(ArtifactDir(run_->job_id), policy)
                    ? ReadFile(policy)
                    : StatusOr<std::string>(InvalidArgument(
                          policy + " is not a regular file in the job's artifact directory"));
    Status st = data.ok() ? WriteFileAtomic(best, *data) : data.status();
    if (!st.ok()) {
      return FinishJob(mtc::v1::JOB_STATE_FAILED,
                       "cannot write the best policy " + best + ": " + st.message());
    }
    if (auto w = store_->PutArtifact(run_->job_id, "best", best); !w.ok()) {
      StoreFailed("the best artifact of " + run_->job_id, w);
    }
    run_->has_best = true;
    run_->best_tier = tier;
    run_->best_collisions = all->collisions_per_1000();
    run_->best_throughput = all->throughput_rate_e3();
    run_->best_wait = all->avg_wait_s();
  }
  NextPeriodic();
}

void Server::NextPeriodic() {
  if (!run_) return;
  MaybeStartPeriodic();
  if (run_->final_eval && run_->periodic.empty()) FinishJob(mtc::v1::JOB_STATE_SUCCEEDED, "");
}

void Server::TrainingDone() {
  const std::string policy = (fs::path(ArtifactDir(run_->job_id)) / "policy.pb").string();
  const bool has_policy = RegularFileIn(ArtifactDir(run_->job_id), policy);
  if (has_policy) {
    if (auto w = store_->PutArtifact(run_->job_id, "policy", policy); !w.ok()) {
      StoreFailed("the policy artifact of " + run_->job_id, w);
    }
  }
  run_->learner.clear();
  run_->learner_ready = false;
  if (!has_policy || run_->eval_scenarios.empty()) {
    return FinishJob(mtc::v1::JOB_STATE_SUCCEEDED, "");
  }
  // Training workers stop; an evaluation episode in flight goes on.
  for (auto& [id, m] : members_) {
    if (m.assignment && m.assignment->job_id() == run_->job_id && m.assignment->has_train()) {
      run_->env_steps_done += m.env_steps;
      m.env_steps = 0;
      m.assignment.reset();
    }
  }
  run_->final_eval = true;
  if (run_->updates > run_->newest_snapshot_updates) {
    run_->newest_snapshot = policy;
    run_->newest_snapshot_updates = run_->updates;
  }
  Event(run_->job_id, "training finished after " + std::to_string(run_->updates) +
                          " updates: evaluating the final policy");
  NextPeriodic();
}

void Server::CompleteEval() {
  mtc::v1::EvalReport report;
  report.set_job_id(run_->job_id);
  for (auto& m : store_->Results(run_->job_id)) *report.add_episodes() = std::move(m);
  FillRows(&report);
  std::string dir = ArtifactDir(run_->job_id);
  std::string pb = (fs::path(dir) / "report.pb").string();
  std::string md = (fs::path(dir) / "report.md").string();
  auto st = WriteFileAtomic(pb, report.SerializeAsString());
  if (st.ok()) st = WriteFileAtomic(md, FormatMarkdown(report, true));
  if (!st.ok()) return FinishJob(mtc::v1::JOB_STATE_FAILED, "cannot write report: " + st.message());
  if (auto w = store_->PutArtifact(run_->job_id, "report", md); !w.ok()) {
    StoreFailed("the report artifact of " + run_->job_id, w);
  }
  size_t failed = 0;
  std::string first_error;
  for (const auto& e : report.episodes()) {
    if (e.failed() && first_error.empty()) first_error = e.scenario_id() + ": " + e.error();
    failed += e.failed();
  }
  // An evaluation is a result only when most of its episodes ran: more than
  // half failed (all, when a worker cannot read its scenarios) is a failure.
  if (failed > 0 && 2 * failed > static_cast<size_t>(report.episodes_size())) {
    return FinishJob(mtc::v1::JOB_STATE_FAILED,
                     std::to_string(failed) + " of " + std::to_string(report.episodes_size()) +
                         " episodes failed (more than half); first: " + Printable(first_error));
  }
  FinishJob(mtc::v1::JOB_STATE_SUCCEEDED,
            failed ? std::to_string(failed) + " episodes failed (left out of the means)" : "");
}

}  // namespace mtc::server
