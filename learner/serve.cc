#include "learner/serve.h"

#include "common/observation_layout.h"

#include <spdlog/spdlog.h>

#include <csignal>
#include <filesystem>
#include <iostream>
#include <set>
#include <thread>

#include "common/flags.h"
#include "cluster/member_agent.h"
#include "cluster/transfer.h"
#include "learner/learner_service.h"

namespace mtc::learner {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;

std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop = true; }

// CURVE of the learner's data sockets: the member's own key pair, the
// server's member allow-list from the assignment plus --curve-allow-members.
struct LearnerSecurity {
  transport::SocketSecurity sockets;  // keys, allow_plain_remote
  transport::AllowList extra_members;
  transport::ZapHandler* zap = nullptr;  // set when sockets.curve()
};

// The job's files live in this learner's own home; the server gets them
// by upload (UploadArtifact), never by path.
StatusOr<fs::path> JobDir(const mtc::v1::Assignment& a, const std::string& home) {
  const auto& work = a.learn();
  const std::string& job = a.job_id();
  const std::string storage = work.storage_key().empty() ? job : work.storage_key();
  if (storage.empty() || storage.size() > 128 ||
      storage.find_first_not_of(
          "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.") != std::string::npos ||
      storage[0] == '.') {
    return InvalidArgument("LearnWork.storage_key '" + storage + "' is not a plain name");
  }
  return fs::path(home) / "jobs" / storage;
}

// The data sockets' security; with CURVE, who may connect to them.
Status SecureSockets(const mtc::v1::LearnWork& work, const LearnerSecurity& security,
                     LearnerServiceOptions& opt) {
  opt.security = security.sockets;
  opt.security.server_key.clear();
  opt.security.zap_domain = transport::kMembersDomain;
  if (security.zap != nullptr) {
    transport::AllowList members = security.extra_members;
    for (const auto& key : work.curve_allowed_members()) {
      MTC_RETURN_IF_ERROR(transport::ValidateCurveKey(key, "LearnWork.curve_allowed_members"));
      members.emplace(key, "member " + key.substr(0, 8));
    }
    if (members.empty()) {
      return FailedPrecondition(
          "this learner has CURVE keys but no member may connect to its data sockets: the "
          "server sent no member allow-list and --curve-allow-members is not given");
    }
    security.zap->Allow(transport::kMembersDomain, std::move(members));
  }
  return Status::Ok();
}

// What the policy is trained under (rules, observation, safety, reward) and
// the SAC config it sizes.
Status ConfigurePolicy(const mtc::v1::TrainSpec& spec, LearnerServiceOptions& opt) {
  opt.config = spec.sac();
  // What the policy is trained under, recorded in every policy file; its
  // observation sizes the networks.
  const auto& env = spec.env();
  opt.rules = env.rules().empty() ? "mtc" : env.rules();
  // An explicit observation fixes obs_dim; without one, a given sac.obs_dim
  // stands (the server refuses a mismatch with real workers at submission).
  opt.observation = env.observation().empty() ? "paper" : env.observation();
  const bool explicit_observation = !env.observation().empty();
  opt.safety = env.safety().empty() ? "off" : env.safety();
  opt.learning_reward = env.learning_reward().empty()
                            ? (opt.rules == "paper" ? "global" : "local")
                            : env.learning_reward();
  const int obs_dim = ObservationDimOf(opt.observation);
  if (obs_dim < 0) {
    return InvalidArgument("env.observation: unknown observation '" + opt.observation +
                           "' (want paper|conflict)");
  }
  if (explicit_observation && opt.config.obs_dim() != 0 &&
      opt.config.obs_dim() != static_cast<uint32_t>(obs_dim)) {
    return InvalidArgument("sac.obs_dim " + std::to_string(opt.config.obs_dim()) +
                           " does not match env.observation '" + opt.observation + "' (" +
                           std::to_string(obs_dim) + " floats)");
  }
  if (explicit_observation || opt.config.obs_dim() == 0) {
    opt.config.set_obs_dim(static_cast<uint32_t>(obs_dim));
  }
  return Status::Ok();
}

