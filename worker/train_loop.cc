#include "worker/train_loop.h"

#include <spdlog/spdlog.h>

#include <chrono>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <random>
#include <thread>

#include "common/transport.h"
#include "mtc/v1/policy.pb.h"
#include "nn/policy.h"
#include "worker/actions.h"

namespace mtc::worker {
namespace {
using Clock = std::chrono::steady_clock;
using Millis = std::chrono::milliseconds;
}  // namespace

StatusOr<std::shared_ptr<const nn::Policy>> AcceptPolicyWeights(const mtc::v1::PolicyWeights& w,
                                                                int obs_dim) {
  if (static_cast<int>(w.obs_dim()) != obs_dim || w.act_dim() != 1) {
    return InvalidArgument("obs_dim/act_dim " + std::to_string(w.obs_dim()) + "/" +
                           std::to_string(w.act_dim()) + ", want " + std::to_string(obs_dim) +
                           "/1");
  }
  auto p = nn::Policy::FromWeights(w);
  if (!p.ok()) return p.status();
  return std::make_shared<const nn::Policy>(std::move(*p));
}

// Owns the sockets and runs on its own thread; talks to the simulation thread
// through `mu` (queue, newest policy, counters) and `new_policy`.
struct TrainLoop::Link {
  explicit Link(const TrainConfig& c) : cfg(c) {}

  const TrainConfig& cfg;
  zmq::context_t ctx{1};
  std::thread thread;
  std::atomic<bool> quit{false};
  std::atomic<bool> new_policy{false};
  mutable std::mutex mu;
  std::deque<mtc::v1::TransitionBatch> queue;
  std::shared_ptr<const nn::Policy> latest;
  TrainStats stats;
  uint64_t held_version = 0;  // link thread only
  bool have_weights = false;  // link thread only

  void Offer(const mtc::v1::PolicyWeights& w) {
    if (have_weights && w.version() == held_version) return;  // duplicate (snapshot + PUB)
    if (have_weights && w.version() < held_version) {
      std::lock_guard<std::mutex> l(mu);
      ++stats.weights_rejected_stale;
      return;
    }
    std::string why;
    std::shared_ptr<const nn::Policy> policy;
    auto accepted = AcceptPolicyWeights(w, ObservationDim(cfg.env.observation_kind));
    if (accepted.ok()) {
      policy = std::move(accepted).value();
    } else {
      why = accepted.status().message();
    }
    std::lock_guard<std::mutex> l(mu);
    if (!policy) {
      ++stats.weights_rejected_invalid;
      spdlog::warn("worker {}: rejected PolicyWeights v{}: {}", cfg.worker_id, w.version(), why);
      return;
    }
    latest = std::move(policy);
    held_version = w.version();
    have_weights = true;
    new_policy = true;
  }

  // Sends the queued batches in order. A batch the socket does not take
  // within the send timeout (the learner is not reading: its limiter holds
  // inserts back, or it is away) stays at the head of the queue: the
  // simulation thread then waits for room (Pace), so the learner paces the
  // worker at the source instead of the worker producing batches to drop.
  void SendQueued(transport::Pusher* push) {
    for (;;) {
      mtc::v1::TransitionBatch b;
      {
        std::lock_guard<std::mutex> l(mu);
        if (queue.empty()) return;
        b = queue.front();
      }
      const bool ok = push->Send(b, cfg.worker_id);
      std::lock_guard<std::mutex> l(mu);
      if (!ok) {
        ++stats.send_stalls;
        return;
      }
      queue.pop_front();
      ++stats.batches_sent;
    }
  }

