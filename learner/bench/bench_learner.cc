// mtc-bench-learner: SAC updates per second at the paper's sizes, single
// thread, beside PyTorch running the same update (sac_torch_reference.py),
// and the ingest rate of transitions over loopback TCP while training.
// Prints medians beside their references; not a test.
#include <sys/wait.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <regex>
#include <sstream>
#include <thread>

#include "common/flags.h"
#include "common/log.h"
#include "common/transport.h"
#include "learner/learner_service.h"
#include "learner/trainer.h"
#include "nn/gemm.h"

namespace {

using Clock = std::chrono::steady_clock;

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::string Join(const std::vector<double>& v, const char* fmt) {
  std::string s;
  char buf[64];
  for (double x : v) {
    std::snprintf(buf, sizeof(buf), fmt, x);
    if (!s.empty()) s += " ";
    s += buf;
  }
  return s;
}

// FLOPs of one SAC update (matrix products only; 2 per multiply-add).
double UpdateFlops(const mtc::v1::SacConfig& c) {
  const double b = c.batch_size();
  auto layers = [&](int in, int out) {
    std::vector<std::pair<double, double>> l;
    int last = in;
    for (uint32_t h : c.hidden()) {
      l.push_back({static_cast<double>(last), static_cast<double>(h)});
      last = static_cast<int>(h);
    }
    l.push_back({static_cast<double>(last), static_cast<double>(out)});
    return l;
  };
  auto fwd = [&](const auto& l) {
    double f = 0;
    for (auto [i, o] : l) f += 2 * i * o * b;
    return f;
  };
  auto dx_hidden = [&](const auto& l) {  // dX of every layer but the first
    double f = 0;
    for (size_t k = 1; k < l.size(); ++k) f += 2 * l[k].first * l[k].second * b;
    return f;
  };
  const auto actor = layers(static_cast<int>(c.obs_dim()), 2 * static_cast<int>(c.act_dim()));
  const auto critic = layers(static_cast<int>(c.obs_dim() + c.act_dim()), 1);
  const double critic_step = fwd(actor) + 2 * fwd(critic)              // target
                             + 2 * fwd(critic)                         // Q(s, a)
                             + 2 * (fwd(critic) + dx_hidden(critic));  // dW + dX
  const double actor_step = fwd(actor) + 2 * fwd(critic)               // Q(s, pi(s))
                            + 2 * fwd(critic)                 // dQ/da: dX through every layer
                            + fwd(actor) + dx_hidden(actor);  // actor dW + dX
  return critic_step + actor_step;
}

// Effective clock of this core while busy: a chain of dependent integer adds
// retires one per cycle, so adds / second = cycles / second. (The nominal
// "cpu MHz" of /proc/cpuinfo is the base clock; the core boosts above it.)
double MeasureGhz() {
#if defined(__x86_64__)
  const uint64_t n = 200'000'000;
  double best = 0;
  for (int r = 0; r < 3; ++r) {
    uint64_t x = 0;
    auto t0 = Clock::now();
    for (uint64_t i = 0; i < n; i += 4) {
      asm volatile("add $1, %0\n\tadd $1, %0\n\tadd $1, %0\n\tadd $1, %0" : "+r"(x));
    }
    const double dt = std::chrono::duration<double>(Clock::now() - t0).count();
    best = std::max(best, static_cast<double>(n) / dt / 1e9);
  }
  return best;
#else
  return 0;
#endif
}

// Nominal clock from /proc/cpuinfo.
double CpuMhz() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("cpu MHz", 0) == 0) return std::stod(line.substr(line.find(':') + 1));
  }
  return 0;
}

mtc::learner::Batch RandomBatch(const mtc::v1::SacConfig& c, std::mt19937_64* rng) {
  std::uniform_real_distribution<float> u(-1, 1);
  mtc::learner::Batch b;
  const int n = static_cast<int>(c.batch_size());
  auto fill = [&](Eigen::MatrixXf* m, int rows, float scale) {
    m->resize(rows, n);
    for (Eigen::Index i = 0; i < m->size(); ++i) m->data()[i] = scale * u(*rng);
  };
  fill(&b.obs, static_cast<int>(c.obs_dim()), 1);
  fill(&b.next_obs, static_cast<int>(c.obs_dim()), 1);
  fill(&b.action, static_cast<int>(c.act_dim()), c.action_scale());
  b.reward = Eigen::RowVectorXf::NullaryExpr(n, [&] { return u(*rng); });
  b.done = Eigen::RowVectorXf::NullaryExpr(n, [&] { return u(*rng) > 0.9f ? 1.0f : 0.0f; });
  b.weight = Eigen::RowVectorXf::NullaryExpr(n, [&] { return 0.75f + 0.25f * u(*rng); });
  return b;
}