// The job's budgets, artifact paths and pacing.
void ConfigureRun(const mtc::v1::Assignment& a, const cluster::WorkContext& ctx,
                  const fs::path& local, LearnerServiceOptions& opt) {
  const auto& work = a.learn();
  const auto& spec = work.spec();
  // Training jobs keep about an hour of transitions (the paper's 5e4 held a
  // third of one episode at ~160 RVs).
  if (opt.config.replay_capacity() == 0) opt.config.set_replay_capacity(1000000);
  if (spec.checkpoint_every() > 0) opt.config.set_checkpoint_every(spec.checkpoint_every());
  if (opt.config.seed() == 0) opt.config.set_seed(spec.seed());
  opt.job_id = a.job_id();
  opt.member_id = ctx.member_id();
  opt.max_updates = spec.max_updates();
  opt.max_wall_s = work.max_wall_s_left() > 0 ? work.max_wall_s_left() : spec.max_wall_s();
  opt.checkpoint_dir = (local / "checkpoints").string();
  opt.policy_out = (local / "policy.pb").string();
  // Snapshots for the server's periodic evaluation (TrainSpec.eval_every_updates).
  opt.snapshot_every = spec.eval_every_updates();
  opt.snapshot_dir = (local / "snapshots").string();
  opt.metrics_every_s = 2;
  // Workers are paced at the source (worker/train_loop.h): with "block" the
  // learner stops reading when its samples-per-insert limiter says so, the
  // workers' small queues (4 batches + PUSH HWM 2) fill and their
  // simulations wait, so the learner gets the CPU and what reaches the replay
  // is seconds old. (Before pacing, "block" with HWM 64 queues held minutes
  // of stale transitions: a mean policy lag of ~145 versions.) "drop" stays
  // available in TrainSpec.sac.flood_policy.
  if (opt.config.flood_policy().empty()) opt.config.set_flood_policy("block");
  opt.hwm = 2;
}

// Resume from the server's copy of the job's newest checkpoint
// (LearnWork.checkpoint, fetched by hash: a learner restarted on any host)
// when the server offers one; a copy that cannot be had fails the
// assignment (the server gives it again) rather than training from zero
// beside a job that has progress. This learner's own newest checkpoint is
// used only when the server has none (it may be one the server never got:
// a learner that died before its first upload). The server's copy lags
// the newest checkpoint by at most one upload. Returns where it resumed
// from ("" when it starts from zero).
StatusOr<std::string> Resume(const mtc::v1::LearnWork& work, cluster::WorkContext& ctx,
                             const std::string& job, const std::string& home,
                             LearnerServiceOptions& opt) {
  std::string resumed_from;
  StatusOr<mtc::v1::Checkpoint> cp = NotFound("no checkpoint");
  if (work.has_checkpoint()) {
    cluster::ContentCache cache((fs::path(home) / "cache").string(), 2ull << 30);
    auto pin = cache.Ensure(work.checkpoint(), cluster::ServerFetcher(ctx, job));
    if (!pin.ok()) {
      return Status(pin.status().code(), "cannot fetch the server's checkpoint " +
                                             work.checkpoint().id() + ": " +
                                             pin.status().message());
    }
    cp = LoadCheckpoint(pin->file(work.checkpoint().files(0).name()));
    if (!cp.ok()) {
      return Status(cp.status().code(), "the server's checkpoint " + work.checkpoint().id() + ": " +
                                            cp.status().message());
    }
    resumed_from = "server:" + work.checkpoint().id();
    // Checkpoints of this home beyond the server's copy (written by a
    // learner here that died before uploading them) are of a run this
    // one does not continue: dropped, so that this run's own are kept.
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(opt.checkpoint_dir, ec)) {
      if (e.path().filename().string().rfind("ckpt-", 0) == 0) fs::remove(e.path(), ec);
    }
  } else {
    cp = LoadLatestCheckpoint(opt.checkpoint_dir, &resumed_from);
  }
  if (cp.ok()) {
    spdlog::info("resuming job {} from update {} ({})", job, cp->updates(), resumed_from);
    opt.resume = std::move(cp).value();
  } else {
    resumed_from.clear();
  }
  return resumed_from;
}