  void Main() {
    const auto& sec = cfg.learner_security;
    transport::Receiver sub(ctx, transport::Receiver::Kind::kSubscribe, cfg.weights_pub_endpoint,
                            false, "weights-sub", transport::kDefaultHwm, sec);
    transport::Pusher push(ctx, cfg.transitions_endpoint, false, transport::OverflowPolicy::kBlock,
                           cfg.push_hwm, Millis(cfg.send_timeout_ms), sec);
    transport::RequestClient snapshot(ctx, cfg.weights_snapshot_endpoint, cfg.worker_id, sec);
    if (!sub.status().ok()) spdlog::error("weights PUB: {}", sub.status().ToString());
    if (!push.status().ok()) spdlog::error("transitions PUSH: {}", push.status().ToString());
    auto last_weights = Clock::now();
    auto next_snapshot = Clock::now();
    Millis backoff(100);
    while (!quit) {
      SendQueued(&push);
      const auto now = Clock::now();
      const bool stale = now - last_weights > Millis(cfg.resync_after_ms);
      if (now >= next_snapshot && (!have_weights || stale)) {
        mtc::v1::WeightsRequest req;
        req.set_have_version(held_version);
        mtc::v1::PolicyWeights w;
        const Status st = snapshot.Call(req, &w, Millis(cfg.snapshot_timeout_ms));
        {
          std::lock_guard<std::mutex> l(mu);
          ++stats.snapshot_requests;
          if (!st.ok()) ++stats.snapshot_failures;
        }
        if (st.ok()) {
          Offer(w);
          last_weights = Clock::now();
          backoff = Millis(100);
          next_snapshot = last_weights + Millis(cfg.resync_after_ms);
        } else {
          spdlog::debug("worker {}: weights snapshot: {}", cfg.worker_id, st.ToString());
          next_snapshot = Clock::now() + backoff;
          backoff = std::min(backoff * 2, Millis(cfg.backoff_max_ms));
        }
      }
      for (auto env = sub.Receive(Millis(5)); env; env = sub.Receive(Millis(0))) {
        mtc::v1::PolicyWeights w;
        if (transport::Unpack(*env, &w).ok()) {
          Offer(w);
          last_weights = Clock::now();
        } else {
          std::lock_guard<std::mutex> l(mu);
          ++stats.weights_rejected_invalid;
        }
      }
    }
    SendQueued(&push);
    {
      // What the learner did not take by now is lost with the sockets.
      std::lock_guard<std::mutex> l(mu);
      stats.batches_dropped_queue += queue.size();
      queue.clear();
    }
    // The sockets close with ZMQ_LINGER 0 (transport defaults), which would
    // discard what is still in the PUSH queue: give ZeroMQ a bounded grace to
    // hand the last batches to a connected learner.
    std::this_thread::sleep_for(Millis(cfg.shutdown_grace_ms));
  }

  // The first weights, before the first episode: taken (and counted as
  // applied) once they arrive; null when out_of_time() comes first.
  template <typename OutOfTime>
  std::shared_ptr<const nn::Policy> WaitFirstPolicy(const OutOfTime& out_of_time) {
    while (!new_policy) {
      if (out_of_time()) return nullptr;
      std::this_thread::sleep_for(Millis(10));
    }
    std::lock_guard<std::mutex> l(mu);
    std::shared_ptr<const nn::Policy> first = latest;
    new_policy = false;
    ++stats.weights_applied;
    stats.policy_version = first->version();
    return first;
  }
};

namespace {

Status ValidateTrainConfig(const TrainConfig& c) {
  if (c.scenarios.empty()) return InvalidArgument("train: no scenarios");
  if (c.penetrations.empty()) return InvalidArgument("train: no penetration rates");
  for (double p : c.penetrations) {
    if (p < 0 || p > 1)
      return InvalidArgument("train: penetration " + std::to_string(p) + " not in [0, 1]");
  }
  if (c.episode_steps <= 0) return InvalidArgument("train: episode_steps must be positive");
  return Status::Ok();
}

}  // namespace

// The simulation thread's episodes: the Env, the acting policy, and the
// batches it stamps and queues for the link thread, paced by the learner.
class TrainLoop::Episodes {
 public:
  Episodes(Simulator* sim, const TrainConfig& cfg, Link& link,
           std::shared_ptr<const nn::Policy> first, std::function<bool()> out_of_time)
      : cfg_(cfg),
        link_(link),
        out_of_time_(std::move(out_of_time)),
        actions_(std::move(first), /*deterministic=*/false, cfg.seed ^ 0x5eedull),
        rng_(cfg.seed),
        env_(sim, cfg.env) {}