mtc::v1::TransitionBatch RandomTransitions(const mtc::v1::SacConfig& c, int n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(-1, 1);
  mtc::v1::TransitionBatch b;
  b.set_worker_id("bench");
  b.set_policy_version(1);
  b.set_obs_dim(c.obs_dim());
  b.set_act_dim(c.act_dim());
  const int od = static_cast<int>(c.obs_dim());
  b.mutable_obs()->Resize(n * od, 0);
  b.mutable_next_obs()->Resize(n * od, 0);
  for (int i = 0; i < n * od; ++i) {
    b.set_obs(i, u(rng));
    b.set_next_obs(i, u(rng));
  }
  for (int i = 0; i < n; ++i) {
    b.add_action(c.action_scale() * u(rng));
    b.add_reward(u(rng));
    b.add_done(false);
  }
  return b;
}

// Runs the reference script; returns its JSON line or an explanation.
bool RunTorch(const std::string& python, const std::string& script, const mtc::v1::SacConfig& c,
              int rounds, int per_round, std::string* out) {
  std::string hidden;
  for (uint32_t h : c.hidden()) {
    if (!hidden.empty()) hidden += ',';
    hidden += std::to_string(h);
  }
  const std::string cmd = python + " " + script + " --obs " + std::to_string(c.obs_dim()) +
                          " --act " + std::to_string(c.act_dim()) + " --batch " +
                          std::to_string(c.batch_size()) + " --hidden " + hidden + " --rounds " +
                          std::to_string(rounds) + " --updates-per-round " +
                          std::to_string(per_round) + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  if (p == nullptr) {
    *out = "cannot run " + cmd;
    return false;
  }
  char buf[4096];
  std::string text;
  while (fgets(buf, sizeof(buf), p) != nullptr) text += buf;
  const int rc = pclose(p);
  *out = text;
  return rc == 0 && text.find("\"median\"") != std::string::npos;
}

std::vector<double> JsonArray(const std::string& json, const std::string& key) {
  std::vector<double> v;
  std::smatch m;
  std::regex re("\"" + key + "\": \\[([^\\]]*)\\]");
  if (std::regex_search(json, m, re)) {
    std::stringstream ss(m[1].str());
    std::string item;
    while (std::getline(ss, item, ',')) v.push_back(std::stod(item));
  }
  return v;
}

void AddFlags(mtc::Flags* flags) {
  flags->Add("rounds", "7", "timed rounds per measurement (the median is reported)");
  flags->Add("updates-per-round", "50", "SAC updates per timed round");
  flags->Add("python", "/usr/bin/python3", "interpreter for the PyTorch reference");
  flags->Add("torch-script", "",
             "reference script (default: learner/bench/sac_torch_reference.py "
             "under $MTC_SOURCE_DIR or the working directory)");
  flags->AddBool("torch", true, "run the PyTorch reference");
  flags->AddBool("ingest", true, "run the ingest benchmark");
  flags->Add("ingest-seconds", "3", "length of one ingest round");
  flags->Add("ingest-rounds", "3", "ingest rounds (the median is reported)");
  flags->Add("ingest-batch", "256", "transitions per TransitionBatch message");
  flags->Add("max-drain-ms", "2", "learner's ingest time slice between updates");
  flags->Add("big-capacity", "1000000",
             "also time trainer steps at this replay capacity (0: skip)");
  flags->Add("hidden", "256,256", "hidden sizes");
  flags->Add("batch-size", "256", "SAC minibatch");
  flags->Add("obs-dim", "60", "observation size");
  flags->Add("act-dim", "1", "action size");
}

