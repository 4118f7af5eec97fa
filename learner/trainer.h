// The learner's training state without sockets: SAC + prioritized replay +
// samples-per-insert limiter + one RNG + counters, with validation of
// incoming TransitionBatches and checkpoint save/restore. LearnerService
// (learner_service.h) drives it from its socket loop; tests drive it
// in-process. Not thread-safe: one owning thread.
#pragma once

#include <cstdint>
#include <memory>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "common/status.h"
#include "learner/rate_limiter.h"
#include "learner/replay.h"
#include "learner/sac.h"
#include "mtc/v1/learner.pb.h"
#include "mtc/v1/rollout.pb.h"

namespace mtc::learner {

// Counters since the trainer was created (or, for the totals, restored).
struct TrainerCounters {
  uint64_t inserted_total = 0;  // transitions ever inserted (restored from checkpoints)
  uint64_t sampled_total = 0;   // transitions ever sampled (restored)
  uint64_t rejected = 0;        // transitions refused (bad content, unknown worker)
  uint64_t rejected_batches = 0;
  uint64_t dropped = 0;  // transitions dropped by the flood policy
  double lag_sum = 0;    // sum over accepted transitions of (current version - batch version)
  uint64_t lag_count = 0;
  double reward_sum = 0;
};

class Trainer {
 public:
  // The config is defaulted (WithSacDefaults) and validated: InvalidArgument
  // naming the field when unusable.
  static StatusOr<std::unique_ptr<Trainer>> Create(const mtc::v1::SacConfig& config);
  // Rebuilds a trainer from a checkpoint (config, networks, optimizer moments,
  // temperature, counters, RNG). The replay starts empty. InvalidArgument when
  // the checkpoint does not match its own config.
  static StatusOr<std::unique_ptr<Trainer>> FromCheckpoint(const mtc::v1::Checkpoint& cp);

  // Restricts accepted worker ids (empty set: any non-empty worker id).
  void SetAllowedWorkers(std::set<std::string> ids) { allowed_workers_ = std::move(ids); }

  // Validates `batch` (worker id, dims, array sizes, finiteness, action
  // range) and inserts up to InsertAllowance() of its transitions; the rest
  // are dropped and counted in dropped. A bad batch is rejected as a whole
  // (InvalidArgument naming the field; counted in rejected) and never
  // touches the replay. `current_version` is the learner's published
  // version, for the policy-lag metric. admit_whole: when the limiter has
  // any room, insert the whole batch (the "block" flood policy: the caller
  // stops reading instead of dropping).
  Status Insert(const mtc::v1::TransitionBatch& batch, uint64_t current_version,
                bool admit_whole = false);
  // Transitions the limiter accepts now (0 when flooded).
  uint64_t InsertAllowance() const;
  // True when the replay holds min_replay transitions and the limiter allows a batch.
  bool CanUpdate() const;
  // Samples a batch (PER, beta annealed from per_beta0 to 1 over
  // per_beta_steps updates), runs one SAC update, writes back priorities.
  // Requires CanUpdate() (checked).
  UpdateStats Update();

  // Everything to resume: config, Sac state, counters, RNG (replay excluded).
  // Does not set checksum, policy_version, job_id, last_published.
  mtc::v1::Checkpoint MakeCheckpoint() const;

  const Sac& sac() const { return sac_; }
  Sac* mutable_sac() { return &sac_; }
  const PrioritizedReplay& replay() const { return replay_; }
  const SampleToInsertLimiter& limiter() const { return limiter_; }
  const TrainerCounters& counters() const { return counters_; }
  TrainerCounters* mutable_counters() { return &counters_; }
  const mtc::v1::SacConfig& config() const { return sac_.config(); }
  float beta() const;
  std::mt19937_64* rng() { return &rng_; }

 private:
  explicit Trainer(const mtc::v1::SacConfig& config);
  Status Validate(const mtc::v1::TransitionBatch& b) const;

  Sac sac_;
  PrioritizedReplay replay_;
  SampleToInsertLimiter limiter_;
  std::mt19937_64 rng_;
  TrainerCounters counters_;
  std::set<std::string> allowed_workers_;
  Batch batch_;
  std::vector<uint32_t> indices_;
  Eigen::VectorXf td_abs_;
};

// Writes `cp` atomically with its CRC-32 (over the serialization with
// checksum = 0). Blocking.
Status SaveCheckpoint(const std::string& path, mtc::v1::Checkpoint cp);
// Reads and verifies a checkpoint: NotFound when missing, DataLoss naming the
// path when it does not parse or its checksum does not match (truncated or
// corrupt).
StatusOr<mtc::v1::Checkpoint> LoadCheckpoint(const std::string& path);

// Checkpoint directory layout: ckpt-<updates, 12 digits>.pb, newest kept
// plus `keep - 1` older ones.
std::string CheckpointPath(const std::string& dir, uint64_t updates);
// Saves into `dir` and deletes all but the newest `keep` checkpoints.
StatusOr<std::string> SaveCheckpointInDir(const std::string& dir, const mtc::v1::Checkpoint& cp,
                                          int keep = 3);
// The newest checkpoint in `dir` that verifies; corrupt ones are skipped
// with a warning (so a bad newest file leaves the previous one usable).
// NotFound when none verifies. *path_out (may be null) gets its path.
StatusOr<mtc::v1::Checkpoint> LoadLatestCheckpoint(const std::string& dir,
                                                   std::string* path_out = nullptr);

}  // namespace mtc::learner
