// Starts and supervises local pool processes (mtc-learner serve,
// mtc-worker serve) on this machine: a process that exits is restarted with
// exponential backoff (1 s doubling to 30 s; reset after 60 s of uptime).
// Children get SIGTERM when the server process dies (PR_SET_PDEATHSIG).
// Not thread-safe: owned by the server's event-loop thread, which calls
// Poll() regularly.
#pragma once

#include <sys/types.h>

#include <chrono>
#include <string>
#include <utility>
#include <vector>

namespace mtc::server {

class Supervisor {
 public:
  struct Child {
    std::string name;               // e.g. "local-worker-0"
    std::vector<std::string> argv;  // argv[0] is the executable path
    pid_t pid = -1;
    int restarts = 0;
    std::chrono::steady_clock::time_point started, next_start;
    std::chrono::milliseconds backoff{1000};
  };

  Supervisor() = default;
  ~Supervisor();  // stops every child (SIGTERM, then SIGKILL after 3 s)
  Supervisor(const Supervisor&) = delete;
  Supervisor& operator=(const Supervisor&) = delete;

  // Adds a child to supervise; it is started by the next Poll().
  void Add(std::string name, std::vector<std::string> argv);
  // Reaps exited children and (re)starts those that are due. Non-blocking.
  // Returns the children that exited since the last call: (name, how).
  std::vector<std::pair<std::string, std::string>> Poll();
  // Stops every child and waits for them.
  void StopAll();
  const std::vector<Child>& children() const { return children_; }
  // Total restarts of all children (for tests and metrics).
  int restarts() const;

 private:
  void Start(Child& child);
  std::vector<Child> children_;
};

}  // namespace mtc::server
