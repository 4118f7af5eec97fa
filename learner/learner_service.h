// The learner process around Trainer: binds PULL (TransitionBatch), PUB
// (PolicyWeights) and ROUTER (WeightsRequest -> current PolicyWeights, or
// Error{NOT_READY} before any exist) and runs ingest and training in one
// loop on one thread, which owns all three sockets:
//
//   loop: answer snapshot requests; drain PULL without blocking (at most
//         max_drain_batches / max_drain_ms, honoring the limiter and the
//         flood policy);
//         one SAC update if the limiter allows; publish every publish_every
//         updates (version + 1); checkpoint every checkpoint_every; metrics
//         every metrics_every_s; when there is nothing to do, poll the
//         sockets for up to `idle_wait`.
//
// Flood policy (SacConfig.flood_policy): "block" stops reading PULL while the
// limiter refuses inserts, so the senders' queues (bounded by HWM) fill and
// their own OverflowPolicy applies; a batch is admitted whole when there is
// any room (overshoot of at most one batch). "drop" (the default) keeps
// reading and drops (and counts) what the limiter refuses. Measured with one
// real worker outpacing the learner 5x: "block" ran with a policy lag of ~35
// versions (data waited seconds in socket queues, and the worker dropped at
// its socket anyway); "drop" kept the lag at ~0.1 versions.
#pragma once

#include <atomic>
#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <zmq.hpp>

#include "common/status.h"
#include "common/transport.h"
#include "learner/trainer.h"
#include "mtc/v1/cluster.pb.h"
#include "mtc/v1/learner.pb.h"
#include "mtc/v1/policy.pb.h"

namespace mtc::learner {

struct LearnerServiceOptions {
  std::string bind_host = "127.0.0.1";  // sockets bind tcp://HOST:* (ephemeral ports)
  mtc::v1::SacConfig config;            // ignored when resuming (the checkpoint's is used)
  std::optional<mtc::v1::Checkpoint> resume;
  std::string job_id;
  std::string member_id = "learner";
  uint64_t max_updates = 0;    // Run() budget; 0 = unlimited
  double max_wall_s = 0;       // Run() budget; 0 = unlimited
  std::string checkpoint_dir;  // empty: no checkpoints
  int checkpoints_kept = 3;
  std::string policy_out;  // final policy file written by Finish(); empty: none
  // Every `snapshot_every` updates the current actor is also written as a
  // policy file `snapshot_dir/policy-<updates>.pb` (for periodic evaluation
  // by the server); 0 or an empty dir: none.
  uint64_t snapshot_every = 0;
  std::string snapshot_dir;
  double metrics_every_s = 10;
  // Per loop iteration, PULL is drained until it is empty, or this many
  // messages were read, or this much time was spent: one thread shares the
  // core between ingest and training, and the time slice keeps a flood from
  // starving the updates.
  int max_drain_batches = 256;
  double max_drain_ms = 2.0;
  bool publish_initial = true;            // publish the initial actor (version 1) in Bind()
  // Recorded in every PolicyWeights published or written (what the policy
  // was trained under: TrainSpec.env's rules, observation, learning reward).
  std::string rules, observation, learning_reward;
  std::string safety;  // the safety layer ("off" | "shield")
  std::set<std::string> allowed_workers;  // empty: any non-empty worker id
  // High-water mark (messages) of the three sockets. Kept small: under the
  // "block" flood policy, what waits in PULL's queue ages, and a 1000-message
  // queue of 512-transition batches held ~10 s of stale data (policy lag).
  int hwm = 64;
  // CURVE for the three sockets (common/security.h): with keys set they are
  // CURVE servers checking the ZAP domain (kMembersDomain by default; the
  // context needs a ZapHandler); without keys a bind_host beyond loopback
  // needs security.allow_plain_remote.
  transport::SocketSecurity security;
  // Leases (server jobs): when enforced, only batches whose (worker_id,
  // assignment_id) is in the current lease set are inserted; the others are
  // refused and counted in stale_batches (a worker declared dead that wakes
  // up, or an assignment the server already replaced).
  bool leases_enforced = false;
  std::set<std::pair<std::string, std::string>> leases;  // initial set
};

// What one lease (worker, assignment) delivered to this learner.
struct LeaseStats {
  uint64_t batches = 0, transitions = 0;
  uint64_t max_seq = 0;  // highest TransitionBatch.batch_seq received
  uint64_t max_end = 0;  // highest transitions_before + n received
  // Transitions the worker produced before the newest batch received that
  // never arrived (dropped in its queue, at its socket, or in flight).
  uint64_t gap() const { return max_end > transitions ? max_end - transitions : 0; }
};

class LearnerService {
 public:
  // Builds (or restores from options.resume) the trainer; binds nothing yet.
  // InvalidArgument for a bad config or checkpoint.
  static StatusOr<std::unique_ptr<LearnerService>> Create(zmq::context_t& ctx,
                                                          LearnerServiceOptions options);

  // Binds the three sockets and, with publish_initial, publishes the initial
  // weights. Unavailable when a bind fails.
  Status Bind();
  const mtc::v1::LearnerEndpoints& endpoints() const { return endpoints_; }

