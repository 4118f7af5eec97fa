#include "worker/env.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <utility>

namespace mtc::worker {
namespace {
constexpr const char* kHvType = "mtc_hv";
constexpr const char* kRvType = "mtc_rv";
constexpr int kDefaultSpeedMode = 31;  // SUMO's default: all checks on

// Adds the time since the last call to *slot. Wall time from the vDSO clock
// (tens of ns a read): a thread CPU clock is a system call (about 1.2 us a
// read on the PVM guests this runs on, ~10 reads a step) and distorted the
// figures it was meant to explain. Does nothing when disabled (no clock reads).
class PhaseTimer {
 public:
  explicit PhaseTimer(bool enabled) : enabled_(enabled) { last_ = Now(); }
  void Lap(double* slot) {
    if (!enabled_) return;
    const double now = Now();
    *slot += now - last_;
    last_ = now;
  }

 private:
  double Now() const {
    if (!enabled_) return 0;
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch())
        .count();
  }
  bool enabled_;
  double last_ = 0;
};
}  // namespace

Env::Env(Simulator* sim, EnvConfig config)
    : sim_(sim), config_(std::move(config)), builder_(config_.observation) {}

Env::~Env() { Close(); }

void Env::Close() {
  if (sim_->loaded()) sim_->Close();
  running_ = false;
}

bool Env::InZone(double x, double y) const {
  const double dx = x - scenario_.zone_x, dy = y - scenario_.zone_y;
  return dx * dx + dy * dy <= scenario_.zone_radius_m * scenario_.zone_radius_m;
}

Status Env::Reset(const ScenarioInfo& scenario, const EpisodeSpec& spec) {
  Close();
  scenario_ = scenario;
  spec_ = spec;
  ObservationConfig oc = config_.observation;
  if (oc.max_speed <= 0)
    oc.max_speed = scenario.max_lane_speed > 0 ? scenario.max_lane_speed : 13.89;
  builder_ = ObservationBuilder(oc);
  // Distinct stream from SUMO's own use of the seed.
  rv_rng_.seed(spec.seed * 0x9E3779B97F4A7C15ull + 0x6D7463ull);
  records_.clear();
  states_.clear();
  rv_index_.clear();
  rv_records_.clear();
  rv_ids_.clear();
  obs_.resize(oc.dim(), 0);
  sums_ = MetricSums();
  profile_ = StepProfile();
  last_reward_ = RewardTerms();

  SimLaunch launch;
  launch.net_path = scenario.net_path;
  launch.route_path = scenario.route_path;
  launch.seed = spec.seed % 2147483647ull;  // SUMO's --seed is a 32-bit int
  launch.step_length_s = config_.step_length_s;
  launch.collision_action = config_.collision_action;
  launch.collision_stoptime_s = config_.collision_stoptime_s;
  launch.time_to_teleport_s = config_.time_to_teleport_s;
  launch.car_follow_model = config_.car_follow_model;
  launch.extra_args = config_.extra_sumo_args;
  MTC_RETURN_IF_ERROR(sim_->Start(launch));
  Status st = sim_->DefineVehicleType(kHvType);
  if (st.ok()) st = sim_->DefineVehicleType(kRvType);
  if (st.ok() && spec.rules == TrafficRules::kNoRightOfWay) st = sim_->HoldLightsGreen();
  if (!st.ok()) {
    sim_->Close();
    return st;
  }
  running_ = true;
  return Status::Ok();
}