mtc::v1::SacConfig ConfigFromFlags(const mtc::Flags& flags) {
  mtc::v1::SacConfig c;
  {
    std::stringstream ss(flags.Get("hidden"));
    std::string item;
    while (std::getline(ss, item, ',')) c.add_hidden(static_cast<uint32_t>(std::stoul(item)));
  }
  c.set_batch_size(static_cast<uint32_t>(flags.GetInt("batch-size")));
  c.set_obs_dim(static_cast<uint32_t>(flags.GetInt("obs-dim")));
  c.set_act_dim(static_cast<uint32_t>(flags.GetInt("act-dim")));
  return mtc::learner::WithSacDefaults(c);
}

// The PyTorch reference, run before and after our rounds (the machine may
// be shared: bracket them); its rounds accumulate.
struct TorchReference {
  bool want = false;
  std::string python, script;
  std::vector<double> rates;
  std::string json, info;
  bool ok = false;

  void Run(const mtc::v1::SacConfig& c, int rounds, int per_round) {
    if (!want) return;
    std::string out;
    if (RunTorch(python, script, c, (rounds + 1) / 2, per_round, &out)) {
      ok = true;
      auto r = JsonArray(out, "updates_per_s");
      rates.insert(rates.end(), r.begin(), r.end());
      json = out;
    } else {
      info = out;
    }
  }
};

// Updates per second of `rounds` timed rounds of `per_round` calls.
template <typename Update>
std::vector<double> TimeRounds(int rounds, int per_round, const Update& update) {
  std::vector<double> rates;
  for (int r = 0; r < rounds; ++r) {
    auto t0 = Clock::now();
    for (int i = 0; i < per_round; ++i) update();
    rates.push_back(per_round / std::chrono::duration<double>(Clock::now() - t0).count());
  }
  return rates;
}

// What our rounds measured.
struct Rates {
  std::vector<double> sac, trainer, big;
  uint64_t big_cap = 0;
  double fill_s = 0;
  double flops = 0;  // of one update
};

// 1. Sac::Update on a fixed batch.
void TimeSac(const mtc::v1::SacConfig& c, int rounds, int per_round, Rates* out) {
  std::mt19937_64 rng(1);
  mtc::learner::Sac sac(c);
  mtc::learner::Batch batch = RandomBatch(sac.config(), &rng);
  Eigen::VectorXf td;
  for (int i = 0; i < 5; ++i) sac.Update(batch, &rng, &td);
  out->sac = TimeRounds(rounds, per_round, [&] { sac.Update(batch, &rng, &td); });
  out->flops = UpdateFlops(sac.config());
}

// 2. Trainer::Update: PER sample from a full 5e4 replay + update + priorities;
// 2b. the same at a larger replay: what capacity costs (memory, step rate).
void TimeTrainer(const mtc::v1::SacConfig& c, int rounds, int per_round, Rates* out) {
  auto tc = c;
  tc.set_samples_per_insert(-1);
  auto trainer = mtc::learner::Trainer::Create(tc);
  MTC_CHECK(trainer.ok(), trainer.status().ToString());
  for (int k = 0; k < 200; ++k) {
    MTC_CHECK((*trainer)->Insert(RandomTransitions(c, 256, k), 1).ok(), "insert");
  }
  for (int i = 0; i < 5; ++i) (*trainer)->Update();
  out->trainer = TimeRounds(rounds, per_round, [&] { (*trainer)->Update(); });
  const uint64_t big_cap = out->big_cap;
  if (big_cap > 0) {
    auto bc = tc;
    bc.set_replay_capacity(big_cap);
    auto big = mtc::learner::Trainer::Create(bc);
    MTC_CHECK(big.ok(), big.status().ToString());
    std::vector<mtc::v1::TransitionBatch> msgs;
    for (int k = 0; k < 16; ++k) msgs.push_back(RandomTransitions(c, 1024, 1000 + k));
    auto t0 = Clock::now();
    for (uint64_t n = 0; n < big_cap; n += 1024) {
      MTC_CHECK((*big)->Insert(msgs[(n / 1024) % msgs.size()], 1).ok(), "insert");
    }
    out->fill_s = std::chrono::duration<double>(Clock::now() - t0).count();
    for (int i = 0; i < 5; ++i) (*big)->Update();
    out->big = TimeRounds(rounds, per_round, [&] { (*big)->Update(); });
  }
}

