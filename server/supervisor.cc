#include "server/supervisor.h"

#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstring>
#include <thread>

namespace mtc::server {

using Clock = std::chrono::steady_clock;

Supervisor::~Supervisor() { StopAll(); }

void Supervisor::Add(std::string name, std::vector<std::string> argv) {
  Child c;
  c.name = std::move(name);
  c.argv = std::move(argv);
  c.next_start = Clock::now();
  children_.push_back(std::move(c));
}

void Supervisor::Start(Child& child) {
  std::vector<char*> args;
  for (auto& a : child.argv) args.push_back(a.data());
  args.push_back(nullptr);
  const pid_t parent = getpid();
  pid_t pid = fork();
  if (pid < 0) {
    spdlog::error("supervisor: fork for {} failed: {}", child.name, std::strerror(errno));
    child.next_start = Clock::now() + child.backoff;
    return;
  }
  if (pid == 0) {
    setpgid(0, 0);
    // A server that dies (kill -9, crash) takes its local pool with it at
    // once (SIGKILL): no orphaned learner goes on writing into the job's
    // artifact directory or reporting into the next server on this home
    // (with SIGTERM it wrote a final checkpoint meanwhile). The next server
    // resumes from the last periodic checkpoint. A server that stops
    // normally stops its children with SIGTERM first (StopAll).
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (getppid() != parent) _exit(0);  // the server died before prctl
    execv(args[0], args.data());
    std::fprintf(stderr, "supervisor: cannot exec %s: %s\n", args[0], std::strerror(errno));
    _exit(127);
  }
  child.pid = pid;
  child.started = Clock::now();
  spdlog::info("supervisor: started {} (pid {})", child.name, pid);
}

std::vector<std::pair<std::string, std::string>> Supervisor::Poll() {
  std::vector<std::pair<std::string, std::string>> exited;
  auto now = Clock::now();
  for (auto& c : children_) {
    if (c.pid > 0) {
      int status = 0;
      pid_t r = waitpid(c.pid, &status, WNOHANG);
      if (r == c.pid) {
        auto up = now - c.started;
        if (up > std::chrono::seconds(60)) c.backoff = std::chrono::milliseconds(1000);
        const std::string how = WIFEXITED(status)
                                    ? "exit code " + std::to_string(WEXITSTATUS(status))
                                    : "signal " + std::to_string(WTERMSIG(status));
        spdlog::warn("supervisor: {} (pid {}) exited ({}); restarting in {} ms", c.name, c.pid, how,
                     c.backoff.count());
        exited.emplace_back(c.name, how);
        c.pid = -1;
        c.next_start = now + c.backoff;
        c.backoff = std::min(c.backoff * 2, std::chrono::milliseconds(30000));
        ++c.restarts;
      }
    }
    if (c.pid <= 0 && now >= c.next_start) Start(c);
  }
  return exited;
}

void Supervisor::StopAll() {
  for (auto& c : children_) {
    if (c.pid > 0) kill(c.pid, SIGTERM);
  }
  auto deadline = Clock::now() + std::chrono::seconds(3);
  for (auto& c : children_) {
    while (c.pid > 0) {
      int status = 0;
      pid_t r = waitpid(c.pid, &status, WNOHANG);
      if (r == c.pid || r < 0) {
        c.pid = -1;
        break;
      }
      if (Clock::now() > deadline) {
        kill(c.pid, SIGKILL);
        waitpid(c.pid, &status, 0);
        c.pid = -1;
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
}

int Supervisor::restarts() const {
  int n = 0;
  for (const auto& c : children_) n += c.restarts;
  return n;
}

}  // namespace mtc::server