Status Env::Step(const Eigen::MatrixXf& actions, mtc::v1::TransitionBatch* out) {
  MTC_CHECK(running_, "Env::Step without a running episode");
  MTC_CHECK(actions.rows() == 1 && actions.cols() == rv_count(), "actions must be 1 x rv_count()");
  const double dt = config_.step_length_s;
  PhaseTimer timer(config_.profile);

  // 1. Speed commands for the current RVs.
  for (int j = 0; j < rv_count(); ++j) {
    float a = actions(0, j);
    if (!std::isfinite(a)) a = 0.0f;
    const double acc =
        std::clamp(static_cast<double>(a), -config_.action_limit, config_.action_limit);
    const VehicleState& v = states_[rv_index_[j]];
    double target = v.speed + acc * dt;
    if (target <= 0.0) {
      target = 0.0;  // the clamp's result whatever the allowed speed
    } else {
      StatusOr<double> allowed = sim_->AllowedSpeed(v.id);
      if (!allowed.ok()) return allowed.status();
      target = std::min(target, *allowed);
    }
    // SUMO holds a speed command until it is changed: send only changes.
    Record& r = *rv_records_[j];
    if (target != r.last_command) {
      MTC_RETURN_IF_ERROR(sim_->SetSpeed(v.id, target));
      r.last_command = target;
    }
  }

  timer.Lap(&profile_.commands_s);
  // 2. Advance.
  MTC_RETURN_IF_ERROR(sim_->Step(&events_));
  ++sums_.steps;
  timer.Lap(&profile_.sim_step_s);

  // 3. New vehicles: RV with probability P_rv.
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  for (const std::string& id : events_.departed) {
    Record& r = records_[id];
    r = Record();
    r.is_rv = uniform(rv_rng_) < spec_.penetration;
    ++sums_.departed;
    MTC_RETURN_IF_ERROR(sim_->SetVehicleType(id, r.is_rv ? kRvType : kHvType));
    int mode = kDefaultSpeedMode;
    if (spec_.rules == TrafficRules::kNoRightOfWay) {
      mode = r.is_rv ? config_.rv_speed_mode : config_.hv_speed_mode;
    }
    if (mode != kDefaultSpeedMode) MTC_RETURN_IF_ERROR(sim_->SetSpeedMode(id, mode));
  }
  timer.Lap(&profile_.commands_s);

  // 4. Collisions.
  int collided_now = 0;
  for (const CollisionEvent& c : events_.collisions) {
    bool fresh = false;
    for (const std::string* id : {&c.collider, &c.victim}) {
      auto it = records_.find(*id);
      if (it == records_.end() || it->second.collided) continue;
      it->second.collided = true;
      fresh = true;
      ++collided_now;
    }
    if (fresh) ++sums_.collisions;
  }
  sums_.collided_vehicles += collided_now;
  sums_.teleports += events_.teleports_started;

  // 5. Arrivals (and zone exits of arriving vehicles).
  int passed = 0, arrived_now = 0;
  std::vector<std::string> gone_rvs;
  for (const std::string& id : events_.arrived) {
    auto it = records_.find(id);
    if (it == records_.end()) continue;
    const Record& r = it->second;
    if (!r.collided) {
      ++arrived_now;
      sums_.trip_wait_sum += r.trip_wait_s;
      if (r.in_zone) ++passed;
    }
    records_.erase(it);
  }
  sums_.arrived += arrived_now;

  timer.Lap(&profile_.bookkeeping_s);
  // 6. State of the network.
  MTC_RETURN_IF_ERROR(sim_->GetVehicles(&states_));
  timer.Lap(&profile_.fetch_s);
  kin_.resize(states_.size());
  rv_index_.clear();
  rv_records_.clear();
  double wait_sum = 0;
  for (size_t i = 0; i < states_.size(); ++i) {
    const VehicleState& v = states_[i];
    kin_[i] = {v.x, v.y, v.angle_deg, v.speed};
    wait_sum += v.waiting_s;
    Record& r = records_[v.id];  // a vehicle without record (never seen departing) is an HV
    if (v.waiting_s > 0) r.trip_wait_s += dt;
    const bool in = InZone(v.x, v.y);
    if (r.in_zone && !in && !r.collided) ++passed;
    r.in_zone = in;
    if (r.is_rv) {
      rv_index_.push_back(static_cast<int>(i));
      rv_records_.push_back(
          &r);  // stable: records_ is not erased from until the next Step's arrivals
    }
  }
  const double mean_wait = states_.empty() ? 0.0 : wait_sum / states_.size();
  if (!states_.empty() || arrived_now > 0) {
    // Vehicles in the network during this step: still there, or arrived.
    ++sums_.counted_steps;
    sums_.wait_mean_sum += mean_wait;
    sums_.throughput_sum += static_cast<double>(arrived_now) / (states_.size() + arrived_now);
  }
  last_reward_ = ComputeReward(config_.reward, passed, collided_now, mean_wait);
  sums_.return_sum += last_reward_.total;
  timer.Lap(&profile_.bookkeeping_s);

  // 7. Next observations.
  Eigen::MatrixXf prev_obs;
  prev_obs.swap(obs_);
  std::vector<std::string> prev_ids;
  prev_ids.swap(rv_ids_);
  rv_ids_.reserve(rv_index_.size());
  for (int i : rv_index_) rv_ids_.push_back(states_[i].id);
  builder_.Build(kin_, rv_index_, &obs_);
  timer.Lap(&profile_.observe_s);

  // 8. Transitions of the previous step's RVs.
  if (out != nullptr && !prev_ids.empty()) {
    const int dim = obs_dim();
    out->set_obs_dim(dim);
    out->set_act_dim(1);
    rv_col_.clear();
    for (int j = 0; j < rv_count(); ++j) rv_col_.emplace(rv_ids_[j], j);
    std::unordered_map<std::string, bool> arrived_set;
    for (const std::string& id : events_.arrived) arrived_set.emplace(id, true);
    const bool time_limit = episode_over();
    const float reward = static_cast<float>(last_reward_.total);
    for (size_t j = 0; j < prev_ids.size(); ++j) {
      const float* o = prev_obs.col(static_cast<Eigen::Index>(j)).data();
      out->mutable_obs()->Add(o, o + dim);
      float a = actions(0, static_cast<Eigen::Index>(j));
      if (!std::isfinite(a)) a = 0.0f;
      out->add_action(std::clamp(a, static_cast<float>(-config_.action_limit),
                                 static_cast<float>(config_.action_limit)));
      out->add_reward(reward);
      auto it = rv_col_.find(prev_ids[j]);
      const float* next = it != rv_col_.end() ? obs_.col(it->second).data() : o;
      out->mutable_next_obs()->Add(next, next + dim);
      const bool left = it == rv_col_.end() && arrived_set.count(prev_ids[j]) > 0;
      out->add_done(left);
      out->add_truncated(!left && (time_limit || it == rv_col_.end()));
    }
  }
  timer.Lap(&profile_.transitions_s);
  return Status::Ok();
}

