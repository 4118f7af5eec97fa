// mtc-bench-server-load: a bounded load test of mtc-server on loopback.
//
// Starts a real mtc-server (on a synthetic catalog built by mtc-scenarios,
// in a temporary MTC_HOME), then, at the same time:
//   - N clients (threads, one DEALER each) poll GetJob / WatchJob / ListJobs
//     with a random pause of up to --poll-ms between requests;
//   - one submitter sends --jobs evaluation jobs (notl, a few short tasks);
//   - M simulated members (the real MemberAgent, role worker) register,
//     heartbeat, take the eval assignments and answer each task with a
//     made-up EpisodeMetrics after --work-ms (no SUMO).
// It stops when every job is finished (or after --max-s), prints the reply
// latency seen by the clients (p50/p90/p99/max), the members' report latency
// and the machine load, and checks that nothing was lost: every submitted
// job is listed, succeeded, has contiguous event numbers, its submitted /
// started / finished events, one event and one stored result per task.
// Exit code 0 when nothing was lost and no request failed, 1 otherwise.
#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <mutex>
#include <optional>
#include <random>
#include <regex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "common/file_util.h"
#include "common/flags.h"
#include "cluster/member_agent.h"
#include "common/transport.h"
#include "mtc/v1/cluster.pb.h"
#include "mtc/v1/jobs.pb.h"

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

std::string SelfDir() {
  std::error_code ec;
  auto p = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string(".") : p.parent_path().string();
}

std::string LoadAvg() {
  std::ifstream in("/proc/loadavg");
  std::string a, b, c;
  in >> a >> b >> c;
  return a + " " + b + " " + c;
}

// Latency samples (microseconds) of one kind of call, merged from threads.
struct Samples {
  std::mutex mu;
  std::vector<double> us;
  void Add(const std::vector<double>& v) {
    std::lock_guard<std::mutex> l(mu);
    us.insert(us.end(), v.begin(), v.end());
  }
  std::string Summary() {
    std::lock_guard<std::mutex> l(mu);
    if (us.empty()) return "no samples";
    std::sort(us.begin(), us.end());
    auto q = [&](double p) {
      return us[std::min(us.size() - 1, static_cast<size_t>(p * static_cast<double>(us.size())))];
    };
    char buf[200];
    std::snprintf(buf, sizeof(buf), "n=%zu p50 %.2f ms, p90 %.2f ms, p99 %.2f ms, max %.2f ms",
                  us.size(), q(0.5) / 1e3, q(0.9) / 1e3, q(0.99) / 1e3, us.back() / 1e3);
    return buf;
  }
};

double MicrosSince(Clock::time_point t) {
  return std::chrono::duration<double, std::micro>(Clock::now() - t).count();
}

bool Terminal(mtc::v1::JobState s) {
  return s == mtc::v1::JOB_STATE_SUCCEEDED || s == mtc::v1::JOB_STATE_FAILED ||
         s == mtc::v1::JOB_STATE_CANCELLED;
}

struct Options {
  int clients = 0, jobs = 0, members = 0, poll_ms = 0;
  std::chrono::milliseconds work{0}, submit_pause{0};
  uint32_t repeats = 0;
  double max_s = 0;
  std::string heartbeat_ms, bin, home;
};