  // Loops until the budget is reached, *stop becomes true (may be null) or
  // the context shuts down; then Finish(). A periodic checkpoint that cannot
  // be written ends the loop with that error (naming the path): a job that
  // cannot checkpoint cannot be resumed. Blocking; call from the thread that
  // called Bind().
  Status Run(const std::atomic<bool>* stop);
  // One loop iteration; waits up to idle_wait when there was nothing to do.
  // Returns true when it ran an update.
  bool Step(std::chrono::milliseconds idle_wait);
  // Final checkpoint (if checkpoint_dir) and policy file (if policy_out),
  // publishing the final weights as a new version.
  Status Finish();

  // The two message handlers of the loop, callable directly (tests, fuzz
  // targets): a request on the snapshot ROUTER (answered there when bound),
  // and one PULL frame (a TransitionBatch into the replay; the Status says
  // why a frame was refused, and is counted either way).
  void HandleSnapshotRequest(const transport::Request& req);
  Status HandleTransitions(const mtc::v1::Envelope& env);
  // Replaces the lease set (see LearnerServiceOptions::leases_enforced); the
  // loop applies it before its next read. Ended leases are logged with their
  // LeaseStats. Thread-safe (called from the assignment watcher).
  void SetLeases(std::set<std::pair<std::string, std::string>> leases);
  uint64_t stale_batches() const { return stale_batches_; }
  const std::map<std::pair<std::string, std::string>, LeaseStats>& lease_stats() const {
    return lease_stats_;
  }

  // Publishes the current actor as version + 1 (and serves it on snapshots).
  void PublishNow();
  StatusOr<std::string> WriteCheckpoint();
  // Writes the current actor as a policy snapshot (see snapshot_every);
  // failures are logged, training goes on.
  void WriteSnapshot(uint64_t updates);
  mtc::v1::Checkpoint MakeCheckpoint() const;

  // Metrics over the window since the previous call (rates), totals otherwise.
  mtc::v1::LearnerMetrics TakeMetrics();
  // Called with every periodic metrics snapshot (after logging it).
  std::function<void(const mtc::v1::LearnerMetrics&)> on_metrics;

  const Trainer& trainer() const { return *trainer_; }
  Trainer* mutable_trainer() { return trainer_.get(); }
  uint64_t version() const { return version_; }
  bool has_weights() const { return has_weights_; }
  const mtc::v1::PolicyWeights& current_weights() const { return weights_; }
  uint64_t malformed() const;  // PULL frames that were not a TransitionBatch
  uint64_t snapshot_requests() const { return snapshot_requests_; }
  const std::string& last_checkpoint_path() const { return last_checkpoint_; }
  // Newest policy snapshot written (see snapshot_every), empty when none.
  const std::string& last_snapshot_path() const { return last_snapshot_; }
  const UpdateStats& last_stats() const { return last_stats_; }
  // Transitions inserted into the replay and updates run so far; thread-safe
  // (for monitoring from another thread; everything else is not).
  uint64_t inserted_atomic() const { return inserted_atomic_.load(); }
  uint64_t updates_atomic() const { return updates_atomic_.load(); }

 private:
  LearnerService(zmq::context_t& ctx, LearnerServiceOptions options,
                 std::unique_ptr<Trainer> trainer);
  void ServeSnapshots();
  int Drain();
  bool BudgetReached() const;
  void ApplyPendingLeases();
  void LogLease(const std::pair<std::string, std::string>& lease, const char* what) const;

  zmq::context_t& ctx_;
  LearnerServiceOptions options_;
  std::unique_ptr<Trainer> trainer_;
  std::optional<transport::Receiver> pull_;
  std::optional<transport::Publisher> pub_;
  std::optional<transport::RouterServer> router_;
  mtc::v1::LearnerEndpoints endpoints_;
  bool flood_drop_ = false;

  uint64_t version_ = 0;
  bool has_weights_ = false;
  mtc::v1::PolicyWeights weights_;
  uint64_t unpack_failures_ = 0;
  uint64_t snapshot_requests_ = 0;
  std::string last_checkpoint_;
  std::string last_snapshot_;
  UpdateStats last_stats_;
  uint64_t updates_at_start_ = 0;
  std::atomic<uint64_t> inserted_atomic_{0}, updates_atomic_{0};
  Status checkpoint_error_;  // a periodic checkpoint that failed ends Run()
  uint64_t stale_batches_ = 0;
  std::set<std::pair<std::string, std::string>> leases_;
  std::map<std::pair<std::string, std::string>, LeaseStats> lease_stats_;
  std::mutex leases_mu_;
  std::optional<std::set<std::pair<std::string, std::string>>> pending_leases_;  // leases_mu_

  transport::Clock::time_point started_;
  transport::Clock::time_point last_metrics_time_;
  uint64_t last_metrics_updates_ = 0, last_metrics_inserted_ = 0;
  double last_lag_sum_ = 0, last_reward_sum_ = 0;
  uint64_t last_lag_count_ = 0;
};

// {"transitions":"tcp://...","weights_pub":"...","weights_snapshot":"..."}
std::string EndpointsJson(const mtc::v1::LearnerEndpoints& e);

}  // namespace mtc::learner
