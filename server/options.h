// How an mtc-server runs: its home, endpoints, liveness, retry limits,
// CURVE policy and policy directories (mtc-server's flags, server/main.cc).
#pragma once

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include "common/transport.h"

namespace mtc::server {

struct ServerOptions {
  std::string home = "./mtc-data";  // MTC_HOME
  std::string client_endpoint = "tcp://127.0.0.1:7700";
  std::string cluster_endpoint = "tcp://127.0.0.1:7701";
  std::chrono::milliseconds heartbeat_interval{500};
  uint32_t liveness = 6;              // missed intervals before a member is dead
  uint32_t max_learner_restarts = 3;  // per job, then the job fails
  uint32_t max_task_attempts = 3;     // per eval task / worker failures per train job x workers
  // CURVE (common/security.h): with curve.keys set both APIs are CURVE
  // servers; a client's key must be in allowed_clients, a member's in
  // allowed_members (which learners also apply to their data sockets).
  // Without keys, a bind beyond loopback needs curve.allow_plain_remote.
  transport::SocketSecurity curve;
  transport::AllowList allowed_clients, allowed_members;
  // Directories whose policy files an evaluation may name by path (besides
  // job:<id> references to the jobs' own artifacts). Empty: only
  // MTC_HOME/policies. A named file must resolve (symlinks followed) into
  // one of them and be a regular file of at most kMaxPolicyFileBytes.
  std::vector<std::string> policy_dirs;
  // Move a damaged job store aside and start a new one (mtc-server --init)
  // instead of refusing to start.
  bool init_store = false;
};

}  // namespace mtc::server