std::set<std::pair<std::string, std::string>> LeasesOf(const mtc::v1::LearnWork& w) {
  std::set<std::pair<std::string, std::string>> out;
  for (const auto& l : w.leases()) out.emplace(l.member_id(), l.assignment_id());
  return out;
}

// Uploads of what the service wrote, each file once; the report names
// what the server holds. UploadFile retries each with backoff. The
// checkpoints and snapshots of the periodic reports try briefly (they run
// on the training thread, and one still refused is tried again with the
// next report: a restarting server must not stall training for long); the
// first checkpoint and the final policy get the full retries, and without
// them on the server the assignment fails.
class JobUploads {
 public:
  JobUploads(cluster::WorkContext& ctx, const std::string& job) : ctx_(ctx), job_(job) {}

  // The artifact name of `path` under `subdir` once the server holds it,
  // "" when the upload failed (its status in *failed) or there is no path.
  std::string Upload(const std::string& path, const char* subdir, std::string* done,
                     Status* failed = nullptr,
                     const cluster::UploadRetry& retry = cluster::UploadRetry()) {
    if (path.empty()) return "";
    const std::string f = fs::path(path).filename().string();
    const std::string name = subdir[0] ? std::string(subdir) + "/" + f : f;
    if (*done == path) return name;
    Status st = cluster::UploadFile(ctx_, job_, name, path, &stats, retry);
    if (!st.ok()) {
      spdlog::warn("upload of {} failed: {}", name, st.ToString());
      if (failed) *failed = st;
      return "";
    }
    *done = path;
    return name;
  }

  cluster::UploadStats stats;
  std::string checkpoint, snapshot, policy;  // the paths uploaded last
  const cluster::UploadRetry must_arrive;
  const cluster::UploadRetry next_report_retries{2, std::chrono::milliseconds(200),
                                                 std::chrono::milliseconds(200)};

 private:
  cluster::WorkContext& ctx_;
  const std::string& job_;
};

// A LearnerProgress with what the server now holds. The final report
// returns whether the final policy reached the server.
Status ReportProgress(cluster::WorkContext& ctx, const mtc::v1::Assignment& a,
                      const LearnerServiceOptions& opt, LearnerService& service,
                      JobUploads& uploads, const mtc::v1::LearnerMetrics& m, bool final_report) {
  const std::string& job = a.job_id();
  Status policy_upload;
  mtc::v1::LearnerProgress p;
  p.set_member_id(ctx.member_id());
  p.set_job_id(a.job_id());
  *p.mutable_metrics() = m;
  const cluster::UploadRetry& retry =
      final_report ? uploads.must_arrive : uploads.next_report_retries;
  p.set_checkpoint_path(uploads.Upload(service.last_checkpoint_path(), "checkpoints",
                                       &uploads.checkpoint, nullptr, retry));
  if (final_report) {
    if (!fs::exists(opt.policy_out)) {
      policy_upload = Internal("the learner of " + job + " finished without its final policy " +
                               opt.policy_out);
    } else {
      p.set_policy_path(
          uploads.Upload(opt.policy_out, "", &uploads.policy, &policy_upload, uploads.must_arrive));
    }
  }
  p.set_snapshot_path(
      uploads.Upload(service.last_snapshot_path(), "snapshots", &uploads.snapshot, nullptr, retry));
  (void)ctx.Report(p);  // best effort: the server may be restarting
  return policy_upload;
}

