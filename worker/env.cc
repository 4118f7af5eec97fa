#include "worker/env.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cmath>
#include <utility>
#include <unordered_set>

namespace mtc::worker {
namespace {
constexpr const char* kHvType = "mtc_hv";
constexpr const char* kRvType = "mtc_rv";
constexpr int kDefaultSpeedMode = 31;  // SUMO's default: all checks on
constexpr double kReleased = -2;       // Record.last_command: handed back to SUMO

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

const char* RuleSetName(RuleSet r) { return r == RuleSet::kPaper ? "paper" : "mtc"; }
const char* SafetyName(SafetyMode s) { return s == SafetyMode::kShield ? "shield" : "off"; }
StatusOr<SafetyMode> ParseSafety(const std::string& s, const std::string& what) {
  if (s.empty() || s == "off") return SafetyMode::kOff;
  if (s == "shield") return SafetyMode::kShield;
  return InvalidArgument(what + ": unknown safety layer '" + s + "' (want off|shield)");
}
const char* ObservationName(ObservationKind o) {
  return o == ObservationKind::kConflict ? "conflict" : "paper";
}
const char* LearningRewardName(LearningReward l) {
  return l == LearningReward::kGlobal ? "global" : "local";
}

StatusOr<RuleSet> ParseRuleSet(const std::string& s, const std::string& what) {
  if (s == "mtc") return RuleSet::kMtc;
  if (s == "paper") return RuleSet::kPaper;
  return InvalidArgument(what + ": unknown rule set '" + s + "' (want mtc|paper)");
}
StatusOr<ObservationKind> ParseObservation(const std::string& s, const std::string& what) {
  if (s == "paper") return ObservationKind::kPaper;
  if (s == "conflict") return ObservationKind::kConflict;
  return InvalidArgument(what + ": unknown observation '" + s + "' (want paper|conflict)");
}
StatusOr<LearningReward> ParseLearningReward(const std::string& s, const std::string& what) {
  if (s == "global") return LearningReward::kGlobal;
  if (s == "local") return LearningReward::kLocal;
  return InvalidArgument(what + ": unknown learning reward '" + s + "' (want global|local)");
}

int ObservationDim(ObservationKind o) {
  const int paper = ObservationConfig().dim();
  return o == ObservationKind::kConflict ? paper + ConflictConfig().dim() : paper;
}

void ApplyRuleSet(RuleSet r, EnvConfig* c) {
  c->rules = r;
  const LearningConfig defaults;
  if (r == RuleSet::kPaper) {
    c->speed_mode = 39;
    c->human_speed_noise = true;
    c->learning = defaults;
    c->learning.reward = LearningReward::kGlobal;
    c->learning.collision_penalty = 0;
    c->learning.conflict_cost = 0;
    c->learning.collision_terminal = false;
  } else {
    c->speed_mode = 7;
    c->human_speed_noise = false;
    c->learning = defaults;
  }
}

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
  // Distinct streams from SUMO's own use of the seed.
  rv_rng_.seed(spec.seed * 0x9E3779B97F4A7C15ull + 0x6D7463ull);
  noise_rng_.seed(spec.seed * 0xBF58476D1CE4E5B9ull + 0x6E6F6973ull);
  sample_rng_.seed(spec.seed * 0x94D049BB133111EBull + 0x73756273ull);
  records_.clear();
  states_.clear();
  rv_index_.clear();
  rv_records_.clear();
  rv_ids_.clear();
  danger_.clear();
  obs_.resize(obs_dim(), 0);
  sums_ = MetricSums();
  profile_ = StepProfile();
  last_reward_ = RewardTerms();

