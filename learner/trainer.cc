#include "learner/trainer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <sstream>

#include "common/crc32.h"
#include "common/file_util.h"
#include "common/log.h"

namespace mtc::learner {
namespace {

bool AllFinite(const google::protobuf::RepeatedField<float>& f) {
  // Branch-free reduction: x * 0 is 0 for finite x and NaN otherwise.
  float acc = 0;
  for (float x : f) acc += x * 0.0f;
  return acc == 0.0f;
}

}  // namespace

Trainer::Trainer(const mtc::v1::SacConfig& config)
    : sac_(config),
      replay_(sac_.config().replay_capacity(), static_cast<int>(sac_.config().obs_dim()),
              static_cast<int>(sac_.config().act_dim()), sac_.config().per_alpha(),
              sac_.config().per_eps()),
      limiter_(sac_.config().samples_per_insert(), sac_.config().min_replay(),
               sac_.config().spi_tolerance()),
      rng_(sac_.config().seed() ^ 0x9E3779B97F4A7C15ull) {}

StatusOr<std::unique_ptr<Trainer>> Trainer::Create(const mtc::v1::SacConfig& config) {
  mtc::v1::SacConfig c = WithSacDefaults(config);
  MTC_RETURN_IF_ERROR(ValidateSacConfig(c));
  return std::unique_ptr<Trainer>(new Trainer(c));
}

StatusOr<std::unique_ptr<Trainer>> Trainer::FromCheckpoint(const mtc::v1::Checkpoint& cp) {
  auto t = Create(cp.config());
  if (!t.ok()) return InvalidArgument("checkpoint config: " + t.status().message());
  Trainer& tr = **t;
  MTC_RETURN_IF_ERROR(tr.sac_.LoadState(cp));
  if (!cp.rng_state().empty()) {
    std::istringstream in(cp.rng_state());
    in >> tr.rng_;
    if (in.fail()) return InvalidArgument("Checkpoint.rng_state does not parse");
  }
  tr.counters_.inserted_total = cp.inserted();
  tr.counters_.sampled_total = cp.sampled();
  return t;
}

float Trainer::beta() const {
  const auto& c = config();
  const double frac =
      std::min(1.0, static_cast<double>(sac_.updates()) / static_cast<double>(c.per_beta_steps()));
  return static_cast<float>(c.per_beta0() + (1.0 - c.per_beta0()) * frac);
}

Status Trainer::Validate(const mtc::v1::TransitionBatch& b) const {
  const std::string what = "TransitionBatch from worker \"" + b.worker_id() + "\" (episode " +
                           std::to_string(b.episode_id()) + "): ";
  if (b.worker_id().empty()) return InvalidArgument(what + "unknown worker: empty worker_id");
  if (!allowed_workers_.empty() && allowed_workers_.count(b.worker_id()) == 0) {
    return InvalidArgument(what + "unknown worker");
  }
  const auto& c = config();
  if (b.obs_dim() != c.obs_dim() || b.act_dim() != c.act_dim()) {
    return InvalidArgument(what + "dims obs " + std::to_string(b.obs_dim()) + " act " +
                           std::to_string(b.act_dim()) + ", learner expects obs " +
                           std::to_string(c.obs_dim()) + " act " + std::to_string(c.act_dim()));
  }
  const size_t n = static_cast<size_t>(b.reward_size());
  if (n == 0) return InvalidArgument(what + "no transitions");
  auto check_size = [&](const char* field, size_t got, size_t want) -> Status {
    if (got != want) {
      return InvalidArgument(what + field + " has " + std::to_string(got) + " values, expected " +
                             std::to_string(want) + " for " + std::to_string(n) + " transitions");
    }
    return Status::Ok();
  };
  MTC_RETURN_IF_ERROR(check_size("obs", static_cast<size_t>(b.obs_size()), n * c.obs_dim()));
  MTC_RETURN_IF_ERROR(
      check_size("next_obs", static_cast<size_t>(b.next_obs_size()), n * c.obs_dim()));
  MTC_RETURN_IF_ERROR(check_size("action", static_cast<size_t>(b.action_size()), n * c.act_dim()));
  MTC_RETURN_IF_ERROR(check_size("done", static_cast<size_t>(b.done_size()), n));
  if (b.truncated_size() != 0) {
    MTC_RETURN_IF_ERROR(check_size("truncated", static_cast<size_t>(b.truncated_size()), n));
  }
  if (!AllFinite(b.obs())) return InvalidArgument(what + "obs has NaN/Inf");
  if (!AllFinite(b.next_obs())) return InvalidArgument(what + "next_obs has NaN/Inf");
  if (!AllFinite(b.action())) return InvalidArgument(what + "action has NaN/Inf");
  if (!AllFinite(b.reward())) return InvalidArgument(what + "reward has NaN/Inf");
  const float bound = c.action_scale() * 1.001f;
  for (float a : b.action()) {
    if (std::abs(a) > bound) {
      return InvalidArgument(what + "action " + std::to_string(a) + " outside [-" +
                             std::to_string(c.action_scale()) + ", " +
                             std::to_string(c.action_scale()) + "]");
    }
  }
  return Status::Ok();
}

Status Trainer::Insert(const mtc::v1::TransitionBatch& b, uint64_t current_version,
                       bool admit_whole) {
  Status st = Validate(b);
  if (!st.ok()) {
    counters_.rejected += static_cast<uint64_t>(std::max(1, b.reward_size()));
    ++counters_.rejected_batches;
    return st;
  }
  const uint64_t n = static_cast<uint64_t>(b.reward_size());
  uint64_t take = limiter_.InsertAllowance(n);
  if (admit_whole && take > 0) take = n;
  const int od = static_cast<int>(config().obs_dim()), ad = static_cast<int>(config().act_dim());
  for (uint64_t i = 0; i < take; ++i) {
    // done = terminal (no bootstrap); a time-limit end (truncated) bootstraps.
    replay_.Insert(b.obs().data() + i * od, b.action().data() + i * ad,
                   b.reward(static_cast<int>(i)), b.next_obs().data() + i * od,
                   b.done(static_cast<int>(i)));
    counters_.reward_sum += b.reward(static_cast<int>(i));
  }
  limiter_.Inserted(take);
  counters_.inserted_total += take;
  counters_.dropped += n - take;
  const double lag = current_version >= b.policy_version()
                         ? static_cast<double>(current_version - b.policy_version())
                         : 0.0;
  counters_.lag_sum += lag * static_cast<double>(take);
  counters_.lag_count += take;
  return Status::Ok();
}

uint64_t Trainer::InsertAllowance() const {
  return limiter_.InsertAllowance(std::numeric_limits<uint64_t>::max() / 2);
}

bool Trainer::CanUpdate() const {
  const uint64_t b = config().batch_size();
  return replay_.size() >= config().min_replay() && limiter_.CanSample(b);
}

UpdateStats Trainer::Update() {
  MTC_CHECK(CanUpdate(), "Trainer::Update before CanUpdate()");
  const int b = static_cast<int>(config().batch_size());
  replay_.Sample(b, beta(), &rng_, &batch_, &indices_);
  UpdateStats st = sac_.Update(batch_, &rng_, &td_abs_);
  replay_.UpdatePriorities(indices_, td_abs_);
  limiter_.Sampled(static_cast<uint64_t>(b));
  counters_.sampled_total += static_cast<uint64_t>(b);
  return st;
}

mtc::v1::Checkpoint Trainer::MakeCheckpoint() const {
  mtc::v1::Checkpoint cp;
  *cp.mutable_config() = config();
  sac_.SaveState(&cp);
  cp.set_inserted(counters_.inserted_total);
  cp.set_sampled(counters_.sampled_total);
  std::ostringstream rng_text;
  rng_text << rng_;
  cp.set_rng_state(rng_text.str());
  cp.set_saved_unix_ms(std::chrono::duration_cast<std::chrono::milliseconds>(
                           std::chrono::system_clock::now().time_since_epoch())
                           .count());
  return cp;
}

Status SaveCheckpoint(const std::string& path, mtc::v1::Checkpoint cp) {
  cp.set_checksum(0);
  std::string bytes;
  if (!cp.SerializeToString(&bytes)) return Internal("cannot serialize checkpoint for " + path);
  cp.set_checksum(Crc32(bytes.data(), bytes.size()));
  bytes.clear();
  if (!cp.SerializeToString(&bytes)) return Internal("cannot serialize checkpoint for " + path);
  return WriteFileAtomic(path, bytes);
}

StatusOr<mtc::v1::Checkpoint> LoadCheckpoint(const std::string& path) {
  auto bytes = ReadFile(path);
  if (!bytes.ok()) return bytes.status();
  mtc::v1::Checkpoint cp;
  if (bytes->empty() || !cp.ParseFromString(*bytes)) {
    return DataLoss("checkpoint " + path + " is not a serialized mtc.v1.Checkpoint (" +
                    std::to_string(bytes->size()) + " bytes; truncated or corrupt)");
  }
  const uint32_t stored = cp.checksum();
  cp.set_checksum(0);
  std::string again;
  cp.SerializeToString(&again);
  const uint32_t computed = Crc32(again.data(), again.size());
  if (stored != computed) {
    return DataLoss("checkpoint " + path + " fails its checksum (stored " + std::to_string(stored) +
                    ", computed " + std::to_string(computed) + "; truncated or corrupt)");
  }
  cp.set_checksum(stored);
  return cp;
}

std::string CheckpointPath(const std::string& dir, uint64_t updates) {
  char name[64];
  std::snprintf(name, sizeof(name), "ckpt-%012llu.pb", static_cast<unsigned long long>(updates));
  return (std::filesystem::path(dir) / name).string();
}

namespace {
std::vector<std::string> ListCheckpoints(const std::string& dir) {
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    if (name.size() == 20 && name.rfind("ckpt-", 0) == 0 && name.substr(17) == ".pb") {
      out.push_back(e.path().string());
    }
  }
  std::sort(out.begin(), out.end());  // zero-padded: lexicographic = by update count
  return out;
}
}  // namespace

StatusOr<std::string> SaveCheckpointInDir(const std::string& dir, const mtc::v1::Checkpoint& cp,
                                          int keep) {
  const std::string path = CheckpointPath(dir, cp.updates());
  MTC_RETURN_IF_ERROR(SaveCheckpoint(path, cp));
  auto all = ListCheckpoints(dir);
  for (size_t i = 0; i + static_cast<size_t>(std::max(keep, 1)) < all.size(); ++i) {
    std::error_code ec;
    std::filesystem::remove(all[i], ec);
  }
  return path;
}

StatusOr<mtc::v1::Checkpoint> LoadLatestCheckpoint(const std::string& dir, std::string* path_out) {
  auto all = ListCheckpoints(dir);
  for (auto it = all.rbegin(); it != all.rend(); ++it) {
    auto cp = LoadCheckpoint(*it);
    if (cp.ok()) {
      if (path_out != nullptr) *path_out = *it;
      return cp;
    }
    spdlog::warn("skipping checkpoint: {}", cp.status().ToString());
  }
  return NotFound("no valid checkpoint in " + dir);
}

}  // namespace mtc::learner
