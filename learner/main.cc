// mtc-learner: the SAC learner process (see learner/learner_service.h).
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "common/file_util.h"
#include "common/flags.h"
#include "common/log.h"
#include "learner/learner_service.h"
#include "learner/serve.h"

namespace {

std::atomic<bool> g_stop{false};

void OnSignal(int) { g_stop.store(true); }

bool ParseSizes(const std::string& text, std::vector<uint32_t>* out) {
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    char* end = nullptr;
    long v = std::strtol(item.c_str(), &end, 10);
    if (item.empty() || *end != '\0' || v <= 0 || v > 65536) return false;
    out->push_back(static_cast<uint32_t>(v));
  }
  return !out->empty();
}

std::set<std::string> ParseList(const std::string& text) {
  std::set<std::string> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    if (!item.empty()) out.insert(item);
  }
  return out;
}

// The standalone learner's options, and --config FILE for them (`name = value` lines).
void AddFlags(mtc::Flags* flags) {
  flags->Add("bind-host", "127.0.0.1", "interface the three sockets bind (tcp://HOST:*)");
  flags->Add("endpoints-file", "", "also write the endpoints JSON here (atomically)");
  flags->Add("max-updates", "0",
             "stop at this many gradient updates in total, resumed ones included (0: no limit)");
  flags->Add("max-wall-s", "0", "stop after this many seconds (0: no limit)");
  flags->Add("policy-out", "", "write the final policy (binary mtc.v1.PolicyWeights) here");
  flags->Add("checkpoint-dir", "", "write checkpoints (ckpt-<updates>.pb) into this directory");
  flags->Add("checkpoint-every", "10000", "checkpoint every N updates");
  flags->Add("resume", "", "resume from this checkpoint file, or the newest valid one in a dir");
  flags->Add("publish-every", "100", "publish weights every K updates");
  flags->Add("replay-capacity", "50000", "prioritized replay capacity (transitions)");
  flags->Add("min-replay", "1000", "transitions in the replay before the first update");
  flags->Add("batch-size", "256", "minibatch size");
  flags->Add("hidden", "256,256", "hidden layer sizes of actor and critics");
  flags->Add("obs-dim", "60", "observation size");
  flags->Add("act-dim", "1", "action size");
  flags->Add("lr", "3e-4", "Adam learning rate (actor, critics, temperature)");
  flags->Add("gamma", "0.99", "discount");
  flags->Add("samples-per-insert", "8",
             "target sampled/inserted ratio of the limiter (<= 0: no ratio limit)");
  flags->Add("spi-tolerance", "0", "limiter tolerance band in samples (0: 100 * batch size)");
  flags->Add("flood-policy", "drop",
             "when inserts outrun training: drop (read, drop, count: data stays fresh) or block "
             "(stop reading: senders' queues fill, data ages)");
  flags->Add("workers", "", "comma-separated worker ids to accept (empty: any named worker)");
  flags->Add("job-id", "", "job id recorded in weights and checkpoints");
  flags->Add("seed", "0", "random seed (network init, sampling, noise)");
  flags->Add("metrics-every-s", "10", "log metrics every S seconds");
  flags->Add("max-drain-ms", "2", "time slice for reading transitions between two updates");
  flags->Add("hwm", "64", "high-water mark (messages) of the PULL/PUB/ROUTER sockets");
  flags->AddBool("allow-plain-remote", false,
                 "accept a --bind-host beyond loopback (standalone sockets are never CURVE; use "
                 "`serve` for authenticated remote workers)");
  flags->EnableConfig();  // --config FILE: these options as `name = value` lines
}

// The service's options and SAC config from the flags; false (after saying
// why on stderr) when --hidden is not a list of sizes.
bool OptionsFromFlags(const mtc::Flags& flags, mtc::learner::LearnerServiceOptions* out) {
  mtc::learner::LearnerServiceOptions& opt = *out;
  opt.bind_host = flags.Get("bind-host");
  opt.max_updates = static_cast<uint64_t>(flags.GetInt("max-updates"));
  opt.max_wall_s = flags.GetDouble("max-wall-s");
  opt.policy_out = flags.Get("policy-out");
  opt.checkpoint_dir = flags.Get("checkpoint-dir");
  opt.metrics_every_s = flags.GetDouble("metrics-every-s");
  opt.allowed_workers = ParseList(flags.Get("workers"));
  opt.job_id = flags.Get("job-id");
  opt.max_drain_ms = flags.GetDouble("max-drain-ms");
  opt.hwm = static_cast<int>(flags.GetInt("hwm"));
  opt.security.allow_plain_remote = flags.GetBool("allow-plain-remote");

  auto& c = opt.config;
  std::vector<uint32_t> hidden;
  if (!ParseSizes(flags.Get("hidden"), &hidden)) {
    std::fprintf(stderr, "mtc-learner: --hidden must be comma-separated positive sizes, got '%s'\n",
                 flags.Get("hidden").c_str());
    return false;
  }
  for (uint32_t h : hidden) c.add_hidden(h);
  c.set_obs_dim(static_cast<uint32_t>(flags.GetInt("obs-dim")));
  c.set_act_dim(static_cast<uint32_t>(flags.GetInt("act-dim")));
  c.set_lr(static_cast<float>(flags.GetDouble("lr")));
  c.set_gamma(static_cast<float>(flags.GetDouble("gamma")));
  c.set_batch_size(static_cast<uint32_t>(flags.GetInt("batch-size")));
  c.set_replay_capacity(static_cast<uint64_t>(flags.GetInt("replay-capacity")));
  c.set_min_replay(static_cast<uint64_t>(flags.GetInt("min-replay")));
  const double spi = flags.GetDouble("samples-per-insert");
  c.set_samples_per_insert(spi <= 0 ? -1.0f : static_cast<float>(spi));
  c.set_spi_tolerance(static_cast<float>(flags.GetDouble("spi-tolerance")));
  c.set_flood_policy(flags.Get("flood-policy"));
  c.set_publish_every(static_cast<uint32_t>(flags.GetInt("publish-every")));
  c.set_checkpoint_every(static_cast<uint32_t>(flags.GetInt("checkpoint-every")));
  c.set_seed(static_cast<uint64_t>(flags.GetInt("seed")));
  return true;
}