  // The junction logic: collision kinds always, the shield when it is on (a
  // net it cannot read is then an error; without the shield the junction
  // collisions are "unplaced").
  shield_.reset();
  auto logic = JunctionLogic::ReadCached(scenario.net_path, JunctionLogicConfig());
  logic_ = logic.ok() ? *logic : nullptr;
  if (config_.safety == SafetyMode::kShield) {
    if (!logic.ok()) {
      return Status(logic.status().code(),
                    "env.safety shield: cannot read the junction logic: " + logic.status().message());
    }
    shield_ = std::make_unique<Shield>(logic_, config_.shield);
  }
  applied_.resize(1, 0);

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
  sim_->SetReadLanes(shield_ != nullptr);
  if (!st.ok()) {
    sim_->Close();
    return st;
  }
  running_ = true;
  return Status::Ok();
}

// Phase 1: speed commands clamp(v + a dt, 0, allowed) for the current RVs.
// The shield's limits for the current RVs, from the state after the last step.
void Env::PlanShield() {
  const double max_speed = scenario_.max_lane_speed > 0 ? scenario_.max_lane_speed : 13.89;
  shield_in_.resize(states_.size());
  for (size_t i = 0; i < states_.size(); ++i) {
    const VehicleState& v = states_[i];
    ShieldVehicle& s = shield_in_[i];
    s.lane = v.lane;
    s.lane_pos = v.lane_pos;
    s.speed = v.speed;
    s.max_speed = max_speed;
    s.waiting_s = v.waiting_s;
    s.acting_rv = false;
    auto it = records_.find(v.id);
    s.route = it == records_.end() || it->second.route.empty() ? nullptr : &it->second.route;
    s.route_hint = it == records_.end() ? nullptr : &it->second.route_hint;
    s.held_steps = it == records_.end() ? nullptr : &it->second.held_steps;
    s.cache = it == records_.end() ? nullptr : &it->second.shield_cache;
  }
  for (int i : rv_index_) shield_in_[i].acting_rv = true;
  shield_->Plan(shield_in_, config_.step_length_s, &shield_out_);
  // MTC_SHIELD_TRACE=STEP: the shield's view of that step on stderr (debugging).
  static const int trace = [] {
    const char* t = std::getenv("MTC_SHIELD_TRACE");
    return t != nullptr ? std::atoi(t) : -1;
  }();
  if (trace == sums_.steps) {
    for (size_t i = 0; i < states_.size(); ++i) {
      const ShieldDecision& d = shield_out_[i];
      std::fprintf(stderr, "%s rv=%d lane=%s pos=%.1f v=%.2f wait=%.0f yield=%d cap=%.2f by=%s\n",
                   states_[i].id.c_str(), shield_in_[i].acting_rv ? 1 : 0, states_[i].lane.c_str(),
                   states_[i].lane_pos, states_[i].speed, states_[i].waiting_s, d.yielding ? 1 : 0,
                   d.cap, d.blocker >= 0 ? states_[d.blocker].id.c_str()
                                         : d.blocker == -2 ? "exit" : "-");
    }
  }
}

Status Env::ApplyActions(const Eigen::MatrixXf& actions) {
  const double dt = config_.step_length_s;
  applied_ = actions;
  released_.assign(rv_count(), 0);
  prev_speed_.resize(rv_count());
  for (int j = 0; j < rv_count(); ++j) prev_speed_[j] = states_[rv_index_[j]].speed;
  if (shield_ != nullptr && rv_count() > 0) {
    PhaseTimer t(config_.profile);
    PlanShield();
    t.Lap(&profile_.shield_s);
  }
  for (int j = 0; j < rv_count(); ++j) {
    float a = actions(0, j);
    if (!std::isfinite(a)) a = 0.0f;
    const double acc =
        std::clamp(static_cast<double>(a), -config_.action_limit, config_.action_limit);
    const VehicleState& v = states_[rv_index_[j]];
    double target = v.speed + acc * dt;
    bool shielded = false;
    if (shield_ != nullptr) {
      const ShieldDecision& d = shield_out_[rv_index_[j]];
      Record& rec = *rv_records_[j];
      released_[j] = d.release ? 1 : 0;
      if (d.release) {
        // SUMO drives it through its lane change (shield.h); the applied
        // action is read from its speed after the step (EmitTransitions).
        if (rec.last_command != kReleased) {
          MTC_RETURN_IF_ERROR(sim_->SetSpeed(v.id, -1));
          rec.last_command = kReleased;
        }
        ++sums_.shield_interventions;
        continue;
      }
      if (target > d.cap) target = std::max(0.0, d.cap), shielded = true;
      if (target < d.floor) target = d.floor, shielded = true;
    }
    if (target <= 0.0) {
      target = 0.0;  // the clamp's result whatever the allowed speed
    } else {
      StatusOr<double> allowed = sim_->AllowedSpeed(v.id);
      if (!allowed.ok()) return allowed.status();
      target = std::min(target, *allowed);
    }
    if (shielded) {
      ++sums_.shield_interventions;
      applied_(0, j) = static_cast<float>(
          std::clamp((target - v.speed) / dt, -config_.action_limit, config_.action_limit));
    }
    // SUMO holds a speed command until it is changed: send only changes.
    Record& r = *rv_records_[j];
    if (target != r.last_command) {
      MTC_RETURN_IF_ERROR(sim_->SetSpeed(v.id, target));
      r.last_command = target;
    }
  }
  return Status::Ok();
}

// Phase 1b (rule set paper): every HV in the network gets v +/- 10 m/s^2 dt,
// the sign 50/50 (upstream's accl_control with max_acc / min_acc).
Status Env::ApplyHumanNoise() {
  if (!config_.human_speed_noise) return Status::Ok();
  const double dt = config_.step_length_s;
  std::bernoulli_distribution up(0.5);
  for (const VehicleState& v : states_) {
    auto it = records_.find(v.id);
    if (it == records_.end() || it->second.is_rv || it->second.collided) continue;
    double target = v.speed + (up(noise_rng_) ? 10.0 : -10.0) * dt;
    if (target > 0.0) {
      StatusOr<double> allowed = sim_->AllowedSpeed(v.id);
      if (!allowed.ok()) return allowed.status();
      target = std::min(target, *allowed);
    } else {
      target = 0.0;
    }
    MTC_RETURN_IF_ERROR(sim_->SetSpeed(v.id, target));
  }
  return Status::Ok();
}

// Phase 3: departed vehicles become RVs with probability P_rv; every vehicle
// without signals gets the rule set's one speed mode (TL keeps SUMO's).
Status Env::AdmitDeparted() {
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  for (const std::string& id : events_.departed) {
    Record& r = records_[id];
    r = Record();
    r.is_rv = uniform(rv_rng_) < spec_.penetration;
    ++sums_.departed;
    MTC_RETURN_IF_ERROR(sim_->SetVehicleType(id, r.is_rv ? kRvType : kHvType));
    const int mode = SpeedModeOf(spec_.rules);
    if (mode != kDefaultSpeedMode) MTC_RETURN_IF_ERROR(sim_->SetSpeedMode(id, mode));
    if (shield_ != nullptr) {
      auto route = sim_->Route(id);
      if (!route.ok()) return route.status();
      r.route = std::move(*route);
    }
  }
  return Status::Ok();
}

int Env::SpeedModeOf(TrafficRules rules) const {
  return rules == TrafficRules::kNoRightOfWay ? config_.speed_mode : kDefaultSpeedMode;
}

// Phase 4: collision events; marks the vehicles newly involved. Returns their count.
int Env::CountCollisions() {
  int collided_now = 0;
  collided_ids_.clear();
  for (const CollisionEvent& c : events_.collisions) {
    bool fresh = false;
    for (const std::string* id : {&c.collider, &c.victim}) {
      auto it = records_.find(*id);
      if (it == records_.end() || it->second.collided) continue;
      it->second.collided = true;
      collided_ids_.insert(*id);
      fresh = true;
      ++collided_now;
    }
    if (fresh) {
      ++sums_.collisions;
      ClassifyCollision(c);
    }
  }
  sums_.collided_vehicles += collided_now;
  sums_.teleports += events_.teleports_started;
  return collided_now;
}

// The kind of a (fresh) collision and who was in it.
void Env::ClassifyCollision(const CollisionEvent& c) {
  std::string lane_c, lane_v;
  double pos = 0;
  if (!sim_->VehicleLane(c.collider, &lane_c, &pos).ok()) lane_c.clear();
  if (!sim_->VehicleLane(c.victim, &lane_v, &pos).ok()) lane_v.clear();
  const CollisionKind kind = mtc::worker::ClassifyCollision(logic_.get(), lane_c, lane_v);
  static const bool trace = std::getenv("MTC_SHIELD_TRACE_COLLISIONS") != nullptr;
  if (trace) {
    // The shield's decisions of the step before, for both (debugging).
    for (const std::string* id : {&c.collider, &c.victim}) {
      std::string before = "-";
      for (size_t i = 0; i < states_.size() && i < shield_out_.size(); ++i) {
        if (states_[i].id != *id) continue;
        const ShieldDecision& d = shield_out_[i];
        char buf[256];
        std::snprintf(buf, sizeof(buf), "lane=%s pos=%.1f v=%.2f rv=%d yield=%d cap=%.2f rel=%d",
                      states_[i].lane.c_str(), states_[i].lane_pos, states_[i].speed,
                      shield_in_.size() > i && shield_in_[i].acting_rv ? 1 : 0, d.yielding ? 1 : 0,
                      d.cap, d.release ? 1 : 0);
        before = buf;
      }
      std::fprintf(stderr, "t=%d collision %s %s: now %s | before %s\n", sums_.steps, id->c_str(),
                   CollisionKindName(kind), id == &c.collider ? lane_c.c_str() : lane_v.c_str(),
                   before.c_str());
    }
  }
  ++sums_.by_kind[static_cast<int>(kind)];
  auto rv = [&](const std::string& id) {
    auto it = records_.find(id);
    return it != records_.end() && it->second.is_rv;
  };
  const bool rc = rv(c.collider), rvv = rv(c.victim);
  if (rc && rvv) {
    ++sums_.rv_rv;
  } else if (rc || rvv) {
    ++sums_.rv_hv;
  } else {
    ++sums_.hv_hv;
  }
  if (rc) ++sums_.rv_collider;
}

// Phase 5: arrivals (collision removals excluded) and zone exits of arriving
// vehicles; records of vehicles that left are dropped.
int Env::CountArrivals(int* passed) {
  int arrived_now = 0;
  arrived_clean_.clear();
  for (const std::string& id : events_.arrived) {
    auto it = records_.find(id);
    if (it == records_.end()) continue;
    const Record& r = it->second;
    if (!r.collided) {
      ++arrived_now;
      arrived_clean_.insert(id);
      sums_.trip_wait_sum += r.trip_wait_s;
      if (r.in_zone) ++*passed;
    } else {
      arrived_wreck_.insert(id);
    }
    records_.erase(it);
  }
  sums_.arrived += arrived_now;
  return arrived_now;
}

// Phase 6: the network's state, the RVs that act next, the metrics of the step.
Status Env::ReadNetwork(int arrived_now, int* passed) {
  const double dt = config_.step_length_s;
  MTC_RETURN_IF_ERROR(sim_->GetVehicles(&states_));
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
    if (r.in_zone && !in && !r.collided) ++*passed;
    r.in_zone = in;
    // Under mtc a wreck acts no more (and emits no transitions) while it stands.
    if (r.is_rv && !(r.collided && config_.learning.collision_terminal)) {
      rv_index_.push_back(static_cast<int>(i));
      rv_records_.push_back(&r);  // stable: records_ is not erased from until the next arrivals
    }
  }
  mean_wait_ = states_.empty() ? 0.0 : wait_sum / states_.size();
  if (!states_.empty() || arrived_now > 0) {
    // Vehicles in the network during this step: still there, or arrived.
    ++sums_.counted_steps;
    sums_.wait_mean_sum += mean_wait_;
    sums_.throughput_sum += static_cast<double>(arrived_now) / (states_.size() + arrived_now);
  }
  return Status::Ok();
}