// The service loop blocks this thread; a watcher turns a withdrawn
// assignment (job cancelled, budget reached on the server) into a stop.
// It also passes the server's lease updates (workers assigned to and
// withdrawn from the job) to the service.
Status RunWatched(cluster::WorkContext& ctx, LearnerService& service,
                  std::set<std::pair<std::string, std::string>> leases) {
  std::atomic<bool> stop{false}, done{false};
  std::thread watcher([&] {
    while (!done) {
      if (ctx.cancelled()) stop = true;
      if (auto latest = ctx.Latest(); latest && latest->has_learn()) {
        auto now = LeasesOf(latest->learn());
        if (now != leases) {
          leases = now;
          service.SetLeases(std::move(now));
        }
      }
      std::this_thread::sleep_for(50ms);
    }
  });
  Status st = service.Run(&stop);
  done = true;
  watcher.join();
  return st;
}

// Phases: the job's directory and options, resume, the service with its
// first checkpoint on the server, LearnerReady, training, the final policy.
Status RunLearn(zmq::context_t& zctx, const std::string& bind_host, const mtc::v1::Assignment& a,
                cluster::WorkContext& ctx, const LearnerSecurity& security,
                const std::string& home) {
  const auto& work = a.learn();
  const std::string& job = a.job_id();
  auto local = JobDir(a, home);
  if (!local.ok()) return local.status();
  LearnerServiceOptions opt;
  opt.bind_host = bind_host;
  MTC_RETURN_IF_ERROR(SecureSockets(work, security, opt));
  MTC_RETURN_IF_ERROR(ConfigurePolicy(work.spec(), opt));
  ConfigureRun(a, ctx, *local, opt);
  auto resumed_from = Resume(work, ctx, job, home, opt);
  if (!resumed_from.ok()) return resumed_from.status();
  opt.leases_enforced = work.leases_enforced();
  opt.leases = LeasesOf(work);
  auto svc = LearnerService::Create(zctx, opt);
  if (!svc.ok()) return svc.status();
  // A first checkpoint before any work: a job whose artifact directory cannot
  // be written (disk full, read-only) fails now, naming the path, instead of
  // after minutes of training that could never be resumed.
  auto first = (*svc)->WriteCheckpoint();
  if (!first.ok()) return first.status();
  JobUploads uploads(ctx, job);
  if (auto name =
          uploads.Upload((*svc)->last_checkpoint_path(), "checkpoints", &uploads.checkpoint);
      name.empty()) {
    return Unavailable("the server did not take this learner's first checkpoint of " + job +
                       " (see the log); not training what could not be resumed");
  }
  MTC_RETURN_IF_ERROR((*svc)->Bind());
  mtc::v1::LearnerReady ready;
  ready.set_member_id(ctx.member_id());
  ready.set_job_id(a.job_id());
  *ready.mutable_endpoints() = (*svc)->endpoints();
  if (opt.resume) {
    ready.set_resumed_from_updates(opt.resume->updates());
    ready.set_resumed_from(*resumed_from);
  }
  MTC_RETURN_IF_ERROR(ctx.Report(ready));

  LearnerService& service = **svc;
  // Runs on this thread (inside Run), so the cluster socket keeps one owner.
  service.on_metrics = [&](const mtc::v1::LearnerMetrics& m) {
    (void)ReportProgress(ctx, a, opt, service, uploads, m, false);
  };
  MTC_RETURN_IF_ERROR(RunWatched(ctx, service, opt.leases));
  // A job's result is its final policy: one the server does not hold fails
  // the assignment, naming the artifact (the server retries the learner
  // from its last checkpoint, then fails the job with this reason).
  if (Status final_upload =
          ReportProgress(ctx, a, opt, service, uploads, service.TakeMetrics(), true);
      !final_upload.ok()) {
    return Status(final_upload.code(), "the final policy (artifact policy.pb) of " + job +
                                           " did not reach the server: " + final_upload.message());
  }
  spdlog::info("learner for {} finished after {} updates; uploaded {} files, {} bytes in {:.2f} s",
               a.job_id(), service.trainer().sac().updates(), uploads.stats.files,
               uploads.stats.bytes, uploads.stats.seconds);
  return Status::Ok();
}

}  // namespace

