#include "server/supervisor.h"

#include <gtest/gtest.h>
#include <signal.h>

#include <thread>

namespace {

using namespace std::chrono_literals;

TEST(Supervisor, RestartsExitedChildWithBackoff) {
  mtc::server::Supervisor sup;
  sup.Add("quick", {"/bin/sh", "-c", "exit 3"});
  auto start = std::chrono::steady_clock::now();
  // First start is immediate; the exit is seen, the restart waits 1 s, then 2 s.
  while (std::chrono::steady_clock::now() - start < 2500ms) {
    sup.Poll();
    std::this_thread::sleep_for(10ms);
  }
  // Starts at ~0 s, ~1 s and ~3 s: two restarts seen by now, not a tight loop.
  EXPECT_EQ(sup.restarts(), 2);
  EXPECT_EQ(sup.children()[0].backoff, 4000ms);
}

TEST(Supervisor, StopAllEndsLongRunningChildren) {
  mtc::server::Supervisor sup;
  sup.Add("sleeper", {"/bin/sleep", "60"});
  sup.Poll();
  pid_t pid = sup.children()[0].pid;
  ASSERT_GT(pid, 0);
  EXPECT_EQ(kill(pid, 0), 0);
  auto start = std::chrono::steady_clock::now();
  sup.StopAll();
  EXPECT_LT(std::chrono::steady_clock::now() - start, 3500ms);
  EXPECT_NE(kill(pid, 0), 0);  // gone (reaped)
  EXPECT_EQ(sup.children()[0].pid, -1);
}

TEST(Supervisor, MissingExecutableIsRestartedNotFatal) {
  mtc::server::Supervisor sup;
  sup.Add("ghost", {"/nonexistent/mtc-worker", "serve"});
  for (int i = 0; i < 30; ++i) {
    sup.Poll();
    std::this_thread::sleep_for(10ms);
  }
  EXPECT_EQ(sup.restarts(), 1);  // exec failed (exit 127), restart pending after backoff
}

}  // namespace