// Phase 7: the next observations (and, when transitions are wanted, the
// conflict flags of the RVs for the learning signal).
void Env::Observe(bool learning) {
  rv_ids_.clear();
  rv_ids_.reserve(rv_index_.size());
  for (int i : rv_index_) rv_ids_.push_back(states_[i].id);
  builder_.Build(kin_, rv_index_, &obs_);  // resizes to the paper's rows
  const bool conflict_obs = config_.observation_kind == ObservationKind::kConflict;
  const bool need_danger = learning && config_.learning.reward == LearningReward::kLocal &&
                           config_.learning.conflict_cost > 0;
  if (!conflict_obs && !need_danger) {
    danger_.clear();
    return;
  }
  ConflictZone zone;
  zone.x = scenario_.zone_x;
  zone.y = scenario_.zone_y;
  zone.radius_m = scenario_.zone_radius_m > 0 ? scenario_.zone_radius_m : 50.0;
  zone.max_speed = builder_.config().max_speed;
  const ConflictConfig cc;
  if (conflict_obs) {
    const int paper_rows = builder_.config().dim();
    Eigen::MatrixXf full(paper_rows + cc.dim(), obs_.cols());
    full.topRows(paper_rows) = obs_;
    BuildConflictFeatures(kin_, rv_index_, zone, cc, paper_rows, &full, &danger_);
    obs_.swap(full);
  } else {
    BuildConflictFeatures(kin_, rv_index_, zone, cc, 0, nullptr, &danger_);
  }
}