// Report of the update rates: ours, the replay's memory, the machine's
// clock and peak, PyTorch's.
void PrintUpdates(const mtc::v1::SacConfig& c, const Rates& r, const TorchReference& torch) {
  const double flops = r.flops;
  const double med = Median(r.sac), med_tr = Median(r.trainer);
  const double mhz = CpuMhz();
  std::printf("\nSAC update (Sac::Update, fixed batch)     median %8.1f updates/s   rounds: %s\n",
              med, Join(r.sac, "%.1f").c_str());
  std::printf("trainer step (PER 5e4 sample+update+prio) median %8.1f updates/s   rounds: %s\n",
              med_tr, Join(r.trainer, "%.1f").c_str());
  const double bytes_per = 4.0 * (2 * c.obs_dim() + c.act_dim() + 2) + 16;  // + sum-tree leaf
  std::printf("replay memory: %.0f bytes/transition -> %.0f MB at capacity %llu", bytes_per,
              bytes_per * static_cast<double>(c.replay_capacity()) / 1e6,
              static_cast<unsigned long long>(c.replay_capacity()));
  if (!r.big.empty()) {
    std::printf(
        "; at %llu: %.0f MB, filled at %.0f transitions/s, trainer step median %.1f "
        "updates/s (rounds: %s)",
        static_cast<unsigned long long>(r.big_cap),
        bytes_per * static_cast<double>(r.big_cap) / 1e6, static_cast<double>(r.big_cap) / r.fill_s,
        Median(r.big), Join(r.big, "%.1f").c_str());
  }
  std::printf("\n");
  std::printf("matrix-product work: %.0f MFLOP/update -> %.1f GFLOP/s at the median\n", flops / 1e6,
              flops * med / 1e9);
  const double ghz = MeasureGhz();
  const std::string isa = mtc::nn::GemmIsa();
  const double per_cycle = isa == "avx512" ? 64 : isa == "avx2" ? 32 : 16;
  std::printf("core clock: %.2f GHz measured (dependent-add chain), %.0f MHz nominal\n", ghz, mhz);
  if (ghz > 0) {
    std::printf(
        "core peak FP32 at %.2f GHz: AVX-512 2 FMA pipes %.0f GFLOP/s, AVX2 2 FMA %.0f, "
        "SSE2 2 mul + 2 add %.0f; this run (%s kernel) reached %.0f%% of its ISA's peak\n",
        ghz, 64 * ghz, 32 * ghz, 16 * ghz, isa.c_str(),
        100 * flops * med / 1e9 / (per_cycle * ghz));
  }
  if (torch.ok) {
    const double tmed = Median(torch.rates);
    std::printf("PyTorch reference (same update, 1 thread) median %8.1f updates/s   rounds: %s\n",
                tmed, Join(torch.rates, "%.1f").c_str());
    const double best = *std::max_element(r.sac.begin(), r.sac.end());
    const double tbest = *std::max_element(torch.rates.begin(), torch.rates.end());
    std::printf(
        "ratio mtc / PyTorch: %.2fx of medians, %.2fx of best rounds (%.1f vs %.1f)   "
        "(target >= 1.30x; issue's reference: ~90 updates/s with OpenBLAS)\n",
        med / tmed, best / tbest, best, tbest);
    std::smatch m;
    std::regex re("\"torch\": \"([^\"]*)\".*\"blas\": (\\[[^\\]]*\\])");
    if (std::regex_search(torch.json, m, re)) {
      std::printf("  torch %s, BLAS loaded: %s\n", m[1].str().c_str(), m[2].str().c_str());
    }
  } else if (torch.want) {
    std::printf("PyTorch reference unavailable: %s\n", torch.info.c_str());
  }
}