// The flags; nullopt and *rc set when the run ends here (help, bad flags).
std::optional<Options> ParseOptions(int argc, char** argv, int* rc) {
  mtc::Flags f("mtc-bench-server-load", "mtc-bench-server-load [options]",
               "Load test of mtc-server on loopback: concurrent polling clients, job "
               "submissions and simulated members; prints reply latency percentiles and checks "
               "that no job or event was lost.");
  f.Add("clients", "200", "concurrent polling clients");
  f.Add("jobs", "50", "evaluation jobs submitted");
  f.Add("members", "32", "simulated members (MemberAgent, role worker)");
  f.Add("poll-ms", "100", "each client waits a random 0..poll-ms between requests");
  f.Add("submit-ms", "100", "pause between two submissions");
  f.Add("work-ms", "20", "fake work per evaluation task");
  f.Add("repeats", "2", "repeats per job (tasks = test scenarios x repeats)");
  f.Add("max-s", "120", "give up after this many seconds");
  f.Add("heartbeat-ms", "200", "the server's heartbeat interval (members poll for work with it)");
  f.Add("bin-dir", "", "directory of mtc-server and mtc-scenarios (default: next to this binary)");
  f.Add("home", "", "MTC_HOME to use and keep (default: a temporary one, removed)");
  if (auto r = f.Parse(argc, argv)) {
    *rc = *r;
    return std::nullopt;
  }
  // 32 members log every assignment at info: the figures are the output.
  if (f.Get("log").empty() && std::getenv("MTC_LOG") == nullptr) {
    spdlog::set_level(spdlog::level::warn);
  }
  Options o;
  o.clients = static_cast<int>(f.GetInt("clients"));
  o.jobs = static_cast<int>(f.GetInt("jobs"));
  o.members = static_cast<int>(f.GetInt("members"));
  o.poll_ms = static_cast<int>(f.GetInt("poll-ms"));
  o.work = std::chrono::milliseconds(f.GetInt("work-ms"));
  o.submit_pause = std::chrono::milliseconds(f.GetInt("submit-ms"));
  o.repeats = static_cast<uint32_t>(f.GetInt("repeats"));
  o.max_s = f.GetDouble("max-s");
  o.heartbeat_ms = f.Get("heartbeat-ms");
  o.bin = f.Get("bin-dir").empty() ? SelfDir() : f.Get("bin-dir");
  o.home = f.Get("home");
  if (o.clients < 1 || o.jobs < 1 || o.members < 1) {
    std::cerr << "mtc-bench-server-load: --clients, --jobs and --members must be positive\n";
    *rc = 2;
    return std::nullopt;
  }
  return o;
}

// The real mtc-server, in its own process.
struct ServerProcess {
  pid_t pid = -1;
  std::string client_ep, cluster_ep;
  void Stop() {
    kill(pid, SIGTERM);
    int status = 0;
    waitpid(pid, &status, 0);
  }
};

// The working directory: --home (kept) or a temporary one; empty on failure.
std::string MakeBase(const Options& o) {
  if (!o.home.empty()) {
    std::string base = fs::absolute(o.home).string();
    fs::create_directories(base);
    return base;
  }
  char tmpl[] = "/tmp/mtc-load.XXXXXX";
  if (!mkdtemp(tmpl)) {
    std::perror("mkdtemp");
    return "";
  }
  return tmpl;
}

// A synthetic catalog (once per base), then mtc-server on it; false (said on
// stderr) when either does not come up.
bool StartServer(const Options& o, const std::string& base, ServerProcess* server) {
  const std::string catalog = base + "/catalog", home = base + "/home";
  std::string synth = "'" + o.bin + "/mtc-scenarios' synth --out '" + catalog +
                      "' --demands 1000 > '" + base + "/synth.log' 2>&1";
  if (!fs::exists(catalog + "/catalog.json") && std::system(synth.c_str()) != 0) {
    std::cerr << "mtc-bench-server-load: " << synth << " failed (see " << base << "/synth.log)\n";
    return false;
  }
  fs::remove(home + "/server.json");
  server->pid = fork();
  if (server->pid == 0) {
    std::string log = base + "/server.log";
    FILE* out = std::freopen(log.c_str(), "a", stdout);
    if (out) dup2(fileno(stdout), 2);
    std::string exe = o.bin + "/mtc-server";
    execl(exe.c_str(), exe.c_str(), "--home", home.c_str(), "--catalog", catalog.c_str(),
          "--client-bind", "tcp://127.0.0.1:*", "--cluster-bind", "tcp://127.0.0.1:*",
          "--heartbeat-ms", o.heartbeat_ms.c_str(), "--log=warn", static_cast<char*>(nullptr));
    std::perror("exec mtc-server");
    _exit(127);
  }
  for (int i = 0; i < 200 && server->client_ep.empty(); ++i) {
    std::this_thread::sleep_for(50ms);
    auto json = mtc::ReadFile(home + "/server.json");
    if (!json.ok()) continue;
    std::smatch m;
    std::regex re("\"client\":\"([^\"]+)\",\"cluster\":\"([^\"]+)\"");
    if (std::regex_search(*json, m, re)) {
      server->client_ep = m[1];
      server->cluster_ep = m[2];
    }
  }
  if (server->client_ep.empty()) {
    std::cerr << "mtc-bench-server-load: mtc-server did not start (see " << base
              << "/server.log)\n";
    server->Stop();
    return false;
  }
  return true;
}