// With --resume: the checkpoint into opt->resume; false (after logging why)
// when it cannot be loaded.
bool Resume(const mtc::Flags& flags, mtc::learner::LearnerServiceOptions* opt) {
  const std::string resume = flags.Get("resume");
  if (resume.empty()) return true;
  std::error_code ec;
  auto cp = std::filesystem::is_directory(resume, ec) ? mtc::learner::LoadLatestCheckpoint(resume)
                                                      : mtc::learner::LoadCheckpoint(resume);
  if (!cp.ok()) {
    spdlog::error("mtc-learner: cannot resume: {}", cp.status().ToString());
    return false;
  }
  // Budgets and I/O come from the flags; SAC config and state from the checkpoint.
  const auto& c = opt->config;
  auto cfg = cp->mutable_config();
  if (flags.IsSet("publish-every")) cfg->set_publish_every(c.publish_every());
  if (flags.IsSet("checkpoint-every")) cfg->set_checkpoint_every(c.checkpoint_every());
  spdlog::info("mtc-learner: resuming from {} at update {}, version {}", resume, cp->updates(),
               cp->policy_version());
  opt->resume = std::move(cp).value();
  return true;
}

// Creates and binds the service, announces its endpoints (stdout and
// --endpoints-file), then trains until the budget or a signal: the exit code.
int RunService(const mtc::Flags& flags, const mtc::learner::LearnerServiceOptions& opt) {
  zmq::context_t ctx(1);
  auto svc = mtc::learner::LearnerService::Create(ctx, opt);
  if (!svc.ok()) {
    spdlog::error("mtc-learner: {}", svc.status().ToString());
    return 1;
  }
  if (auto st = (*svc)->Bind(); !st.ok()) {
    spdlog::error("mtc-learner: {}", st.ToString());
    return 1;
  }
  const std::string json = mtc::learner::EndpointsJson((*svc)->endpoints());
  std::printf("%s\n", json.c_str());
  std::fflush(stdout);
  if (const std::string f = flags.Get("endpoints-file"); !f.empty()) {
    if (auto st = mtc::WriteFileAtomic(f, json + "\n"); !st.ok()) {
      spdlog::error("mtc-learner: {}", st.ToString());
      return 1;
    }
  }
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  mtc::Status st = (*svc)->Run(&g_stop);
  if (!st.ok()) {
    spdlog::error("mtc-learner: {}", st.ToString());
    return 1;
  }
  spdlog::info("mtc-learner: done after {} updates{}", (*svc)->trainer().sac().updates(),
               g_stop.load() ? " (signal)" : "");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc > 1 && std::string(argv[1]) == "serve") return mtc::learner::ServeMain(argc, argv);
  mtc::Flags flags(
      "mtc-learner",
      "mtc-learner --bind-host HOST [options]   (standalone)\n"
      "       mtc-learner serve --server ENDPOINT [--member-id ID]   (mtc-server pool member)",
      "SAC learner with prioritized replay. Binds PULL (TransitionBatch), PUB (PolicyWeights) and\n"
      "ROUTER (weight snapshots) on ephemeral ports, prints them as one JSON line on stdout,\n"
      "then trains until the budget is reached or SIGINT/SIGTERM, and writes a final checkpoint\n"
      "and policy. SAC defaults are the paper's (Table II).");
  AddFlags(&flags);
  if (auto rc = flags.Parse(argc, argv)) return *rc;

  mtc::learner::LearnerServiceOptions opt;
  if (!OptionsFromFlags(flags, &opt)) return 2;
  if (!Resume(flags, &opt)) return 1;
  return RunService(flags, opt);
}
