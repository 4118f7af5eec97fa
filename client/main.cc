// mtc: thin client of mtc-server. Submits train and evaluation jobs, lists
// and watches them, fetches results and artifacts.
//
// Exit codes: 0 success; 1 the job failed or was cancelled (watch, submit
// --wait); 2 usage error; 3 server unreachable; 4 request refused by the
// server (invalid spec, unknown job, ...).
#include "common/proto_json.h"
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <ctime>
#include <algorithm>
#include <filesystem>
#include <map>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>

#include "report/eval_report.h"
#include "common/file_util.h"
#include "common/flags.h"
#include "common/security.h"
#include "common/transport.h"
#include "mtc/v1/jobs.pb.h"

namespace {

using namespace std::chrono_literals;
constexpr int kExitJobFailed = 1, kExitUsage = 2, kExitUnreachable = 3, kExitRefused = 4;

const char* kUsage =
    "mtc <command> [options]\n\n"
    "commands:\n"
    "  submit train [options]     submit a training job (or --spec FILE.json: a TrainSpec)\n"
    "  submit eval [options]      submit an evaluation job (or --spec FILE.json: an EvalSpec)\n"
    "  list                       list jobs, newest first\n"
    "  status JOB                 show one job\n"
    "  watch JOB                  follow a job's progress until it ends\n"
    "  cancel JOB                 cancel a queued or running job\n"
    "  results JOB [--format md|csv|json] [--per-scenario] [--vs METHOD] [--with JOB,...]\n"
    "                                       evaluation tables\n"
    "  download JOB NAME [--out FILE]   fetch an artifact: policy, best, checkpoint, metrics, "
    "report\n"
    "  plot JOB [--out PNG]       draw a train job's metrics (gnuplot)\n"
    "  events JOB                 a job's progress events as CSV (for learning curves)\n"
    "  keygen --out BASE [--force]   write a CURVE key pair: BASE.key (secret, 0600) and\n"
    "                             BASE.pub (add it to the server's allow-list); prints the key\n\n"
    "A server that requires CURVE keys needs --curve-secret FILE (this client's BASE.key) and\n"
    "--curve-server-key KEY|FILE (the server's public key; default: $MTC_HOME/server.json).";

std::string DefaultServer() {
  if (const char* s = std::getenv("MTC_SERVER")) return s;
  std::string home = std::getenv("MTC_HOME") ? std::getenv("MTC_HOME") : "./mtc-data";
  auto json = mtc::ReadFile(home + "/server.json");
  if (json.ok()) {
    auto pos = json->find("\"client\":\"");
    if (pos != std::string::npos) {
      auto start = pos + 10;
      return json->substr(start, json->find('"', start) - start);
    }
  }
  return "tcp://127.0.0.1:7700";
}

// The server's CURVE public key from $MTC_HOME/server.json ("" when none).
std::string DefaultServerKey() {
  std::string home = std::getenv("MTC_HOME") ? std::getenv("MTC_HOME") : "./mtc-data";
  auto json = mtc::ReadFile(home + "/server.json");
  if (!json.ok()) return "";
  const std::string tag = "\"curve_server_key\":\"";
  auto pos = json->find(tag);
  if (pos == std::string::npos) return "";
  auto start = pos + tag.size();
  return json->substr(start, json->find('"', start) - start);
}

// --curve-secret / --curve-server-key, the latter defaulting to the local
// server's key when this client has a key of its own.
void AddClientCurveFlags(mtc::Flags& f) {
  mtc::transport::AddCurveFlags(f, /*connects=*/true);
  if (std::getenv("MTC_CURVE_SERVER_KEY") == nullptr) {
    f.Add("curve-server-key", "",
          "the server's CURVE public key: 40 Z85 characters or its .pub file "
          "($MTC_CURVE_SERVER_KEY; default with --curve-secret: $MTC_HOME/server.json)");
  }
}


// The options every command takes (they may also come before the command).
void AddGlobalFlags(mtc::Flags& f) {
  f.Add("server", DefaultServer(), "client API endpoint of mtc-server (or $MTC_SERVER)");
  AddClientCurveFlags(f);
}


int ExitFor(const mtc::Status& st) {
  // The server's error code is already in the status code: "INVALID_ARGUMENT:
  // <message>", not "INVALID_ARGUMENT: ERROR_CODE_INVALID_ARGUMENT: <message>".
  std::string message = st.message();
  if (message.rfind("ERROR_CODE_", 0) == 0) {
    if (auto colon = message.find(": "); colon != std::string::npos) message = message.substr(colon + 2);
  }
  std::cerr << "mtc: " << mtc::StatusCodeName(st.code()) << ": " << message << "\n";
  return st.code() == mtc::StatusCode::kUnavailable ? kExitUnreachable : kExitRefused;
}

std::string StateName(mtc::v1::JobState s) {
  std::string n = mtc::v1::JobState_Name(s);
  n = n.substr(std::string("JOB_STATE_").size());
  for (auto& c : n) c = static_cast<char>(std::tolower(c));
  return n;
}

// What the server sends is printed without control characters (an ANSI
// escape in a stored name would otherwise drive the user's terminal).
std::string Safe(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (unsigned char c : s) out += (c < 0x20 || c == 0x7f) ? '?' : static_cast<char>(c);
  return out;
}

void PrintJob(const mtc::v1::JobStatus& j) {
  std::cout << Safe(j.job_id()) << "  " << Safe(j.kind()) << "  " << StateName(j.state());
  if (!j.name().empty()) std::cout << "  '" << Safe(j.name()) << "'";
  std::cout << "  " << static_cast<int>(j.progress() * 100) << "%";
  if (!j.reason().empty()) std::cout << "  (" << Safe(j.reason()) << ")";
  if (j.metrics_rows_dropped() > 0) {
    std::cout << "  metrics.csv: " << j.metrics_rows_dropped() << " rows not written";
  }
  std::cout << "\n";
}

bool Terminal(mtc::v1::JobState s) {
  return s == mtc::v1::JOB_STATE_SUCCEEDED || s == mtc::v1::JOB_STATE_FAILED ||
         s == mtc::v1::JOB_STATE_CANCELLED;
}

// The client's CURVE settings from its flags; exits 2 naming the flag.
mtc::transport::SocketSecurity CurveOrExit(const mtc::Flags& f) {
  auto sec = mtc::transport::CurveFromFlags(f, /*connects=*/true, DefaultServerKey());
  if (!sec.ok()) {
    std::cerr << "mtc: " << sec.status().ToString() << "\n";
    std::exit(kExitUsage);
  }
  return *sec;
}

class Client {
 public:
  Client(const std::string& endpoint, mtc::transport::SocketSecurity security)
      : rpc_(ctx_, endpoint, "mtc-cli", std::move(security)) {}
  mtc::Status Call(const google::protobuf::Message& req, google::protobuf::Message* reply,
                   std::chrono::milliseconds timeout = 10s) {
    return rpc_.Call(req, reply, timeout);
  }

