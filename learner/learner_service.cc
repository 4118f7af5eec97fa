#include "learner/learner_service.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "nn/policy.h"

namespace mtc::learner {
namespace {

using Millis = std::chrono::milliseconds;

double SecondsSince(transport::Clock::time_point t) {
  return std::chrono::duration<double>(transport::Clock::now() - t).count();
}

}  // namespace

std::string EndpointsJson(const mtc::v1::LearnerEndpoints& e) {
  // Endpoints are tcp://host:port strings: no characters that need escaping.
  return "{\"transitions\":\"" + e.transitions() + "\",\"weights_pub\":\"" + e.weights_pub() +
         "\",\"weights_snapshot\":\"" + e.weights_snapshot() + "\"}";
}

StatusOr<std::unique_ptr<LearnerService>> LearnerService::Create(zmq::context_t& ctx,
                                                                 LearnerServiceOptions options) {
  std::unique_ptr<Trainer> trainer;
  uint64_t version = 0;
  if (options.resume) {
    auto t = Trainer::FromCheckpoint(*options.resume);
    if (!t.ok()) return t.status();
    trainer = std::move(t).value();
    version = options.resume->policy_version();
    if (options.job_id.empty()) options.job_id = options.resume->job_id();
  } else {
    auto t = Trainer::Create(options.config);
    if (!t.ok()) return t.status();
    trainer = std::move(t).value();
  }
  trainer->SetAllowedWorkers(options.allowed_workers);
  auto svc = std::unique_ptr<LearnerService>(
      new LearnerService(ctx, std::move(options), std::move(trainer)));
  svc->version_ = version;
  svc->leases_ = svc->options_.leases;
  return svc;
}

LearnerService::LearnerService(zmq::context_t& ctx, LearnerServiceOptions options,
                               std::unique_ptr<Trainer> trainer)
    : ctx_(ctx), options_(std::move(options)), trainer_(std::move(trainer)) {
  flood_drop_ = trainer_->config().flood_policy() == "drop";
  updates_at_start_ = trainer_->sac().updates();
  started_ = last_metrics_time_ = transport::Clock::now();
  last_metrics_updates_ = trainer_->sac().updates();
  last_metrics_inserted_ = trainer_->counters().inserted_total;
}

Status LearnerService::Bind() {
  const std::string any = "tcp://" + options_.bind_host + ":*";
  const auto& sec = options_.security;
  pull_.emplace(ctx_, transport::Receiver::Kind::kPull, any, /*bind=*/true, "learner-pull",
                options_.hwm, sec);
  MTC_RETURN_IF_ERROR(pull_->status());
  pub_.emplace(ctx_, any, options_.hwm, sec);
  MTC_RETURN_IF_ERROR(pub_->status());
  router_.emplace(ctx_, any, options_.member_id, options_.hwm, sec);
  MTC_RETURN_IF_ERROR(router_->status());
  endpoints_.set_transitions(pull_->endpoint());
  endpoints_.set_weights_pub(pub_->endpoint());
  endpoints_.set_weights_snapshot(router_->endpoint());
  if (sec.curve()) endpoints_.set_curve_public_key(sec.keys.public_key);
  if (options_.publish_initial) PublishNow();
  started_ = last_metrics_time_ = transport::Clock::now();
  return Status::Ok();
}

void LearnerService::PublishNow() {
  const auto& c = trainer_->config();
  weights_ = nn::ToPolicyWeights(trainer_->sac().actor(), ++version_, c.action_scale(),
                                 static_cast<int>(c.obs_dim()), static_cast<int>(c.act_dim()));
  weights_.set_job_id(options_.job_id);
  weights_.set_updates(trainer_->sac().updates());
  weights_.set_rules(options_.rules);
  weights_.set_observation(options_.observation);
  weights_.set_learning_reward(options_.learning_reward);
  weights_.set_safety(options_.safety.empty() ? "off" : options_.safety);
  has_weights_ = true;
  if (pub_) pub_->Publish(weights_, options_.member_id);
}

void LearnerService::ServeSnapshots() {
  if (!router_) return;
  for (int i = 0; i < 64; ++i) {
    auto req = router_->Receive(Millis(0));
    if (!req) return;
    HandleSnapshotRequest(*req);
  }
}

void LearnerService::HandleSnapshotRequest(const transport::Request& req) {
  ++snapshot_requests_;
  auto reply_error = [&](mtc::v1::ErrorCode code, const std::string& message) {
    if (router_) router_->ReplyError(req, code, message);
  };
  mtc::v1::WeightsRequest wr;
  if (req.envelope.payload_type() != wr.GetTypeName()) {
    return reply_error(mtc::v1::ERROR_CODE_UNKNOWN_TYPE,
                       "the snapshot socket serves mtc.v1.WeightsRequest, not '" +
                           req.envelope.payload_type() + "'");
  }
  Status st = transport::Unpack(req.envelope, &wr);
  if (!st.ok()) return reply_error(mtc::v1::ERROR_CODE_MALFORMED, st.message());
  if (!has_weights_) {
    return reply_error(mtc::v1::ERROR_CODE_NOT_READY,
                       "no policy weights published yet by " + options_.member_id);
  }
  if (router_) router_->Reply(req, weights_);
}

void LearnerService::SetLeases(std::set<std::pair<std::string, std::string>> leases) {
  std::lock_guard<std::mutex> lock(leases_mu_);
  pending_leases_ = std::move(leases);
}

void LearnerService::LogLease(const std::pair<std::string, std::string>& lease,
                              const char* what) const {
  auto it = lease_stats_.find(lease);
  LeaseStats s = it == lease_stats_.end() ? LeaseStats{} : it->second;
  spdlog::info(
      "learner: lease {} {}/{}: received {} transitions in {} batches (last seq {}, produced "
      "up to {}; gap {})",
      what, lease.first, lease.second, s.transitions, s.batches, s.max_seq, s.max_end, s.gap());
}

void LearnerService::ApplyPendingLeases() {
  std::optional<std::set<std::pair<std::string, std::string>>> next;
  {
    std::lock_guard<std::mutex> lock(leases_mu_);
    next.swap(pending_leases_);
  }
  if (!next || *next == leases_) return;
  for (const auto& l : leases_) {
    if (next->count(l) == 0) LogLease(l, "ended");
  }
  for (const auto& l : *next) {
    if (leases_.count(l) == 0) spdlog::info("learner: lease granted {}/{}", l.first, l.second);
  }
  leases_ = std::move(*next);
}

int LearnerService::Drain() {
  if (!pull_) return 0;
  ApplyPendingLeases();
  int read = 0;
  const auto t0 = transport::Clock::now();
  const auto budget = std::chrono::duration_cast<transport::Clock::duration>(
      std::chrono::duration<double, std::milli>(options_.max_drain_ms));
  for (; read < options_.max_drain_batches; ++read) {
    if (read > 0 && transport::Clock::now() - t0 >= budget) break;
    if (!flood_drop_ && trainer_->InsertAllowance() == 0) break;  // block: leave it queued
    auto env = pull_->Receive(Millis(0));
    if (!env) break;
    (void)HandleTransitions(*env);
  }
  return read;
}

Status LearnerService::HandleTransitions(const mtc::v1::Envelope& env) {
  mtc::v1::TransitionBatch batch;
  Status st = transport::Unpack(env, &batch);
  if (!st.ok()) {
    ++unpack_failures_;
    spdlog::warn("learner: PULL frame from '{}' is not a TransitionBatch: {}", env.sender_id(),
                 st.ToString());
    return st;
  }
  const std::pair<std::string, std::string> lease(batch.worker_id(), batch.assignment_id());
  if (options_.leases_enforced && leases_.count(lease) == 0) {
    ++stale_batches_;
    if (stale_batches_ <= 10 || stale_batches_ % 1000 == 0) {
      spdlog::warn(
          "learner: refused TransitionBatch from worker '{}' (assignment '{}', {} transitions): "
          "not a current lease ({} stale batches so far)",
          batch.worker_id(), batch.assignment_id(), batch.reward_size(), stale_batches_);
    }
    return FailedPrecondition("TransitionBatch from worker '" + batch.worker_id() +
                              "' (assignment '" + batch.assignment_id() +
                              "'): not a current lease");
  }
  LeaseStats& ls = lease_stats_[lease];
  ++ls.batches;
  ls.transitions += static_cast<uint64_t>(batch.reward_size());
  ls.max_seq = std::max(ls.max_seq, batch.batch_seq());
  ls.max_end = std::max(ls.max_end,
                        batch.transitions_before() + static_cast<uint64_t>(batch.reward_size()));
  st = trainer_->Insert(batch, version_, /*admit_whole=*/!flood_drop_);
  inserted_atomic_.store(trainer_->counters().inserted_total);
  if (!st.ok()) {
    const auto& c = trainer_->counters();
    if (c.rejected_batches <= 10 || c.rejected_batches % 1000 == 0) {
      spdlog::warn("learner: rejected ({} batches so far): {}", c.rejected_batches, st.message());
    }
  }
  return st;
}

bool LearnerService::Step(Millis idle_wait) {
  ServeSnapshots();
  const int read = Drain();
  bool updated = false;
  if (trainer_->CanUpdate()) {
    last_stats_ = trainer_->Update();
    updated = true;
    updates_atomic_.store(trainer_->sac().updates());
    const auto& c = trainer_->config();
    const uint64_t u = trainer_->sac().updates();
    if (c.publish_every() > 0 && u % c.publish_every() == 0) PublishNow();
    if (!options_.checkpoint_dir.empty() && c.checkpoint_every() > 0 &&
        u % c.checkpoint_every() == 0) {
      auto path = WriteCheckpoint();
      if (!path.ok()) {
        spdlog::error("learner: checkpoint failed: {}", path.status().ToString());
        checkpoint_error_ = path.status();
      }
    }
    if (options_.snapshot_every > 0 && !options_.snapshot_dir.empty() &&
        u % options_.snapshot_every == 0) {
      WriteSnapshot(u);
    }
  } else if (read == 0 && idle_wait.count() > 0) {
    // Nothing to do: sleep until a socket is readable (or the wait ends).
    std::vector<zmq::pollitem_t> items;
    if (pull_ && (flood_drop_ || trainer_->InsertAllowance() > 0)) {
      items.push_back({pull_->socket().handle(), 0, ZMQ_POLLIN, 0});
    }
    if (router_) items.push_back({router_->socket().handle(), 0, ZMQ_POLLIN, 0});
    try {
      if (!items.empty()) zmq::poll(items.data(), items.size(), idle_wait);
    } catch (const zmq::error_t&) {
      // Context shut down: Run() notices through router_->closed() / budget.
    }
  }
  if (options_.metrics_every_s > 0 &&
      SecondsSince(last_metrics_time_) >= options_.metrics_every_s) {
    auto m = TakeMetrics();
    spdlog::info(
        "learner: updates {} ({:.1f}/s) replay {} ingest {:.0f}/s rejected {} malformed {} dropped "
        "{} "
        "critic {:.4g} actor {:.4g} alpha {:.4g} mean_q {:.4g} lag {:.2f} version {}",
        m.updates(), m.updates_per_s(), m.replay_size(), m.ingest_per_s(), m.rejected(),
        m.malformed(), m.dropped(), m.critic_loss(), m.actor_loss(), m.alpha(), m.mean_q(),
        m.mean_policy_lag(), m.policy_version());
    if (on_metrics) on_metrics(m);
  }
  return updated;
}

mtc::v1::LearnerMetrics LearnerService::TakeMetrics() {
  const auto& c = trainer_->counters();
  const double dt = std::max(1e-9, SecondsSince(last_metrics_time_));
  mtc::v1::LearnerMetrics m;
  m.set_updates(trainer_->sac().updates());
  m.set_replay_size(trainer_->replay().size());
  m.set_inserted(c.inserted_total);
  m.set_rejected(c.rejected);
  m.set_dropped(c.dropped);
  m.set_critic_loss(last_stats_.critic_loss);
  m.set_actor_loss(last_stats_.actor_loss);
  m.set_alpha(trainer_->sac().alpha());
  m.set_alpha_loss(last_stats_.alpha_loss);
  m.set_mean_q(last_stats_.mean_q);
  m.set_updates_per_s(static_cast<double>(m.updates() - last_metrics_updates_) / dt);
  m.set_ingest_per_s(static_cast<double>(c.inserted_total - last_metrics_inserted_) / dt);
  const uint64_t lag_n = c.lag_count - last_lag_count_;
  m.set_mean_policy_lag(lag_n > 0 ? (c.lag_sum - last_lag_sum_) / static_cast<double>(lag_n) : 0);
  m.set_mean_reward(lag_n > 0 ? (c.reward_sum - last_reward_sum_) / static_cast<double>(lag_n) : 0);
  m.set_policy_version(version_);
  m.set_malformed(malformed());
  m.set_rejected_batches(c.rejected_batches);
  m.set_stale_batches(stale_batches_);
  last_metrics_time_ = transport::Clock::now();
  last_metrics_updates_ = m.updates();
  last_metrics_inserted_ = c.inserted_total;
  last_lag_sum_ = c.lag_sum;
  last_lag_count_ = c.lag_count;
  last_reward_sum_ = c.reward_sum;
  return m;
}

bool LearnerService::BudgetReached() const {
  if (options_.max_updates > 0 && trainer_->sac().updates() >= options_.max_updates) return true;
  return options_.max_wall_s > 0 && SecondsSince(started_) >= options_.max_wall_s;
}

Status LearnerService::Run(const std::atomic<bool>* stop) {
  if (!pull_) MTC_RETURN_IF_ERROR(Bind());
  while (!BudgetReached() && !(stop != nullptr && stop->load()) && !router_->closed()) {
    Step(Millis(20));
    if (!checkpoint_error_.ok()) return checkpoint_error_;
  }
  for (const auto& l : leases_) LogLease(l, "at finish");
  return Finish();
}

mtc::v1::Checkpoint LearnerService::MakeCheckpoint() const {
  mtc::v1::Checkpoint cp = trainer_->MakeCheckpoint();
  cp.set_policy_version(version_);
  cp.set_job_id(options_.job_id);
  if (has_weights_) *cp.mutable_last_published() = weights_;
  return cp;
}

StatusOr<std::string> LearnerService::WriteCheckpoint() {
  auto path =
      SaveCheckpointInDir(options_.checkpoint_dir, MakeCheckpoint(), options_.checkpoints_kept);
  if (path.ok()) last_checkpoint_ = *path;
  return path;
}

void LearnerService::WriteSnapshot(uint64_t updates) {
  if (!has_weights_ || weights_.updates() != updates) PublishNow();
  std::error_code ec;
  std::filesystem::create_directories(options_.snapshot_dir, ec);
  char name[48];
  std::snprintf(name, sizeof(name), "policy-%010llu.pb", static_cast<unsigned long long>(updates));
  const std::string path = (std::filesystem::path(options_.snapshot_dir) / name).string();
  Status st = nn::SavePolicyFile(path, weights_);
  if (!st.ok()) {
    spdlog::error("learner: policy snapshot failed: {}", st.ToString());
    return;
  }
  last_snapshot_ = path;
}

Status LearnerService::Finish() {
  Status result;
  if (!has_weights_ || weights_.updates() != trainer_->sac().updates()) PublishNow();
  if (!options_.checkpoint_dir.empty()) {
    auto path = WriteCheckpoint();
    if (!path.ok())
      result = path.status();
    else
      spdlog::info("learner: checkpoint {}", *path);
  }
  if (!options_.policy_out.empty()) {
    Status st = nn::SavePolicyFile(options_.policy_out, weights_);
    if (!st.ok())
      result = st;
    else
      spdlog::info("learner: policy version {} -> {}", version_, options_.policy_out);
  }
  return result;
}

uint64_t LearnerService::malformed() const {
  return unpack_failures_ + (pull_ ? pull_->rejected() : 0);
}

}  // namespace mtc::learner