// What the threads of one run share and measure.
struct Load {
  zmq::context_t ctx{2};
  std::atomic<bool> stop_members{false}, stop_clients{false};
  Samples client_lat, submit_lat, report_lat;
  std::atomic<uint64_t> client_errors{0}, member_errors{0}, tasks_done{0};
  uint64_t submit_errors = 0;
  std::mutex ids_mu;
  std::vector<std::string> ids;  // submitted job ids
  std::vector<std::unique_ptr<mtc::cluster::MemberAgent>> agents;
  std::vector<std::thread> member_threads, clients;
};

// One simulated member's work: each task answered with made-up metrics
// after `work`.
mtc::Status FakeEval(Load& load, std::chrono::milliseconds work, const mtc::v1::Assignment& as,
                     mtc::cluster::WorkContext& wc) {
  if (!as.has_eval()) return mtc::InvalidArgument("simulated member: eval work only");
  std::vector<double> lat;
  for (const auto& t : as.eval().tasks()) {
    std::this_thread::sleep_for(work);
    if (wc.cancelled()) break;
    mtc::v1::EvalResult r;
    r.set_member_id(wc.member_id());
    r.set_job_id(as.job_id());
    r.set_task_key(t.task_key());
    r.set_assignment_id(wc.assignment_id());
    auto* m = r.mutable_metrics();
    m->set_scenario_id(t.scenario_id());
    m->set_method(t.method());
    m->set_penetration(t.penetration());
    m->set_seed(t.seed());
    m->set_steps(t.horizon_steps());
    m->set_policy_ref("simulated by mtc-bench-server-load");
    auto t0 = Clock::now();
    auto st = wc.Report(r);
    lat.push_back(MicrosSince(t0));
    if (st.ok()) {
      ++load.tasks_done;
    } else {
      ++load.member_errors;
    }
  }
  load.report_lat.Add(lat);
  return mtc::Status::Ok();
}

void StartMembers(Load& load, const Options& o, const std::string& cluster_ep) {
  for (int i = 0; i < o.members; ++i) {
    mtc::cluster::MemberOptions opt;
    opt.server = cluster_ep;
    opt.role = mtc::v1::MEMBER_ROLE_WORKER;
    opt.member_id = "sim-member-" + std::to_string(i);
    load.agents.push_back(std::make_unique<mtc::cluster::MemberAgent>(load.ctx, opt));
  }
  for (auto& agent : load.agents) {
    load.member_threads.emplace_back([&load, work = o.work, a = agent.get()] {
      (void)a->Run(
          [&](const mtc::v1::Assignment& as, mtc::cluster::WorkContext& wc) {
            return FakeEval(load, work, as, wc);
          },
          &load.stop_members);
    });
  }
}

// One polling client: GetJob, WatchJob or ListJobs after a random pause.
void Poll(Load& load, int i, int poll_ms, const std::string& client_ep) {
  mtc::transport::RequestClient rpc(load.ctx, client_ep, "load-client-" + std::to_string(i));
  std::mt19937 rng(static_cast<unsigned>(i) * 7919u + 1u);
  std::vector<double> lat;
  while (!load.stop_clients) {
    std::this_thread::sleep_for(
        std::chrono::milliseconds(std::uniform_int_distribution<int>(0, poll_ms)(rng)));
    std::string id;
    {
      std::lock_guard<std::mutex> l(load.ids_mu);
      if (!load.ids.empty()) {
        id = load.ids[std::uniform_int_distribution<size_t>(0, load.ids.size() - 1)(rng)];
      }
    }
    int kind = std::uniform_int_distribution<int>(0, 9)(rng);
    auto t0 = Clock::now();
    mtc::Status st;
    if (id.empty() || kind == 0) {
      mtc::v1::ListJobs q;
      q.set_limit(20);
      mtc::v1::ListJobsReply reply;
      st = rpc.Call(q, &reply, 10s);
    } else if (kind < 7) {
      mtc::v1::GetJob q;
      q.set_job_id(id);
      mtc::v1::JobStatus reply;
      st = rpc.Call(q, &reply, 10s);
    } else {
      mtc::v1::WatchJob q;
      q.set_job_id(id);
      mtc::v1::WatchJobReply reply;
      st = rpc.Call(q, &reply, 10s);
    }
    lat.push_back(MicrosSince(t0));
    if (!st.ok()) ++load.client_errors;
  }
  load.client_lat.Add(lat);
}