mtc::v1::EpisodeMetrics Env::Metrics() {
  mtc::v1::EpisodeMetrics m;
  m.set_scenario_id(scenario_.scenario.id());
  m.set_category(scenario_.scenario.stats().category());
  m.set_penetration(spec_.penetration);
  m.set_seed(spec_.seed);
  m.set_steps(static_cast<uint32_t>(sums_.steps));
  if (sums_.counted_steps > 0) {
    m.set_avg_wait_s(sums_.wait_mean_sum / sums_.counted_steps);
    m.set_throughput_rate(sums_.throughput_sum / sums_.counted_steps);
  }
  const double hours = sums_.steps * config_.step_length_s / 3600.0;
  if (hours > 0) m.set_arrivals_per_hour(sums_.arrived / hours);
  if (sums_.arrived > 0) m.set_mean_trip_wait_s(sums_.trip_wait_sum / sums_.arrived);
  m.set_collisions(static_cast<uint32_t>(sums_.collisions));
  if (sums_.departed > 0) m.set_collisions_per_1000(1000.0 * sums_.collisions / sums_.departed);
  m.set_teleports(static_cast<uint32_t>(sums_.teleports));
  if (sim_->loaded()) m.set_not_inserted(static_cast<uint32_t>(sim_->PendingCount()));
  m.set_departed(static_cast<uint32_t>(sums_.departed));
  m.set_arrived(static_cast<uint32_t>(sums_.arrived));
  m.set_collision_stoptime_s(config_.collision_stoptime_s);
  if (sums_.steps > 0) m.set_mean_reward(sums_.return_sum / sums_.steps);
  return m;
}

}  // namespace mtc::worker
