// `mtc-worker serve`: a pool member of mtc-server. Registers on the cluster
// API (cluster/member_agent.h), then runs each assignment it gets:
//  - TrainWork: the training loop (worker/train_loop.h) against the learner
//    endpoints of the assignment, WorkerProgress reported every second and
//    after every episode, until the server withdraws the assignment;
//  - EvalWork: each EvalTask as one evaluation episode (worker/rollout.h),
//    answered with an EvalResult keyed by its task_key. A task that fails
//    (bad scenario, bad policy file, SUMO error) is reported with
//    metrics.failed and the error, and the worker goes on.
// Scenarios and policies come by hash (ContentRef) into the worker's cache
// (cluster/content_cache.h), fetched from the server when missing. A task
// whose content cannot be had (the cache full or read-only, a transfer that
// does not match its hash) fails the assignment, naming why: the server
// gives the task to another worker.
#pragma once

#include <atomic>
#include <string>

#include "common/security.h"
#include "common/status.h"
#include "mtc/v1/jobs.pb.h"
#include "worker/env.h"

namespace mtc::worker {

// The environment knobs of a job (zero fields keep the paper's defaults).
// InvalidArgument for options this worker does not offer.
StatusOr<EnvConfig> EnvConfigFromProto(const mtc::v1::EnvConfig& proto);

// Registers with the server at `server` and runs assignments until *stop.
// Blocking; one per process (it owns the process's libsumo simulation).
// `health_file`: see cluster::MemberOptions::health_file (empty: none).
// `security`: this member's CURVE keys and the server's public key (also
// used towards learners that advertise a CURVE key).
// `home`: the member's own directory; assignment content (scenarios,
// policies) is cached in home/cache, at most cache_max_bytes (soft cap,
// least recently used evicted first; 0: no cap).
struct WorkerStorage {
  std::string home;  // empty: cluster::DefaultMemberHome()
  uint64_t cache_max_bytes = 4ull << 30;
};
Status Serve(const std::string& server, const std::string& member_id, const std::atomic<bool>* stop,
             const std::string& health_file = "", const transport::SocketSecurity& security = {},
             const WorkerStorage& storage = {});

// Entry point; argv[1] is "serve". Returns the exit code.
int ServeMain(int argc, char** argv);

}  // namespace mtc::worker