 private:
  zmq::context_t ctx_;
  mtc::transport::RequestClient rpc_;
};

struct WatchOptions {
  bool verbose = false;   // every event, one line each
  double interval_s = 10;  // not a terminal: a progress line this often
};

// A lease refusal (a worker's late report after its assignment changed) is
// routine in a clean run: shown with --verbose only.
bool Routine(const mtc::v1::JobEvent& e) {
  return e.message().rfind("refused stale ", 0) == 0;
}

std::string Duration(double s) {
  char buf[32];
  const long t = static_cast<long>(s + 0.5);
  if (t >= 3600) {
    std::snprintf(buf, sizeof(buf), "%ldh%02ldm", t / 3600, (t % 3600) / 60);
  } else if (t >= 60) {
    std::snprintf(buf, sizeof(buf), "%ldm%02lds", t / 60, t % 60);
  } else {
    std::snprintf(buf, sizeof(buf), "%lds", t);
  }
  return buf;
}

// `mtc watch`: on a terminal one progress line, rewritten in place (state,
// %, updates, updates/s, the last periodic evaluation, ETA) with the job's
// notable events printed above it; not on a terminal, the same line every
// --interval seconds and each notable event, flushed. --verbose: every event.
int Watch(Client& client, const std::string& job_id, const WatchOptions& opt = {}) {
  const bool tty = isatty(STDOUT_FILENO);
  uint64_t after = 0;
  int misses = 0;
  uint64_t updates = 0, env_steps = 0;  // the newest figures the events carry
  double rate = 0, eta = 0;
  std::string last_eval;  // the newest periodic evaluation's figures
  auto last_line = std::chrono::steady_clock::now() - std::chrono::hours(1);
  auto progress_line = [&](const mtc::v1::JobStatus& j) {
    std::ostringstream os;
    os << "[" << Safe(job_id) << "] " << StateName(j.state()) << " "
       << static_cast<int>(j.progress() * 100) << "%";
    if (updates > 0) os << "  updates " << updates;
    if (rate > 0 && !Terminal(j.state())) {
      char r[32];
      std::snprintf(r, sizeof(r), "%.1f", rate);
      os << " (" << r << "/s)";
    }
    if (env_steps > 0) os << "  env steps " << env_steps;
    if (!last_eval.empty()) os << "  last eval " << last_eval;
    if (eta > 0 && !Terminal(j.state())) os << "  eta " << Duration(eta);
    return os.str();
  };
  while (true) {
    mtc::v1::WatchJob q;
    q.set_job_id(job_id);
    q.set_after_seq(after);
    mtc::v1::WatchJobReply reply;
    auto st = client.Call(q, &reply, 5s);
    if (!st.ok()) {
      if (st.code() == mtc::StatusCode::kUnavailable && ++misses < 12) {
        std::this_thread::sleep_for(1s);  // server restarting: keep watching
        continue;
      }
      if (tty) std::cout << "\n";
      return ExitFor(st);
    }
    misses = 0;
    for (const auto& e : reply.events()) {
      after = e.seq();
      updates = std::max<uint64_t>(updates, e.updates());
      env_steps = std::max<uint64_t>(env_steps, e.env_steps());
      if (e.updates_per_s() > 0) rate = e.updates_per_s();
      if (e.eta_s() > 0) eta = e.eta_s();
      const std::string& m = e.message();
      const bool eval = m.rfind("periodic evaluation at ", 0) == 0;
      if (eval) {
        // "periodic evaluation at N updates: throughput ..." -> "N: throughput ..."
        last_eval = m.substr(std::string("periodic evaluation at ").size());
        if (auto cut = last_eval.find(" (TL "); cut != std::string::npos) last_eval.resize(cut);
      }
      // Per-episode and learner reports are what the progress line sums up.
      const bool episode = m.rfind("worker ", 0) == 0 && m.find(": episode ") != std::string::npos;
      const bool report = m.rfind("updates ", 0) == 0;
      if (!opt.verbose && (Routine(e) || episode || report || m.empty())) continue;
      if (tty) std::cout << "\r\033[K";
      std::cout << "[" << Safe(job_id) << " " << StateName(e.state()) << " "
                << static_cast<int>(e.progress() * 100) << "%] " << Safe(m) << "\n";
    }
    // Catching up on a long history (a full page of events): no progress
    // line until the figures are the newest.
    if (reply.events_size() >= 200) continue;
    const auto now = std::chrono::steady_clock::now();
    if (tty) {
      std::cout << "\r\033[K" << progress_line(reply.status()) << std::flush;
    } else if (std::chrono::duration<double>(now - last_line).count() >= opt.interval_s ||
               Terminal(reply.status().state())) {
      std::cout << progress_line(reply.status()) << "\n";
      last_line = now;
    }
    std::cout << std::flush;
    if (Terminal(reply.status().state())) {
      if (tty) std::cout << "\n";
      PrintJob(reply.status());
      std::cout << std::flush;
      return reply.status().state() == mtc::v1::JOB_STATE_SUCCEEDED ? 0 : kExitJobFailed;
    }
    std::this_thread::sleep_for(500ms);
  }
}

void FillSelector(const mtc::Flags& f, mtc::v1::ScenarioSelector* sel) {
  if (f.IsSet("split")) sel->set_split(f.Get("split"));
  if (f.IsSet("category")) sel->set_category(f.Get("category"));
  for (const auto& id : f.GetList("ids")) sel->add_ids(id);
  for (double d : f.GetNumbers("demands"))
    sel->add_demands(static_cast<uint32_t>(d));
  if (f.IsSet("limit")) sel->set_limit(static_cast<uint32_t>(f.GetInt("limit")));
}

int Submit(int argc, char** argv) {
  if (argc < 3 || (std::string(argv[2]) != "train" && std::string(argv[2]) != "eval")) {
    std::cerr << "mtc: submit needs 'train' or 'eval'\n\nusage: " << kUsage << "\n";
    return kExitUsage;
  }
  const bool train = std::string(argv[2]) == "train";
  mtc::Flags f(std::string("mtc submit ") + argv[2], std::string("mtc submit ") + argv[2] + " [options]",
               train ? "Submits a training job (SAC on the selected catalog scenarios)."
                     : "Submits an evaluation job (methods x scenarios x penetrations x repeats).");
  AddGlobalFlags(f);
  f.Add("spec", "", "JSON file with a TrainSpec / EvalSpec; flags given override it");
  f.Add("name", "", "job name");
  f.Add("split", train ? "train" : "test", "scenario split: train, test or '' for any");
  f.Add("category", "", "intersection or roundabout (default: both)")
      .Choices({"intersection", "roundabout"});
  f.AddList("ids", "", "scenario ids (override split/category)");
  f.AddList("demands", "", "demand levels, veh/h (default: all)");
  f.Add("limit", "0", "use at most N scenarios (0 = all)");
  f.Add("workers", "0", "workers to use (0 = every idle worker)");
  f.Add("seed", "1", "seed");
  f.AddBool("wait", false, "watch the job until it ends; exit code tells how it ended");
  if (train) {
    f.AddList("penetration", "1.0", "RV penetration; several: one drawn per episode");
    f.Add("max-updates", "0", "budget: SAC updates (0: none; at least one budget is required)");
    f.Add("max-env-steps", "0", "budget: environment steps, all workers (0: none)");
    f.Add("max-wall-s", "0", "budget: wall-clock seconds (0: none)");
    f.Add("checkpoint-every", "0", "checkpoint every N updates (0 = learner default)");
    f.Add("episode-steps", "0", "steps per training episode (0 = 1000)");
    f.Add("batch-size", "0", "SAC minibatch (0 = 256)");
    f.Add("replay-capacity", "0", "replay capacity (0 = 1e6 for training jobs)");
    f.AddList("hidden", "", "hidden layer sizes, e.g. 256,256");
    f.Add("eval-every", "0",
          "evaluate a policy snapshot every N updates on held-out scenarios (0 = never); "
          "the best one becomes job:<id>:best");
    f.Add("eval-split", "test", "periodic evaluation: scenario split");
    f.AddList("eval-ids", "", "periodic evaluation: scenario ids (override split)");
    f.AddList("eval-demands", "", "periodic evaluation: demand levels, veh/h");
    f.Add("init-from", "",
          "fine-tune: start from the newest checkpoint of an earlier train job, job:<id> "
          "(its networks and SAC settings; same observation)");
  } else {
    f.AddList("methods", "notl,tl",
          "notl, tl, full-throttle, shielded-full-throttle, random, job:<id>[:best], or a policy file");
    f.AddList("penetrations", "0.4,0.5,0.6,0.7,0.8,0.9,1.0", "RV penetrations for policies");
    f.Add("repeats", "5", "episodes per scenario and penetration (seeds seed..seed+n-1)");
    f.Add("horizon", "3000", "steps per evaluation episode");
  }
  f.Add("rules", "",
        "rule set: mtc (default: one speed mode, 7, for every vehicle; per-agent learning "
        "signal) or paper (the authors' code); an eval job defaults to its policy's")
      .Choices({"mtc", "paper"});
  f.Add("observation", "",
        "RV observation: paper (60 floats, default) or conflict (88: + ego and conflict "
        "features); an eval job defaults to each policy's")
      .Choices({"paper", "conflict"});
  f.Add("safety", "",
        "safety layer of the RVs: off (default) or shield (worker/shield.h); an eval job "
        "defaults to each policy's")
      .Choices({"off", "shield"});
  f.Add("shield-margin", "", "the shield's time gap at a conflict area, s (default 2; merges twice it)");
  // The paper's reward (reported always; the learning signal under rules paper).
  f.Add("reward-alpha", "", "reward weight of throughput (default 1)");
  f.Add("reward-beta", "", "reward weight of collisions (default 2)");
  f.Add("reward-gamma", "", "reward weight of waiting (default 5)");
  f.Add("wait-low", "", "waiting band W_l, s (default 20)");
  f.Add("wait-high", "", "waiting band W_h, s (default 30)");
  if (train) {
    f.Add("discount", "", "SAC discount gamma (default 0.99)");
    f.Add("lr", "", "SAC learning rate (default 3e-4)");
    f.Add("tau", "", "SAC target smoothing tau (default 5e-3)");
  }
  f.AddBool("print-spec", false,
            "print the spec these options make (JSON, every field; 0 or empty: the server's "
            "default) and exit: a template for --spec");
  if (auto rc = f.Parse(argc, argv, 3)) return *rc;

  mtc::v1::SubmitJob submit;
  auto set_env = [&](mtc::v1::EnvConfig* env) {
    if (f.IsSet("rules")) env->set_rules(f.Get("rules"));
    if (f.IsSet("observation")) env->set_observation(f.Get("observation"));
    if (f.IsSet("safety")) env->set_safety(f.Get("safety"));
    if (f.IsSet("shield-margin")) env->set_shield_margin_s(f.GetDouble("shield-margin"));
    if (f.IsSet("reward-alpha")) env->set_reward_alpha(f.GetDouble("reward-alpha"));
    if (f.IsSet("reward-beta")) env->set_reward_beta(f.GetDouble("reward-beta"));
    if (f.IsSet("reward-gamma")) env->set_reward_gamma(f.GetDouble("reward-gamma"));
    if (f.IsSet("wait-low")) env->set_wait_low_s(f.GetDouble("wait-low"));
    if (f.IsSet("wait-high")) env->set_wait_high_s(f.GetDouble("wait-high"));
  };
  std::string spec_json;
  if (!f.Get("spec").empty()) {
    auto text = mtc::ReadFile(f.Get("spec"));
    if (!text.ok()) return ExitFor(text.status());
    spec_json = *text;
  }
  auto parse_spec = [&](google::protobuf::Message* m) -> bool {
    if (spec_json.empty()) return true;
    auto st = mtc::FromJson(spec_json, m, "--spec " + f.Get("spec"));
    if (!st.ok()) {
      std::cerr << "mtc: " << st.message() << "\n";
      return false;
    }
    return true;
  };
  if (train) {
    auto* t = submit.mutable_train();
    if (!parse_spec(t)) return kExitUsage;
    set_env(t->mutable_env());
    if (f.IsSet("name") || t->name().empty()) t->set_name(f.Get("name"));
    if (spec_json.empty() || f.IsSet("split") || f.IsSet("category") || f.IsSet("ids") ||
        f.IsSet("demands") || f.IsSet("limit")) {
      t->clear_scenarios();
      FillSelector(f, t->mutable_scenarios());
    }
    if (spec_json.empty() || f.IsSet("penetration")) {
      t->clear_penetrations();
      for (double p : f.GetNumbers("penetration")) t->add_penetrations(p);
    }
    bool negative = false;
    auto set_u64 = [&](const char* flag, auto setter) {
      if (!(f.IsSet(flag) || spec_json.empty())) return;
      const int64_t v = f.GetInt(flag);
      if (v < 0) {
        std::cerr << "mtc: --" << flag << " must not be negative (got " << v << ")\n";
        negative = true;
        return;
      }
      setter(static_cast<uint64_t>(v));
    };
    set_u64("max-updates", [&](uint64_t v) { t->set_max_updates(v); });
    set_u64("max-env-steps", [&](uint64_t v) { t->set_max_env_steps(v); });
    if (f.IsSet("max-wall-s") || spec_json.empty()) t->set_max_wall_s(f.GetDouble("max-wall-s"));
    if (f.IsSet("init-from")) t->set_init_from(f.Get("init-from"));
    set_u64("workers", [&](uint64_t v) { t->set_workers(static_cast<uint32_t>(v)); });
    set_u64("seed", [&](uint64_t v) { t->set_seed(v); });
    set_u64("checkpoint-every",
            [&](uint64_t v) { t->set_checkpoint_every(static_cast<uint32_t>(v)); });
    set_u64("episode-steps", [&](uint64_t v) { t->set_episode_steps(static_cast<uint32_t>(v)); });
    if (f.GetInt("batch-size") > 0)
      t->mutable_sac()->set_batch_size(static_cast<uint32_t>(f.GetInt("batch-size")));
    if (f.GetInt("replay-capacity") > 0)
      t->mutable_sac()->set_replay_capacity(static_cast<uint64_t>(f.GetInt("replay-capacity")));
    set_u64("eval-every",
            [&](uint64_t v) { t->set_eval_every_updates(static_cast<uint32_t>(v)); });
    if (spec_json.empty() || f.IsSet("eval-split") || f.IsSet("eval-ids") ||
        f.IsSet("eval-demands")) {
      auto* es = t->mutable_eval_scenarios();
      es->Clear();
      es->set_split(f.Get("eval-split"));
      for (const auto& id : f.GetList("eval-ids")) es->add_ids(id);
      for (double d : f.GetNumbers("eval-demands"))
        es->add_demands(static_cast<uint32_t>(d));
    }
    if (!f.Get("hidden").empty()) {
      t->mutable_sac()->clear_hidden();
      for (double h : f.GetNumbers("hidden"))
        t->mutable_sac()->add_hidden(static_cast<uint32_t>(h));
    }
    if (f.IsSet("discount")) t->mutable_sac()->set_gamma(static_cast<float>(f.GetDouble("discount")));
    if (f.IsSet("lr")) t->mutable_sac()->set_lr(static_cast<float>(f.GetDouble("lr")));
    if (f.IsSet("tau")) t->mutable_sac()->set_tau(static_cast<float>(f.GetDouble("tau")));
    if (negative) return kExitUsage;
  } else {
    auto* e = submit.mutable_eval();
    if (!parse_spec(e)) return kExitUsage;
    set_env(e->mutable_env());
    if (f.IsSet("name") || e->name().empty()) e->set_name(f.Get("name"));
    if (spec_json.empty() || f.IsSet("split") || f.IsSet("category") || f.IsSet("ids") ||
        f.IsSet("demands") || f.IsSet("limit")) {
      e->clear_scenarios();
      FillSelector(f, e->mutable_scenarios());
    }
    if (spec_json.empty() || f.IsSet("methods")) {
      e->clear_methods();
      for (const auto& m : f.GetList("methods")) e->add_methods(m);
    }
    if (spec_json.empty() || f.IsSet("penetrations")) {
      e->clear_penetrations();
      for (double p : f.GetNumbers("penetrations")) e->add_penetrations(p);
    }
    if (spec_json.empty() || f.IsSet("repeats"))
      e->set_repeats(static_cast<uint32_t>(f.GetInt("repeats")));
    if (spec_json.empty() || f.IsSet("horizon"))
      e->set_horizon_steps(static_cast<uint32_t>(f.GetInt("horizon")));
    if (spec_json.empty() || f.IsSet("workers"))
      e->set_workers(static_cast<uint32_t>(f.GetInt("workers")));
    if (spec_json.empty() || f.IsSet("seed")) e->set_seed(static_cast<uint64_t>(f.GetInt("seed")));
  }
  if (f.GetBool("print-spec")) {
    // Every field shown, the nested settings too.
    google::protobuf::Message* spec = train ? static_cast<google::protobuf::Message*>(submit.mutable_train())
                                            : submit.mutable_eval();
    if (train) {
      submit.mutable_train()->mutable_sac();
      submit.mutable_train()->mutable_env();
      submit.mutable_train()->mutable_eval_scenarios();
    } else {
      submit.mutable_eval()->mutable_env();
    }
    std::cout << mtc::ToJson(*spec, {.pretty = true, .proto_names = true, .all_fields = true,
                                     .int64_as_numbers = true})
              << "\n";
    return 0;
  }
  Client client(f.Get("server"), CurveOrExit(f));
  mtc::v1::SubmitJobReply reply;
  auto st = client.Call(submit, &reply);
  if (!st.ok()) return ExitFor(st);
  std::cout << reply.job_id() << "\n";
  if (f.GetBool("wait")) return Watch(client, reply.job_id());
  return 0;
}

std::string Time(int64_t unix_ms) {
  if (unix_ms <= 0) return "-";
  const std::time_t t = static_cast<std::time_t>(unix_ms / 1000);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%d %H:%M:%S UTC", &tm);
  return buf;
}

// `mtc status JOB`: the job line, then its times, spec, artifacts (name and
// size, asked with an offset past the end: no bytes are sent) and its last
// periodic evaluation.
void PrintJobDetails(Client& client, const mtc::v1::JobStatus& j) {
  std::cout << "  created   " << Time(j.created_unix_ms()) << "\n"
            << "  started   " << Time(j.started_unix_ms()) << "\n"
            << "  finished  " << Time(j.finished_unix_ms()) << "\n";
  if (j.started_unix_ms() > 0) {
    const int64_t end = j.finished_unix_ms() > 0 ? j.finished_unix_ms() : mtc::transport::NowUnixMs();
    std::cout << "  ran       " << Duration(static_cast<double>(end - j.started_unix_ms()) / 1000.0)
              << (j.finished_unix_ms() > 0 ? "" : " so far") << "\n";
  }
  std::string spec = j.has_train() ? mtc::ToJson(j.train(), {.pretty = false, .proto_names = true})
                                   : mtc::ToJson(j.eval(), {.pretty = false, .proto_names = true});
  if (spec.size() > 600) spec = spec.substr(0, 600) + "...";
  std::cout << "  spec      " << Safe(spec) << "\n";
  std::string have;
  for (const char* name : {"policy", "best", "checkpoint", "metrics", "report"}) {
    mtc::v1::DownloadArtifact q;
    q.set_job_id(j.job_id());
    q.set_name(name);
    q.set_offset(uint64_t{1} << 62);
    mtc::v1::DownloadArtifactReply reply;
    if (client.Call(q, &reply, 5s).ok()) {
      have += std::string(have.empty() ? "" : ", ") + name + " (" +
              std::to_string(reply.total_size()) + " B)";
    }
  }
  std::cout << "  artifacts " << (have.empty() ? "none yet" : have) << "\n";
  if (!j.has_train()) return;
  std::string last_eval;
  uint64_t after = 0;
  for (int page = 0; page < 10000; ++page) {
    mtc::v1::WatchJob q;
    q.set_job_id(j.job_id());
    q.set_after_seq(after);
    mtc::v1::WatchJobReply reply;
    if (!client.Call(q, &reply, 10s).ok() || reply.events().empty()) break;
    for (const auto& e : reply.events()) {
      after = e.seq();
      if (e.message().rfind("periodic evaluation at ", 0) == 0) last_eval = e.message();
    }
  }
  std::cout << "  last eval " << (last_eval.empty() ? "none yet" : Safe(last_eval)) << "\n";
}

int Results(Client& client, const std::string& job_id, const std::string& format, bool per_scenario,
            const std::string& vs, const std::vector<std::string>& with) {
  mtc::v1::GetResults q;
  q.set_job_id(job_id);
  mtc::v1::GetResultsReply reply;
  auto st = client.Call(q, &reply, 30s);
  if (!st.ok()) return ExitFor(st);
  // --with: the episodes of further eval jobs join this one's (e.g. the
  // baselines run once, a policy later, on the same scenarios and seeds).
  for (const std::string& other : with) {
    mtc::v1::GetResults oq;
    oq.set_job_id(other);
    mtc::v1::GetResultsReply more;
    if (auto ost = client.Call(oq, &more, 30s); !ost.ok()) {
      std::cerr << "mtc: results --with " << Safe(other) << ": " << Safe(ost.message()) << "\n";
      return ExitFor(ost);
    }
    for (const auto& e : more.report().episodes()) *reply.mutable_report()->add_episodes() = e;
    if (more.report().partial()) {
      reply.mutable_report()->set_partial(true);
      reply.mutable_report()->set_partial_reason(
          reply.report().partial_reason() + (reply.report().partial_reason().empty() ? "" : "; ") +
          other + ": " + more.report().partial_reason());
    }
  }
  if (!with.empty()) mtc::FillRows(reply.mutable_report());
  // Not the final result: said on stderr whatever the format (the Markdown
  // says it too, JSON carries `partial`), so that a script sees it.
  if (reply.report().partial()) {
    std::cerr << "mtc: partial result: " << Safe(reply.report().partial_reason()) << "\n";
  }
  if (!vs.empty()) {
    const std::vector<mtc::v1::EpisodeMetrics> eps(reply.report().episodes().begin(),
                                                   reply.report().episodes().end());
    const auto metrics = mtc::TableMetrics();
    auto cells = mtc::PairedComparison(eps, vs, metrics);
    if (!cells.ok()) {
      std::cerr << "mtc: results " << Safe(job_id) << ": " << Safe(cells.status().message())
                << "\n";
      return kExitRefused;
    }
    if (format == "csv") {
      std::cout << mtc::FormatPairedCsv(*cells, vs, metrics);
    } else if (format == "json") {
      std::cout << mtc::FormatPairedJson(*cells, vs, metrics);
    } else {
      if (reply.report().partial()) {
        std::cout << "**Partial result**: " << Safe(reply.report().partial_reason()) << "\n\n";
      }
      std::cout << mtc::FormatPairedMarkdown(*cells, vs, metrics);
    }
    return 0;
  }
  if (format == "csv") {
    // --per-scenario: one line per episode instead of one per table row.
    std::cout << (per_scenario ? mtc::FormatEpisodesCsv(reply.report())
                               : mtc::FormatCsv(reply.report()));
  } else if (format == "json") {
    // The proto's field names (snake_case, as mtc-worker rollout), every field.
    mtc::v1::EvalReport report = reply.report();
    if (!per_scenario) report.clear_episodes();
    std::cout << mtc::ToJson(report, {.pretty = true, .proto_names = true, .all_fields = true,
                                      .int64_as_numbers = true})
              << "\n";
  } else {
    std::cout << mtc::FormatMarkdown(reply.report(), per_scenario);
  }
  return 0;
}

// All events of a job as CSV: one line per event, oldest first.
int Events(Client& client, const std::string& job_id) {
  std::cout << "seq,unix_ms,state,updates,env_steps,episode_return,collisions,updates_per_s,"
               "progress,message\n";
  uint64_t after = 0;
  while (true) {
    mtc::v1::WatchJob q;
    q.set_job_id(job_id);
    q.set_after_seq(after);
    mtc::v1::WatchJobReply reply;
    auto st = client.Call(q, &reply, 10s);
    if (!st.ok()) return ExitFor(st);
    if (reply.events().empty()) return 0;
    for (const auto& e : reply.events()) {
      std::string msg = e.message();
      for (auto& c : msg) {
        if (c == '"') c = '\'';
      }
      std::cout << e.seq() << "," << e.unix_ms() << "," << StateName(e.state()) << ","
                << e.updates() << "," << e.env_steps() << "," << e.episode_return() << ","
                << e.collisions() << "," << e.updates_per_s() << "," << e.progress() << ",\"" << msg
                << "\"\n";
      after = e.seq();
    }
  }
}

// An artifact's bytes (chunked DownloadArtifact).
mtc::StatusOr<std::string> Fetch(Client& client, const std::string& job_id,
                                 const std::string& name) {
  std::string data;
  uint64_t total = 0;
  do {
    mtc::v1::DownloadArtifact q;
    q.set_job_id(job_id);
    q.set_name(name);
    q.set_offset(data.size());
    mtc::v1::DownloadArtifactReply reply;
    auto st = client.Call(q, &reply, 30s);
    if (!st.ok()) return st;
    data += reply.data();
    total = reply.total_size();
    if (reply.last()) break;
  } while (data.size() < total);
  return data;
}

int Download(Client& client, const std::string& job_id, const std::string& name,
             const std::string& out) {
  auto data = Fetch(client, job_id, name);
  if (!data.ok()) return ExitFor(data.status());
  const char* ext = name == "report" ? ".md" : name == "metrics" ? ".csv" : ".pb";
  std::string path = out.empty() ? job_id + "-" + name + ext : out;
  auto st = mtc::WriteFileAtomic(path, *data);
  if (!st.ok()) return ExitFor(st);
  std::cout << path << " (" << data->size() << " bytes)\n";
  return 0;
}

// `mtc plot JOB`: the job's metrics.csv drawn with gnuplot into one PNG:
// training episodes' return per step against environment steps (one series
// per category), learner updates/s against wall time, critic loss and
// alpha against updates, and the periodic held-out evaluation (throughput,
// wait, collisions per 1000 beside TL) against updates.
int Plot(Client& client, const std::string& job_id, std::string out) {
  auto data = Fetch(client, job_id, "metrics");
  if (!data.ok()) {
    if (data.status().code() == mtc::StatusCode::kNotFound) {
      std::cerr << "mtc plot: job " << Safe(job_id) << " has no metrics (" << data.status().message()
                << ")\n";
      return kExitRefused;
    }
    return ExitFor(data.status());
  }
  // Which series have rows (gnuplot stops at a plot without any point).
  bool episode_int = false, episode_rb = false, learner = false, eval = false;
  {
    std::istringstream in(*data);
    std::string line;
    while (std::getline(in, line)) {
      if (line.rfind("learner,", 0) == 0) learner = true;
      if (line.rfind("eval,", 0) == 0) eval = true;
      if (line.rfind("episode,", 0) == 0) {
        if (line.find(",intersection,") != std::string::npos) episode_int = true;
        if (line.find(",roundabout,") != std::string::npos) episode_rb = true;
      }
    }
  }
  if (!learner && !episode_int && !episode_rb && !eval) {
    std::cerr << "mtc plot: job " << Safe(job_id) << " has no metrics rows yet\n";
    return kExitRefused;
  }
  if (out.empty()) out = job_id + "-metrics.png";
  char tmpl[] = "/tmp/mtc-plot-XXXXXX";
  if (!mkdtemp(tmpl)) {
    std::cerr << "mtc plot: cannot make a temporary directory\n";
    return kExitRefused;
  }
  const std::string dir = tmpl, csv = dir + "/metrics.csv", gp = dir + "/plot.gp",
                    png = dir + "/plot.png";
  struct Cleanup {
    std::string dir;
    ~Cleanup() {
      std::error_code ec;
      std::filesystem::remove_all(dir, ec);
    }
  } cleanup{dir};
  if (auto st = mtc::WriteFileAtomic(csv, *data); !st.ok()) return ExitFor(st);
  // Columns (server/artifacts.h kMetricsHeader): 1 kind, 3 wall_s, 4 updates,
  // 5 env_steps, 6 updates_per_s, 7 critic_loss, 9 alpha, 16 category,
  // 20 return_per_step, 22 throughput_e3, 23 avg_wait_s, 25 collisions_per_1000, 27 method.
  std::string title_id = Safe(job_id);
  for (auto& c : title_id) {
    if (c == '\'' || c == '"' || c == '\\') c = '_';
  }
  std::ostringstream g;
  g << "set datafile separator ','\n"
       "set terminal pngcairo size 1500,900 font ',10'\n"
       "set output '" << png << "'\n"
       "set key top left\nset grid\n"
       "set multiplot layout 2,3 title 'mtc job " << title_id << ": training metrics'\n"
       "f='" << csv << "'\n";
  auto when = [](const std::string& cond, const std::string& col) {
    return "(" + cond + " ? $" + col + " : 1/0)";
  };
  const std::string ep = "strcol(1) eq 'episode'", ln = "strcol(1) eq 'learner'";
  const std::string pol = "strcol(1) eq 'eval' && strcol(27) eq 'policy'";
  const std::string tl = "strcol(1) eq 'eval' && strcol(27) eq 'tl'";
  // 1: learning curve per category.
  g << "set title 'training episodes: return per step'\nset xlabel 'environment steps'\n"
       "set ylabel 'global reward per step'\n";
  if (episode_int || episode_rb) {
    g << "plot ";
    if (episode_int)
      g << "f every ::1 using 5:" << when(ep + " && strcol(16) eq 'intersection'", "20")
        << " with points pt 7 ps 0.4 lc rgb '#4477aa' title 'intersection'";
    if (episode_int && episode_rb) g << ", ";
    if (episode_rb)
      g << "f every ::1 using 5:" << when(ep + " && strcol(16) eq 'roundabout'", "20")
        << " with points pt 7 ps 0.4 lc rgb '#ee6677' title 'roundabout'";
    g << "\n";
  } else {
    g << "set label 1 'no training episodes' at graph 0.3,0.5\nplot 0 notitle\nunset label 1\n";
  }
  // 2, 3: learner.
  if (learner) {
    g << "set title 'learner: updates per second'\nset xlabel 'wall time (min)'\n"
         "set ylabel 'updates/s'\n"
         "plot f every ::1 using ($3/60):" << when(ln, "6") << " with lines lc rgb '#228833' notitle\n";
    g << "set title 'learner: critic loss and alpha'\nset xlabel 'updates'\n"
         "set ylabel 'critic loss'\nset y2label 'alpha'\nset y2tics\n"
         "plot f every ::1 using 4:" << when(ln, "7") << " with lines lc rgb '#aa3377' title 'critic loss', "
         "f every ::1 using 4:" << when(ln, "9") << " axes x1y2 with lines lc rgb '#66ccee' title 'alpha'\n"
         "unset y2tics\nunset y2label\n";
  } else {
    g << "set label 1 'no learner reports' at graph 0.3,0.5\nplot 0 notitle\nplot 0 notitle\nunset label 1\n";
  }
  // 4-6: periodic held-out evaluation beside TL.
  struct Panel {
    const char* title;
    const char* ylabel;
    const char* col;
  };
  for (const Panel& p : {Panel{"held-out evaluation: throughput", "throughput rate (x1e-3 per step)", "22"},
                         Panel{"held-out evaluation: average wait", "average wait (s)", "23"},
                         Panel{"held-out evaluation: collisions", "collisions per 1000 vehicles", "25"}}) {
    g << "set title '" << p.title << "'\nset xlabel 'updates'\nset ylabel '" << p.ylabel << "'\n";
    if (eval) {
      g << "plot f every ::1 using 4:" << when(pol, p.col)
        << " with linespoints pt 7 ps 0.6 lc rgb '#4477aa' title 'policy', "
           "f every ::1 using 4:" << when(tl, p.col) << " with linespoints pt 6 ps 0.8 dt 2 lc rgb '#999999' title 'TL'\n";
    } else {
      g << "set label 1 'no periodic evaluation (eval_every_updates 0)' at graph 0.1,0.5\n"
           "plot 0 notitle\nunset label 1\n";
    }
  }
  g << "unset multiplot\n";
  if (auto st = mtc::WriteFileAtomic(gp, g.str()); !st.ok()) return ExitFor(st);
  std::string gnuplot = std::getenv("MTC_GNUPLOT") ? std::getenv("MTC_GNUPLOT") : "gnuplot";
  const std::string cmd = gnuplot + " '" + gp + "' 2>'" + dir + "/gnuplot.err'";
  const int rc = std::system(cmd.c_str());
  std::error_code ec;
  if (rc != 0 || !std::filesystem::is_regular_file(png, ec) ||
      std::filesystem::file_size(png, ec) == 0) {
    auto err = mtc::ReadFile(dir + "/gnuplot.err");
    const int code = rc == -1 ? -1 : WIFEXITED(rc) ? WEXITSTATUS(rc) : 128 + WTERMSIG(rc);
    std::cerr << "mtc plot: gnuplot failed ("
              << (code == -1 ? std::string("not run")
                             : code == 127 ? std::string("not installed: apt-get install gnuplot-nox")
                                           : "exit " + std::to_string(code))
              << "): " << (err.ok() ? err->substr(0, 500) : "") << "\n";
    return kExitRefused;
  }
  auto bytes = mtc::ReadFile(png);
  if (!bytes.ok()) return ExitFor(bytes.status());
  if (auto st = mtc::WriteFileAtomic(out, *bytes); !st.ok()) return ExitFor(st);
  std::cout << out << " (" << bytes->size() << " bytes)\n";
  return 0;
}

// `mtc keygen --out BASE`: a fresh CURVE key pair in BASE.key (0600) and
// BASE.pub; the public key on stdout.
int Keygen(int argc, char** argv) {
  mtc::Flags f("mtc", "mtc keygen --out BASE [--force]",
               "Writes a CURVE key pair: BASE.key (the secret, mode 0600: give it to the process "
               "with --curve-secret) and BASE.pub (the public key and name: append it to the "
               "server's allow-list, or pass it as --curve-server-key). Prints the public key.");
  f.Add("out", "", "path of the key pair without extension, e.g. keys/alice").Required();
  f.AddBool("force", false, "replace existing files");
  if (auto rc = f.Parse(argc, argv, 2)) return *rc;
  auto keys = mtc::transport::GenerateCurveKeyPair();
  if (!keys.ok()) return ExitFor(keys.status());
  if (auto st = mtc::transport::WriteKeyFiles(f.Get("out"), *keys, f.GetBool("force")); !st.ok()) {
    std::cerr << "mtc keygen: " << st.ToString() << "\n";
    return kExitRefused;
  }
  std::cout << keys->public_key << "\n";
  return 0;
}

// `mtc --server URL list` -> `mtc list --server URL`: options before the
// command are moved after it (the ones that take a value keep it).
std::vector<char*> CommandFirst(int argc, char** argv) {
  std::vector<char*> out{argv[0]};
  std::vector<char*> leading;
  int i = 1;
  for (; i < argc; ++i) {
    const std::string a = argv[i];
    if (a.rfind("--", 0) != 0 || a == "--help" || a == "--version") break;
    leading.push_back(argv[i]);
    const bool takes_value = a.find('=') == std::string::npos &&
                             (a == "--server" || a == "--curve-secret" ||
                              a == "--curve-server-key" || a == "--log");
    if (takes_value && i + 1 < argc) leading.push_back(argv[++i]);
  }
  if (i < argc) out.push_back(argv[i++]);  // the command
  // A subcommand word stays second ("submit train").
  if (out.size() == 2 && std::string(out[1]) == "submit" && i < argc) out.push_back(argv[i++]);
  out.insert(out.end(), leading.begin(), leading.end());
  for (; i < argc; ++i) out.push_back(argv[i]);
  return out;
}

int Command(int argc, char** argv) {
  std::string cmd = argv[1];
  if (cmd == "--help" || cmd == "-h" || cmd == "help") {
    mtc::Flags f("mtc", kUsage, "Thin client of mtc-server. 'mtc COMMAND --help' shows a command's options.");
    AddGlobalFlags(f);
    std::cout << f.HelpText();
    return 0;
  }
  if (cmd == "--version") {
    mtc::Flags f("mtc", kUsage, "");
    char* args[] = {argv[0], argv[1]};
    return f.Parse(2, args).value_or(0);
  }
  if (cmd == "submit") return Submit(argc, argv);
  if (cmd == "keygen") return Keygen(argc, argv);
  struct Spec {
    const char* args;     // positional arguments
    size_t needs;         // how many
    const char* summary;
  };
  static const std::map<std::string, Spec> kCommands = {
      {"list", {"", 0, "Lists jobs, newest first."}},
      {"status", {"JOB", 1, "Shows one job: kind, state, progress, reason."}},
      {"cancel", {"JOB", 1, "Cancels a queued or running job."}},
      {"watch", {"JOB", 1, "Follows a job until it ends: one progress line on a terminal, a line "
                           "every --interval seconds otherwise; exit 0 when it succeeded, 1 when "
                           "it failed or was cancelled."}},
      {"results", {"JOB", 1, "Prints a job's evaluation tables (an eval job's Table III, a train "
                             "job's periodic evaluations)."}},
      {"events", {"JOB", 1, "Prints a job's progress events as CSV."}},
      {"download", {"JOB NAME", 2, "Fetches an artifact: policy, best, checkpoint, metrics (train "
                                   "jobs: metrics.csv), report (eval jobs)."}},
      {"plot", {"JOB", 1, "Draws a train job's metrics (learning curve per category, learner "
                          "rate and losses, periodic held-out evaluation beside TL) into a PNG "
                          "with gnuplot."}},
  };
  auto it = kCommands.find(cmd);
  if (it == kCommands.end()) {
    std::vector<std::string> names{"submit", "keygen"};
    for (const auto& [n, _] : kCommands) names.push_back(n);
    const std::string near = mtc::ClosestSpelling(cmd, names);
    std::cerr << "mtc: unknown command '" << Safe(cmd) << "'"
              << (near.empty() ? "" : " (did you mean '" + near + "'?)") << "\n\nusage: " << kUsage
              << "\n";
    return kExitUsage;
  }
  mtc::Flags f("mtc " + cmd,
               "mtc " + cmd + (it->second.args[0] ? std::string(" ") + it->second.args : "") +
                   " [options]",
               it->second.summary);
  AddGlobalFlags(f);
  if (cmd == "list") f.Add("limit", "50", "at most N jobs");
  if (cmd == "status") {
    // Scripts read the one line (`mtc status JOB | awk '{print $3}'`): the
    // details are shown on a terminal, or when asked for.
    f.AddBool("details", isatty(STDOUT_FILENO) != 0,
              "also times, spec, artifacts and the last periodic evaluation (default: on on a "
              "terminal, off when piped)");
  }
  if (cmd == "watch") {
    f.AddBool("verbose", false, "print every event (each episode, learner report, lease refusal)");
    f.Add("interval", "10", "not a terminal: seconds between progress lines");
  }
  if (cmd == "results") {
    f.Add("format", "md", "output format").Choices({"md", "csv", "json"});
    f.AddBool("per-scenario", false, "add the per-scenario table");
    f.Add("vs", "",
          "instead: each cell's difference from METHOD (e.g. tl) over the same scenario x seed "
          "episodes, with its paired 95 % interval; established only when it excludes zero");
    f.AddList("with", "",
              "JOB[,JOB]: add the episodes of these eval jobs (one table, e.g. baselines run "
              "once and a policy later on the same scenarios and seeds)");
  }
  if (cmd == "download") {
    f.Add("out", "", "output file (default: JOB-NAME.pb; .md for report, .csv for metrics)");
  }
  if (cmd == "plot") f.Add("out", "", "PNG file (default: JOB-metrics.png)");
  if (auto rc = f.Parse(argc, argv, 2)) return *rc;
  const auto& pos = f.positional();
  if (pos.size() != it->second.needs) {
    std::cerr << "mtc " << cmd << ": "
              << (pos.size() < it->second.needs
                      ? std::string("needs ") + it->second.args
                      : "takes " + std::to_string(it->second.needs) + " argument(s), got " +
                            std::to_string(pos.size()))
              << "\n(usage: mtc " << cmd << " " << it->second.args << " [options])\n";
    return kExitUsage;
  }
  Client client(f.Get("server"), CurveOrExit(f));
  if (cmd == "list") {
    mtc::v1::ListJobs q;
    q.set_limit(static_cast<uint32_t>(f.GetInt("limit")));
    mtc::v1::ListJobsReply reply;
    if (auto st = client.Call(q, &reply); !st.ok()) return ExitFor(st);
    for (const auto& j : reply.jobs()) PrintJob(j);
    return 0;
  }
  if (cmd == "status" || cmd == "cancel") {
    mtc::v1::JobStatus reply;
    mtc::Status st;
    if (cmd == "status") {
      mtc::v1::GetJob q;
      q.set_job_id(pos[0]);
      st = client.Call(q, &reply);
    } else {
      mtc::v1::CancelJob q;
      q.set_job_id(pos[0]);
      st = client.Call(q, &reply);
    }
    if (!st.ok()) return ExitFor(st);
    PrintJob(reply);
    if (cmd == "status" && f.GetBool("details")) PrintJobDetails(client, reply);
    return 0;
  }
  if (cmd == "watch") {
    WatchOptions opt;
    opt.verbose = f.GetBool("verbose");
    opt.interval_s = f.GetDouble("interval");
    return Watch(client, pos[0], opt);
  }
  if (cmd == "results") {
    return Results(client, pos[0], f.Get("format"), f.GetBool("per-scenario"), f.Get("vs"),
                   f.GetList("with"));
  }
  if (cmd == "events") return Events(client, pos[0]);
  if (cmd == "plot") return Plot(client, pos[0], f.Get("out"));
  return Download(client, pos[0], pos[1], f.Get("out"));
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << "usage: " << kUsage << "\n";
    return kExitUsage;
  }
  std::vector<char*> args = CommandFirst(argc, argv);
  if (args.size() < 2) {
    std::cerr << "mtc: no command\n\nusage: " << kUsage << "\n";
    return kExitUsage;
  }
  return Command(static_cast<int>(args.size()), args.data());
}
