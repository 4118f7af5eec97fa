// `mtc watch JOB` (a job's progress until it ends) and `mtc events JOB`
// (its events as CSV).
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <iostream>
#include <sstream>
#include <thread>

#include "client/commands.h"

namespace mtc::cli {

namespace {

// A lease refusal (a worker's late report after its assignment changed) is
// routine in a clean run: shown with --verbose only.
bool Routine(const mtc::v1::JobEvent& e) {
  return e.message().rfind("refused stale ", 0) == 0;
}

}  // namespace

// `mtc watch`: on a terminal one progress line, rewritten in place (state,
// %, updates, updates/s, the last periodic evaluation, ETA) with the job's
// notable events printed above it; not on a terminal, the same line every
// --interval seconds and each notable event, flushed. --verbose: every event.
int Watch(Client& client, const std::string& job_id, const WatchOptions& opt) {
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
    mtc::v1::WatchJobReply reply;
    auto st = WatchPage(client, job_id, after, &reply, 5s);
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

// All events of a job as CSV: one line per event, oldest first.
int Events(Client& client, const std::string& job_id) {
  std::cout << "seq,unix_ms,state,updates,env_steps,episode_return,collisions,updates_per_s,"
               "progress,message\n";
  uint64_t after = 0;
  while (true) {
    mtc::v1::WatchJobReply reply;
    auto st = WatchPage(client, job_id, after, &reply, 10s);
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

}  // namespace mtc::cli