// 3. Ingest over loopback TCP while training at the paper's sizes, and its
// report.
void Ingest(const mtc::Flags& flags, const mtc::v1::SacConfig& c) {
  zmq::context_t ctx(1);
  mtc::learner::LearnerServiceOptions opt;
  opt.config = c;
  opt.config.set_samples_per_insert(-1);  // measure raw ingest: the limiter is off
  opt.config.set_min_replay(c.batch_size());
  opt.config.set_publish_every(1000000);
  opt.metrics_every_s = 0;
  opt.max_drain_batches = 100000;
  opt.max_drain_ms = flags.GetDouble("max-drain-ms");
  auto svc = mtc::learner::LearnerService::Create(ctx, opt);
  MTC_CHECK(svc.ok(), svc.status().ToString());
  MTC_CHECK((*svc)->Bind().ok(), "bind");
  const std::string ep = (*svc)->endpoints().transitions();
  const int per_msg = static_cast<int>(flags.GetInt("ingest-batch"));
  std::atomic<bool> stop{false};
  std::thread pusher([&] {
    mtc::transport::Pusher push(ctx, ep, false, mtc::transport::OverflowPolicy::kBlock);
    std::vector<mtc::v1::TransitionBatch> msgs;
    for (int k = 0; k < 8; ++k) msgs.push_back(RandomTransitions(c, per_msg, 100 + k));
    uint64_t k = 0;
    while (!stop.load()) push.Send(msgs[k++ % msgs.size()]);
  });
  std::vector<double> ingest, train;
  const double secs = flags.GetDouble("ingest-seconds");
  for (int r = 0; r < flags.GetInt("ingest-rounds") + 1; ++r) {  // first round: warm-up
    const uint64_t i0 = (*svc)->trainer().counters().inserted_total;
    const uint64_t u0 = (*svc)->trainer().sac().updates();
    auto t0 = Clock::now();
    while (std::chrono::duration<double>(Clock::now() - t0).count() < secs) {
      (*svc)->Step(std::chrono::milliseconds(1));
    }
    const double dt = std::chrono::duration<double>(Clock::now() - t0).count();
    if (r == 0) continue;
    ingest.push_back(((*svc)->trainer().counters().inserted_total - i0) / dt);
    train.push_back(((*svc)->trainer().sac().updates() - u0) / dt);
  }
  stop.store(true);
  ctx.shutdown();
  pusher.join();
  std::printf(
      "\ningest over tcp loopback while training (%d transitions/message, limiter off, "
      "drain slice %.1f ms)\n",
      per_msg, opt.max_drain_ms);
  std::printf("  ingest median %10.0f transitions/s   rounds: %s   (target >= 300000)\n",
              Median(ingest), Join(ingest, "%.0f").c_str());
  std::printf("  training meanwhile: median %.1f updates/s   rounds: %s\n", Median(train),
              Join(train, "%.1f").c_str());
}

}  // namespace

// Phases: setup (flags, config, header line), the runs (PyTorch, Sac,
// Trainer, PyTorch again), the report (PrintUpdates), then Ingest.
int main(int argc, char** argv) {
  mtc::Flags flags("mtc-bench-learner", "mtc-bench-learner [options]",
                   "SAC update rate (single thread) beside PyTorch's, and ingest rate over\n"
                   "loopback TCP while training. Prints medians beside their references.");
  AddFlags(&flags);
  if (auto rc = flags.Parse(argc, argv)) return *rc;
  const mtc::v1::SacConfig c = ConfigFromFlags(flags);
  const int rounds = static_cast<int>(flags.GetInt("rounds"));
  const int per_round = static_cast<int>(flags.GetInt("updates-per-round"));

  Eigen::setNbThreads(1);
  std::printf("mtc-bench-learner: obs %u, act %u, batch %u, hidden", c.obs_dim(), c.act_dim(),
              c.batch_size());
  for (uint32_t h : c.hidden()) std::printf(" %u", h);
  std::printf("; single thread; GEMM kernel: %s\n", mtc::nn::GemmIsa());

  // Torch first and last (the machine may be shared: bracket our rounds).
  TorchReference torch;
  torch.script = flags.Get("torch-script");
  if (torch.script.empty()) {
    const char* src = std::getenv("MTC_SOURCE_DIR");
    torch.script = std::string(src ? src : ".") + "/learner/bench/sac_torch_reference.py";
  }
  torch.want = flags.GetBool("torch");
  torch.python = flags.Get("python");
  torch.Run(c, rounds, per_round);
  Rates rates;
  TimeSac(c, rounds, per_round, &rates);
  rates.big_cap = static_cast<uint64_t>(flags.GetInt("big-capacity"));
  TimeTrainer(c, rounds, per_round, &rates);
  torch.Run(c, rounds, per_round);

  PrintUpdates(c, rates, torch);
  if (flags.GetBool("ingest")) Ingest(flags, c);
  return 0;
}