  // Plays episode `episode_id` on a sampled scenario (its id in *sid) and
  // counts it in the link's stats; not OK when it failed.
  Status Play(uint64_t episode_id, std::string* sid) {
    const ScenarioInfo& scenario =
        cfg_.scenarios[std::uniform_int_distribution<size_t>(0, cfg_.scenarios.size() - 1)(rng_)];
    EpisodeSpec spec;
    spec.penetration = cfg_.penetrations[std::uniform_int_distribution<size_t>(
        0, cfg_.penetrations.size() - 1)(rng_)];
    spec.seed = cfg_.seed * 1000003ull + episode_id;
    spec.max_steps = cfg_.episode_steps;
    spec.rules = TrafficRules::kNoRightOfWay;
    *sid = scenario.scenario.id();
    Status st = env_.Reset(scenario, spec);
    mtc::v1::TransitionBatch batch;
    while (st.ok() && !env_.episode_over() && !out_of_time_()) {
      if (link_.new_policy.exchange(false)) {
        Enqueue(&batch, episode_id, *sid);  // actions of the old version
        std::lock_guard<std::mutex> l(link_.mu);
        actions_.SetPolicy(link_.latest);
        ++link_.stats.weights_applied;
        link_.stats.policy_version = actions_.version();
      }
      if (env_.rv_count() > 0) {
        actions_.Act(env_.observations(), &act_);
      } else {
        act_.resize(1, 0);
      }
      if (batch.reward_size() == 0) batch.set_sim_step(static_cast<uint64_t>(env_.steps()));
      st = env_.Step(act_, &batch);
      if (batch.reward_size() >= cfg_.batch_transitions) Enqueue(&batch, episode_id, *sid);
    }
    Enqueue(&batch, episode_id, *sid);
    Count(st, spec);
    return st;
  }

  int consecutive_failures() const { return consecutive_failures_; }
  void Close() { env_.Close(); }

 private:
  void Count(const Status& st, const EpisodeSpec& spec) {
    mtc::v1::EpisodeMetrics metrics;
    if (st.ok()) {
      metrics = env_.Metrics();
      metrics.set_method("train");
      metrics.set_penetration(spec.penetration);
      metrics.set_seed(spec.seed);
    }
    std::lock_guard<std::mutex> l(link_.mu);
    link_.stats.env_steps += env_.steps();
    if (st.ok()) {
      link_.stats.last_episode = std::move(metrics);
      consecutive_failures_ = 0;
      ++link_.stats.episodes;
      link_.stats.last_episode_return = env_.sums().return_sum;
      link_.stats.collisions += static_cast<uint32_t>(env_.sums().collisions);
      link_.stats.last_episode_collisions = static_cast<uint32_t>(env_.sums().collisions);
    } else {
      ++link_.stats.failed_episodes;
      link_.stats.last_error = st.message();
      ++consecutive_failures_;
    }
  }

  void Enqueue(mtc::v1::TransitionBatch* batch, uint64_t episode_id, const std::string& sid) {
    if (batch->reward_size() == 0) return;
    batch->set_worker_id(cfg_.worker_id);
    batch->set_episode_id(episode_id);
    batch->set_policy_version(actions_.version());
    batch->set_scenario_id(sid);
    batch->set_assignment_id(cfg_.assignment_id);
    batch->set_batch_seq(++batch_seq_);
    batch->set_transitions_before(transitions_before_);
    transitions_before_ += static_cast<uint64_t>(batch->reward_size());
    Pace(batch);
    batch->Clear();
  }

