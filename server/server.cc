// The Server's wiring: construction, the home lock, Init (store, home id,
// sockets, server.json, interrupted jobs), the loop, and the client API's
// dispatch. The rest of Server is grouped by concern (server.h).
#include "server/server.h"

#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <sys/file.h>
#include <unistd.h>

#include <cctype>
#include <cstring>
#include <filesystem>

#include "common/file_util.h"

namespace mtc::server {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

Server::Server(ServerOptions options, ScenarioResolver resolver)
    : options_(std::move(options)),
      resolver_(std::move(resolver)),
      members_(RandomHex(8), options_.heartbeat_interval, options_.liveness),
      artifacts_(options_.home, options_.policy_dirs),
      log_((fs::path(options_.home) / "jobs.sqlite").string(), artifacts_),
      jobs_(options_, resolver_, members_, artifacts_, content_, log_) {}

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
  log_.set_store(store_.get());
  MTC_RETURN_IF_ERROR(InitHomeId());
  jobs_.Attach(store_.get(), home_id_);
  MTC_RETURN_IF_ERROR(BindSockets());
  std::string json = "{\"client\":\"" + client_endpoint_ + "\",\"cluster\":\"" + cluster_endpoint_ +
                     "\",\"pid\":" + std::to_string(getpid()) + ",\"incarnation\":\"" +
                     members_.incarnation() + "\",\"curve_server_key\":\"" +
                     options_.curve.keys.public_key + "\"}\n";
  MTC_RETURN_IF_ERROR(WriteFileAtomic((fs::path(options_.home) / "server.json").string(), json));
  RequeueInterrupted();
  spdlog::info("mtc-server: client API {}, cluster API {}, home {}", client_endpoint_,
               cluster_endpoint_, options_.home);
  return Status::Ok();
}

// A random id of this home, made once: learners keep a job's files under
// it (LearnWork.storage_key), so that job ids of different servers never
// meet in one learner's home.
Status Server::InitHomeId() {
  const std::string path = (fs::path(options_.home) / "home-id").string();
  auto id = ReadFile(path);
  std::string v = id.ok() ? *id : "";
  while (!v.empty() && std::isspace(static_cast<unsigned char>(v.back()))) v.pop_back();
  if (v.size() != 16 || v.find_first_not_of("0123456789abcdef") != std::string::npos) {
    v = RandomHex(8);
    MTC_RETURN_IF_ERROR(WriteFileAtomic(path, v + "\n"));
  }
  home_id_ = v;
  return Status::Ok();
}

Status Server::BindSockets() {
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
  return Status::Ok();
}

// Jobs that were running when the server stopped are queued again at the
// front: the scheduler resumes them (train from the last checkpoint, eval
// keeping the results already stored).
void Server::RequeueInterrupted() {
  for (auto& job : store_->ActiveJobs()) {
    if (job.state() == mtc::v1::JOB_STATE_RUNNING) {
      job.set_state(mtc::v1::JOB_STATE_QUEUED);
      if (auto st = store_->UpdateJob(job); !st.ok()) {
        log_.StoreFailed("the state of " + job.job_id(), st);
      }
      log_.Event(job.job_id(), "server restarted: job will resume");
    }
  }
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
    jobs_.MemberLost(*m, "process exited: " + how);
    members_.Erase(name);
  }
  jobs_.ExpireMembers();
  jobs_.Schedule();
  jobs_.UpdateLeases();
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

}  // namespace mtc::server