void StartClients(Load& load, const Options& o, const std::string& client_ep) {
  for (int i = 0; i < o.clients; ++i) {
    load.clients.emplace_back([&load, i, poll_ms = o.poll_ms, client_ep] {
      Poll(load, i, poll_ms, client_ep);
    });
  }
}

// --jobs evaluation jobs, --submit-ms apart; the ids of those taken.
std::vector<std::string> SubmitJobs(Load& load, const Options& o, const std::string& client_ep) {
  mtc::transport::RequestClient submitter(load.ctx, client_ep, "load-submitter");
  std::vector<double> sub_lat;
  for (int j = 0; j < o.jobs; ++j) {
    mtc::v1::SubmitJob s;
    auto* e = s.mutable_eval();
    e->set_name("load-" + std::to_string(j));
    e->add_methods("notl");
    e->mutable_scenarios()->set_split("test");
    e->set_repeats(o.repeats);
    e->set_horizon_steps(10);
    e->set_seed(static_cast<uint64_t>(j) * 100);
    mtc::v1::SubmitJobReply reply;
    auto t0 = Clock::now();
    auto st = submitter.Call(s, &reply, 10s);
    sub_lat.push_back(MicrosSince(t0));
    if (!st.ok()) {
      ++load.submit_errors;
      std::cerr << "submit " << j << ": " << st.ToString() << "\n";
    } else {
      std::lock_guard<std::mutex> l(load.ids_mu);
      load.ids.push_back(reply.job_id());
    }
    std::this_thread::sleep_for(o.submit_pause);
  }
  load.submit_lat.Add(sub_lat);
  std::lock_guard<std::mutex> l(load.ids_mu);
  return load.ids;
}

// Until every job is finished or `max_s` since `t_start`; whether all are.
bool WaitAllDone(mtc::transport::RequestClient& checker, const std::vector<std::string>& ids,
                 Clock::time_point t_start, double max_s) {
  bool all_done = false;
  while (!all_done && std::chrono::duration<double>(Clock::now() - t_start).count() < max_s) {
    std::this_thread::sleep_for(250ms);
    all_done = true;
    for (const auto& id : ids) {
      mtc::v1::GetJob q;
      q.set_job_id(id);
      mtc::v1::JobStatus js;
      if (!checker.Call(q, &js, 10s).ok() || !Terminal(js.state())) {
        all_done = false;
        break;
      }
    }
  }
  return all_done;
}

struct LossCheck {
  uint64_t lost = 0, events_total = 0;
};

// One job: listed, succeeded, contiguous events with its lifecycle, one
// event and one stored result per task.
void CheckJob(mtc::transport::RequestClient& checker, const std::string& id,
              const std::set<std::string>& listed, LossCheck* check) {
  auto problem = [&](const std::string& what) {
    ++check->lost;
    std::cerr << "LOST: " << id << ": " << what << "\n";
  };
  if (!listed.count(id)) problem("not in ListJobs");
  uint64_t after = 0, expect = 1, episode_events = 0;
  bool submitted_ev = false, started_ev = false, finished_ev = false;
  mtc::v1::JobStatus status;
  while (true) {
    mtc::v1::WatchJob q;
    q.set_job_id(id);
    q.set_after_seq(after);
    mtc::v1::WatchJobReply reply;
    if (auto st = checker.Call(q, &reply, 10s); !st.ok()) {
      problem("WatchJob: " + st.ToString());
      break;
    }
    status = reply.status();
    if (reply.events().empty()) break;
    for (const auto& e : reply.events()) {
      if (e.seq() != expect)
        problem("event seq " + std::to_string(e.seq()) + " after " + std::to_string(expect - 1));
      expect = e.seq() + 1;
      after = e.seq();
      ++check->events_total;
      const std::string& m = e.message();
      submitted_ev |= m.rfind("submitted", 0) == 0;
      started_ev |= m == "job started";
      finished_ev |= m.rfind("job succeeded", 0) == 0;
      episode_events += m.find(" episodes: ") != std::string::npos;
    }
  }
  if (status.state() != mtc::v1::JOB_STATE_SUCCEEDED) {
    problem("state " + mtc::v1::JobState_Name(status.state()) + " " + status.reason());
  }
  if (!submitted_ev || !started_ev || !finished_ev) problem("missing lifecycle event");
  mtc::v1::GetResults q;
  q.set_job_id(id);
  mtc::v1::GetResultsReply results;
  if (auto st = checker.Call(q, &results, 10s); !st.ok()) {
    problem("GetResults: " + st.ToString());
  } else if (static_cast<uint64_t>(results.report().episodes_size()) != episode_events ||
             episode_events == 0) {
    problem(std::to_string(results.report().episodes_size()) + " results, " +
            std::to_string(episode_events) + " episode events");
  }
}