  // Pacing at the source: wait for room in the send queue (the link thread
  // empties it as fast as the learner reads). A learner that takes nothing
  // for pace_max_wait_ms is away: the oldest batch is dropped and counted,
  // and the worker goes on with its last policy. A stop or the wall budget
  // ends the wait too (this batch dropped and counted).
  void Pace(mtc::v1::TransitionBatch* batch) {
    auto waited_from = Clock::now();
    bool waited = false;
    for (;;) {
      {
        std::lock_guard<std::mutex> l(link_.mu);
        if (static_cast<int>(link_.queue.size()) < cfg_.send_queue_batches) {
          link_.stats.transitions += batch->reward_size();
          ++link_.stats.batches_queued;
          link_.queue.push_back(std::move(*batch));
          if (waited) {
            link_.stats.paced_s +=
                std::chrono::duration<double>(Clock::now() - waited_from).count();
          }
          break;
        }
        if (out_of_time_()) {
          ++link_.stats.batches_queued;  // offered, and dropped at once
          ++link_.stats.batches_dropped_queue;
          break;
        }
        // Away: nothing was sent since the last wait timed out (then no
        // waiting at all), or nothing is taken for pace_max_wait_ms.
        const bool still_away = learner_away_ && link_.stats.batches_sent == sent_when_away_;
        if (still_away || Clock::now() - waited_from > Millis(cfg_.pace_max_wait_ms)) {
          link_.queue.pop_front();
          ++link_.stats.batches_dropped_queue;
          learner_away_ = true;
          sent_when_away_ = link_.stats.batches_sent;
          continue;
        }
        learner_away_ = false;
      }
      waited = true;
      std::this_thread::sleep_for(Millis(2));
    }
  }

  const TrainConfig& cfg_;
  Link& link_;
  std::function<bool()> out_of_time_;
  PolicyActions actions_;
  std::mt19937_64 rng_;
  Env env_;
  Eigen::MatrixXf act_;
  uint64_t batch_seq_ = 0, transitions_before_ = 0;
  bool learner_away_ = false;    // a pacing wait timed out ...
  uint64_t sent_when_away_ = 0;  // ... and this many batches had been sent then
  int consecutive_failures_ = 0;
};

TrainLoop::TrainLoop(Simulator* sim, TrainConfig config)
    : sim_(sim), config_(std::move(config)), link_(std::make_unique<Link>(config_)) {}

TrainLoop::~TrainLoop() {
  link_->quit = true;
  if (link_->thread.joinable()) link_->thread.join();
}

TrainStats TrainLoop::stats() const {
  std::lock_guard<std::mutex> l(link_->mu);
  return link_->stats;
}

Status TrainLoop::Run(const std::atomic<bool>* stop) {
  MTC_RETURN_IF_ERROR(ValidateTrainConfig(config_));
  MTC_CHECK(!started_, "TrainLoop::Run called twice");
  started_ = true;
  link_->thread = std::thread([this] { link_->Main(); });
  Link& link = *link_;
  const auto t0 = Clock::now();
  auto out_of_time = [&] {
    if (stop != nullptr && stop->load()) return true;
    return config_.max_wall_s >= 0 &&
           std::chrono::duration<double>(Clock::now() - t0).count() >= config_.max_wall_s;
  };
  auto finish = [&](Status st) {
    link.quit = true;
    link.thread.join();
    return st;
  };

  std::shared_ptr<const nn::Policy> first = link.WaitFirstPolicy(out_of_time);
  if (!first) {
    return finish(Unavailable("train: no weights from " + config_.weights_snapshot_endpoint));
  }
  Episodes episodes(sim_, config_, link, std::move(first), out_of_time);

  // A scenario set whose episodes all fail (bad files, SUMO refusing to
  // start) must not spin: after this many failures in a row the loop ends
  // with the last error, which the caller reports.
  constexpr int kMaxConsecutiveFailures = 5;
  for (uint64_t episode_id = 1; !out_of_time(); ++episode_id) {
    if (config_.max_episodes >= 0 && static_cast<int64_t>(episode_id) > config_.max_episodes) break;
    std::string sid;
    const Status st = episodes.Play(episode_id, &sid);
    if (!st.ok()) {
      spdlog::warn("worker {}: episode {} on {} failed: {}", config_.worker_id, episode_id, sid,
                   st.message());
      // Not under link.mu: finish() joins the link thread, which takes it.
      if (const int failures = episodes.consecutive_failures();
          failures >= kMaxConsecutiveFailures) {
        episodes.Close();
        return finish(Status(st.code(), std::to_string(failures) +
                                            " episodes failed in a row; last on " + sid + ": " +
                                            st.message()));
      }
    }
  }
  episodes.Close();
  return finish(Status::Ok());
}

}  // namespace mtc::worker