int ServeMain(int argc, char** argv) {
  Flags f("mtc-learner serve", "mtc-learner serve --server ENDPOINT [--member-id ID]",
          "Joins an mtc-server cluster as a learner and runs its training jobs until "
          "SIGINT/SIGTERM.");
  f.Add("server", "tcp://127.0.0.1:7701", "cluster API endpoint of mtc-server");
  f.Add("member-id", "", "member id (default host:pid:learner:<random>)");
  f.Add("bind-host", "127.0.0.1",
        "interface (address or name, e.g. eth0) the data sockets bind; its address is advertised "
        "to workers");
  f.Add("health-file", "", "rewrite this file after every heartbeat the server answers (probes)");
  f.Add("home", "",
        "this learner's own directory: jobs/<server home id>-<job>/ (checkpoints, snapshots, policy) "
        "and cache/ "
        "(default $MTC_MEMBER_HOME, else ~/.cache/mtc)");
  transport::AddCurveFlags(f, /*connects=*/true);
  f.Add("curve-allow-members", "",
        "file of worker public keys allowed on the data sockets, besides the server's list");
  f.AddBool("allow-plain-remote", false,
            "accept a --bind-host beyond loopback without CURVE (unauthenticated plain text)");
  f.EnableConfig();  // --config FILE: these options as `name = value` lines
  if (auto rc = f.Parse(argc, argv, 2)) return *rc;
  auto curve = transport::CurveFromFlags(f, /*connects=*/true);
  if (!curve.ok()) {
    std::cerr << "mtc-learner serve: " << curve.status().ToString() << "\n";
    return 2;
  }
  LearnerSecurity security;
  security.sockets = *curve;
  security.sockets.allow_plain_remote = f.GetBool("allow-plain-remote");
  if (!f.Get("curve-allow-members").empty()) {
    auto list = transport::ReadAllowList(f.Get("curve-allow-members"));
    if (!list.ok()) {
      std::cerr << "mtc-learner serve: --curve-allow-members: " << list.status().ToString() << "\n";
      return 2;
    }
    security.extra_members = *list;
  }
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  zmq::context_t ctx;
  std::unique_ptr<transport::ZapHandler> zap;
  if (security.sockets.curve()) {
    auto z = transport::ZapHandler::Start(ctx);
    if (!z.ok()) {
      std::cerr << "mtc-learner serve: " << z.status().ToString() << "\n";
      return 1;
    }
    zap = std::move(z).value();
    security.zap = zap.get();
  }
  cluster::MemberOptions opt;
  opt.server = f.Get("server");
  opt.role = mtc::v1::MEMBER_ROLE_LEARNER;
  opt.member_id = f.Get("member-id");
  opt.health_file = f.Get("health-file");
  opt.security = *curve;
  cluster::MemberAgent agent(ctx, opt);
  const std::string bind_host = f.Get("bind-host");
  const std::string home = f.Get("home").empty() ? cluster::DefaultMemberHome() : f.Get("home");
  spdlog::info("learner home {}", home);
  auto st = agent.Run(
      [&](const mtc::v1::Assignment& a, cluster::WorkContext& wc) -> Status {
        if (!a.has_learn()) {
          return InvalidArgument("a learner cannot run assignment " + a.assignment_id());
        }
        return RunLearn(ctx, bind_host, a, wc, security, home);
      },
      &g_stop);
  if (!st.ok()) {
    std::cerr << "mtc-learner serve: " << st.ToString() << "\n";
    return 1;
  }
  return 0;
}

}  // namespace mtc::learner
