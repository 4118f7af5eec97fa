// Training mode: episodes with the learner's current policy (stochastic
// actions), transitions streamed to the learner.
//
// Two threads. The simulation thread (the caller of Run) steps the Env, runs
// inference and batches transitions. A link thread owns every socket (zmq(7):
// one owner per socket): it fetches weights from the snapshot ROUTER
// (mtc.v1.WeightsRequest) until it has some, subscribes to the weights PUB,
// validates every PolicyWeights it gets (wrong shape/invalid or a version <=
// the one held: rejected, counted, current policy kept), and pushes the
// queued TransitionBatches (PUSH, bounded HWM, OverflowPolicy::kBlock with a
// short timeout; a batch not taken stays queued). The learner paces the
// worker: when the send queue is full the simulation thread waits (counted in
// TrainStats.paced_s), so a learner that reads slowly gets the CPU instead of
// transitions to drop.
// The simulation picks newer weights up between steps without waiting, and
// flushes the open batch first, so every batch names the version that chose
// its actions. When the learner goes away the worker keeps its last policy;
// the link re-requests a snapshot with exponential backoff, and the send queue
// between the threads is bounded (the simulation waits for room).
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "common/security.h"
#include "common/status.h"
#include "mtc/v1/policy.pb.h"
#include "nn/policy.h"
#include "worker/env.h"
#include "worker/scenario.h"
#include "worker/simulator.h"

namespace mtc::worker {

struct TrainConfig {
  std::vector<ScenarioInfo> scenarios;       // sampled per episode (seeded)
  std::vector<double> penetrations = {1.0};  // sampled per episode
  std::string transitions_endpoint;          // learner PULL
  std::string weights_pub_endpoint;          // learner PUB
  std::string weights_snapshot_endpoint;     // learner ROUTER
  // CURVE towards the learner: this worker's keys and the learner's public
  // key (LearnerEndpoints.curve_public_key); empty: plain text.
  transport::SocketSecurity learner_security;
  int episode_steps = 1000;
  int64_t max_episodes = -1;  // <0: no limit
  double max_wall_s = -1;     // <0: no limit
  uint64_t seed = 0;
  std::string worker_id = "worker";
  std::string assignment_id;    // lease token stamped on every batch (empty: none)
  int batch_transitions = 512;  // flush a batch at this many transitions
  // Bound of the queue between the threads, and the PUSH socket's high-water
  // mark: small, so that what waits in flight is fresh (a few seconds of the
  // learner's consumption, not minutes).
  int send_queue_batches = 4;
  int push_hwm = 2;
  int send_timeout_ms = 50;     // a send not taken this fast is retried later
  int pace_max_wait_ms = 5000;  // a learner that takes nothing this long is away
  int snapshot_timeout_ms = 1000;
  int resync_after_ms = 10000;  // re-request a snapshot after this long without weights
  int backoff_max_ms = 8000;
  int shutdown_grace_ms = 300;  // for ZeroMQ to flush the last batches at exit
  EnvConfig env;
};

// The worker's check of PolicyWeights from the learner (PUB or snapshot):
// dimensions against this worker's observation size and act_dim 1, then
// nn::Policy::FromWeights. InvalidArgument with the reason.
StatusOr<std::shared_ptr<const nn::Policy>> AcceptPolicyWeights(const mtc::v1::PolicyWeights& w,
                                                                int obs_dim);

struct TrainStats {
  uint64_t episodes = 0, failed_episodes = 0, env_steps = 0, transitions = 0;
  uint64_t batches_queued = 0, batches_sent = 0;
  uint64_t batches_dropped_queue = 0;   // dropped at stop while the queue was full
  uint64_t batches_dropped_socket = 0;  // unused since pacing (kept for the JSON output)
  uint64_t send_stalls = 0;             // sends not taken within send_timeout_ms (retried)
  double paced_s = 0;                   // simulation time spent waiting for the learner
  uint64_t weights_applied = 0, weights_rejected_invalid = 0, weights_rejected_stale = 0;
  uint64_t snapshot_requests = 0, snapshot_failures = 0;
  uint64_t policy_version = 0;
  double last_episode_return = 0;
  uint32_t collisions = 0;               // all episodes so far
  uint32_t last_episode_collisions = 0;  // the last finished episode
  mtc::v1::EpisodeMetrics last_episode;  // the last finished episode's metrics (method "train")
  std::string last_error;
};

class TrainLoop {
 public:
  // `sim` must outlive the loop.
  TrainLoop(Simulator* sim, TrainConfig config);
  ~TrainLoop();
  TrainLoop(const TrainLoop&) = delete;
  TrainLoop& operator=(const TrainLoop&) = delete;

  // Blocks: waits for the first weights, then runs episodes until
  // max_episodes, max_wall_s or *stop (checked between steps). Unavailable
  // when it stops before any weights arrived; InvalidArgument for a bad
  // config. Failed episodes (SUMO errors) are counted and skipped.
  Status Run(const std::atomic<bool>* stop);
  // Snapshot of the counters; thread-safe.
  TrainStats stats() const;

 private:
  struct Link;
  class Episodes;  // the simulation thread's side (train_loop.cc)
  Simulator* sim_;
  TrainConfig config_;
  std::unique_ptr<Link> link_;  // created with the loop, so that stats() never races with Run()
  bool started_ = false;
};

}  // namespace mtc::worker