// Nothing lost: every job listed, succeeded, with all its events and results.
LossCheck CheckNothingLost(mtc::transport::RequestClient& checker,
                           const std::vector<std::string>& submitted) {
  LossCheck check;
  std::set<std::string> listed;
  mtc::v1::ListJobs q;
  mtc::v1::ListJobsReply reply;
  if (auto st = checker.Call(q, &reply, 10s); !st.ok()) {
    std::cerr << "ListJobs: " << st.ToString() << "\n";
    ++check.lost;
  }
  for (const auto& j : reply.jobs()) listed.insert(j.job_id());
  for (const auto& id : submitted) CheckJob(checker, id, listed, &check);
  return check;
}

// The figures; true when nothing was lost and no request failed.
bool Report(Load& load, const Options& o, size_t submitted, bool all_done, double run_s,
            const std::string& load_before, const std::string& load_during,
            const LossCheck& check) {
  std::printf("mtc-bench-server-load: %d clients, %d jobs submitted, %d members, %.1f s\n",
              o.clients, o.jobs, o.members, run_s);
  std::printf("machine: %u cores, load average before %s, at the end %s\n",
              std::thread::hardware_concurrency(), load_before.c_str(), load_during.c_str());
  std::printf("client API replies (GetJob/WatchJob/ListJobs): %s, %.0f req/s\n",
              load.client_lat.Summary().c_str(),
              static_cast<double>(load.client_lat.us.size()) / std::max(run_s, 1e-9));
  std::printf("submissions: %s\n", load.submit_lat.Summary().c_str());
  std::printf("member reports (EvalResult): %s\n", load.report_lat.Summary().c_str());
  std::printf("errors: %llu client, %llu submit, %llu member; tasks reported %llu\n",
              static_cast<unsigned long long>(load.client_errors.load()),
              static_cast<unsigned long long>(load.submit_errors),
              static_cast<unsigned long long>(load.member_errors.load()),
              static_cast<unsigned long long>(load.tasks_done.load()));
  std::printf("lost: %llu (of %zu jobs, %llu events checked)%s\n",
              static_cast<unsigned long long>(check.lost), submitted,
              static_cast<unsigned long long>(check.events_total),
              all_done ? "" : "; NOT ALL FINISHED");
  const bool ok = check.lost == 0 && all_done && load.client_errors == 0 &&
                  load.submit_errors == 0 && load.member_errors == 0 &&
                  static_cast<int>(submitted) == o.jobs;
  std::printf("%s\n", ok ? "OK: no job or event lost" : "FAILED");
  return ok;
}

}  // namespace

// Setup (flags, catalog, server), the run (members, clients, submissions,
// until all jobs end), the check (nothing lost), the report.
int main(int argc, char** argv) {
  int rc = 0;
  const auto opt = ParseOptions(argc, argv, &rc);
  if (!opt) return rc;
  const std::string base = MakeBase(*opt);
  if (base.empty()) return 1;
  const std::string load_before = LoadAvg();
  ServerProcess server;
  if (!StartServer(*opt, base, &server)) return 1;

  Load load;
  StartMembers(load, *opt, server.cluster_ep);
  StartClients(load, *opt, server.client_ep);
  const auto t_start = Clock::now();
  const std::vector<std::string> submitted = SubmitJobs(load, *opt, server.client_ep);
  mtc::transport::RequestClient checker(load.ctx, server.client_ep, "load-checker");
  const bool all_done = WaitAllDone(checker, submitted, t_start, opt->max_s);
  const double run_s = std::chrono::duration<double>(Clock::now() - t_start).count();
  const std::string load_during = LoadAvg();
  load.stop_clients = true;
  for (auto& t : load.clients) t.join();

  const LossCheck check = CheckNothingLost(checker, submitted);
  load.stop_members = true;
  for (auto& t : load.member_threads) t.join();
  load.agents.clear();
  server.Stop();
  if (opt->home.empty()) fs::remove_all(base);
  return Report(load, *opt, submitted.size(), all_done, run_s, load_before, load_during, check)
             ? 0
             : 1;
}