// Phase 8: one transition per RV of the previous step (see the class comment).
void Env::EmitTransitions(const Eigen::MatrixXf& actions, const Eigen::MatrixXf& prev_obs,
                          const std::vector<std::string>& prev_ids,
                          mtc::v1::TransitionBatch* out) {
  const int dim = obs_dim();
  out->set_obs_dim(dim);
  out->set_act_dim(1);
  rv_col_.clear();
  for (int j = 0; j < rv_count(); ++j) rv_col_.emplace(rv_ids_[j], j);
  const bool time_limit = episode_over();
  const LearningConfig& lc = config_.learning;
  const bool local = lc.reward == LearningReward::kLocal;
  const float global = static_cast<float>(last_reward_.total);
  const double fraction = std::clamp(config_.transition_fraction, 0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  for (size_t j = 0; j < prev_ids.size(); ++j) {
    const std::string& id = prev_ids[j];
    auto it = rv_col_.find(id);
    const bool still = it != rv_col_.end();
    const bool collided = collided_ids_.count(id) > 0;
    bool done = false, truncated = false;
    double reward = local ? 0.0 : global;
    if (collided && lc.collision_terminal) {
      done = true;  // its own crash ends its episode, with its own penalty
      reward -= lc.collision_penalty;
    } else if (!still && arrived_clean_.count(id) > 0) {
      done = true;  // left the network
    } else if (!still && !lc.collision_terminal && arrived_wreck_.count(id) > 0) {
      done = true;  // paper: a removed wreck is an arrival
    } else {
      if (collided) reward -= lc.collision_penalty;
      truncated = time_limit || !still;  // time limit, or vanished (teleport)
    }
    if (local) {
      reward -= lc.step_cost;
      if (still) {
        const VehicleState& v = states_[rv_index_[it->second]];
        if (v.speed < 0.1) {
          reward -= lc.halt_cost;
          if (lc.zone_halt_cost > 0 && InZone(v.x, v.y)) reward -= lc.zone_halt_cost;
        }
        if (!danger_.empty() && danger_[it->second] > 0) reward -= lc.conflict_cost;
      }
    }
    if (!done && fraction < 1.0 && uniform(sample_rng_) >= fraction) continue;
    const float* o = prev_obs.col(static_cast<Eigen::Index>(j)).data();
    out->mutable_obs()->Add(o, o + dim);
    float a = actions(0, static_cast<Eigen::Index>(j));
    if (j < released_.size() && released_[j] && still) {
      // Driven by SUMO this step: the acceleration it chose.
      a = static_cast<float>((states_[rv_index_[it->second]].speed - prev_speed_[j]) /
                             config_.step_length_s);
    }
    if (!std::isfinite(a)) a = 0.0f;
    out->add_action(std::clamp(a, static_cast<float>(-config_.action_limit),
                               static_cast<float>(config_.action_limit)));
    out->add_reward(static_cast<float>(reward));
    const float* next = still ? obs_.col(it->second).data() : o;
    out->mutable_next_obs()->Add(next, next + dim);
    out->add_done(done);
    out->add_truncated(truncated);
  }
}

Status Env::Step(const Eigen::MatrixXf& actions, mtc::v1::TransitionBatch* out) {
  MTC_CHECK(running_, "Env::Step without a running episode");
  MTC_CHECK(actions.rows() == 1 && actions.cols() == rv_count(), "actions must be 1 x rv_count()");
  PhaseTimer timer(config_.profile);

  MTC_RETURN_IF_ERROR(ApplyActions(actions));
  MTC_RETURN_IF_ERROR(ApplyHumanNoise());
  timer.Lap(&profile_.commands_s);

  MTC_RETURN_IF_ERROR(sim_->Step(&events_));
  ++sums_.steps;
  timer.Lap(&profile_.sim_step_s);

  MTC_RETURN_IF_ERROR(AdmitDeparted());
  timer.Lap(&profile_.commands_s);

  arrived_wreck_.clear();
  const int collided_now = CountCollisions();
  int passed = 0;
  const int arrived_now = CountArrivals(&passed);
  timer.Lap(&profile_.bookkeeping_s);

  MTC_RETURN_IF_ERROR(ReadNetwork(arrived_now, &passed));
  timer.Lap(&profile_.fetch_s);
  last_reward_ = ComputeReward(config_.reward, passed, collided_now, mean_wait_);
  sums_.return_sum += last_reward_.total;
  timer.Lap(&profile_.bookkeeping_s);

  Eigen::MatrixXf prev_obs;
  prev_obs.swap(obs_);
  std::vector<std::string> prev_ids;
  prev_ids.swap(rv_ids_);
  Observe(/*learning=*/out != nullptr);
  timer.Lap(&profile_.observe_s);

  if (out != nullptr && !prev_ids.empty()) EmitTransitions(applied_, prev_obs, prev_ids, out);
  timer.Lap(&profile_.transitions_s);
  return Status::Ok();
}

mtc::v1::EpisodeMetrics Env::Metrics() {
  mtc::v1::EpisodeMetrics m;
  m.set_scenario_id(scenario_.scenario.id());
  m.set_category(scenario_.scenario.stats().category());
  m.set_demand_veh_h(scenario_.scenario.demand_veh_h());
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
  m.set_rules(RuleSetName(config_.rules));
  m.set_observation(ObservationName(config_.observation_kind));
  m.set_speed_mode(SpeedModeOf(spec_.rules));
  m.set_collisions_same_lane(static_cast<uint32_t>(sums_.by_kind[0]));
  m.set_collisions_junction_foe(static_cast<uint32_t>(sums_.by_kind[1]));
  m.set_collisions_junction_same_movement(static_cast<uint32_t>(sums_.by_kind[2]));
  m.set_collisions_junction_non_foe(static_cast<uint32_t>(sums_.by_kind[3]));
  m.set_collisions_unplaced(static_cast<uint32_t>(sums_.by_kind[4]));
  m.set_collisions_rv_rv(static_cast<uint32_t>(sums_.rv_rv));
  m.set_collisions_rv_hv(static_cast<uint32_t>(sums_.rv_hv));
  m.set_collisions_hv_hv(static_cast<uint32_t>(sums_.hv_hv));
  m.set_collisions_rv_collider(static_cast<uint32_t>(sums_.rv_collider));
  if (sums_.departed > 0)
    m.set_rv_collisions_per_1000(1000.0 * (sums_.rv_rv + sums_.rv_hv) / sums_.departed);
  m.set_safety(SafetyName(config_.safety));
  m.set_shield_interventions(sums_.shield_interventions);
  if (shield_ != nullptr)
    for (const std::string& u : shield_->logic().unguarded()) m.add_shield_unguarded(u);
  return m;
}

}  // namespace mtc::worker
