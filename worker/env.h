// The paper's POMDP over the simulator seam (ARCHITECTURE.md "Environment"
// and "Metrics"). One Env drives one Simulator; one episode at a time.
//
// Per step: the current RVs' speed commands clamp(v + a·dt, 0, allowed) are
// sent, the simulator advances, departed vehicles become RVs with probability
// P_rv (seeded: same seed => same assignment), HVs/RVs get their vType and
// speed mode, collisions/arrivals/zone exits are counted, the global reward is
// computed, the next observations are built, and one transition per RV of the
// previous step is emitted (EnvConfig.learning): done=1 when it left the
// network or (rule set mtc) collided this step, truncated=1 when the episode
// hit its step limit (or the RV vanished into a teleport). Under mtc a
// collided RV acts no more and emits no transitions while it stands.
//
// Not thread-safe. Errors from the simulator end the episode (the caller
// reports it failed and Closes).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <random>
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "common/status.h"
#include "mtc/v1/eval.pb.h"
#include "mtc/v1/rollout.pb.h"
#include "worker/collision_kinds.h"
#include "worker/junction_logic.h"
#include "worker/observation.h"
#include "worker/reward.h"
#include "worker/scenario.h"
#include "worker/shield.h"
#include "worker/simulator.h"

namespace mtc::worker {

// How vehicles treat junctions.
enum class TrafficRules {
  kNoRightOfWay,  // RL, NoTL, full-throttle: lights held all-green, right of way dropped
  kSignals,       // TL: static signal programs, SUMO's default speed mode
};

// The two named rule sets of ARCHITECTURE.md "Environment" (recorded with
// every result and in every policy file). ApplyRuleSet gives each its
// defaults; single knobs may be overridden afterwards (and are recorded).
enum class RuleSet {
  kMtc,    // one speed mode (7) for every vehicle of every method, no noise, per-agent signal
  kPaper,  // the authors' code: speed mode 39 for RVs and HVs, human noise, global reward
};
enum class ObservationKind {
  kPaper,     // the paper's 60 floats
  kConflict,  // the 60 floats + ego and conflict features (worker/observation.h)
};
enum class LearningReward {
  kGlobal,  // the paper's R, shared by every RV
  kLocal,   // per-agent terms, every step <= 0 (leaving is never a loss)
};

// The safety layer of RV actions (worker/shield.h), applied in training and
// in evaluation; recorded with every result and in every policy file.
enum class SafetyMode {
  kOff,
  kShield,
};

const char* RuleSetName(RuleSet r);
const char* SafetyName(SafetyMode s);
StatusOr<SafetyMode> ParseSafety(const std::string& s, const std::string& what);
const char* ObservationName(ObservationKind o);
const char* LearningRewardName(LearningReward l);
// InvalidArgument naming `what` and the accepted values.
StatusOr<RuleSet> ParseRuleSet(const std::string& s, const std::string& what);
StatusOr<ObservationKind> ParseObservation(const std::string& s, const std::string& what);
StatusOr<LearningReward> ParseLearningReward(const std::string& s, const std::string& what);
// Floats of an observation kind (60 or 88).
int ObservationDim(ObservationKind o);

// The learning signal (one transition per RV per step).
struct LearningConfig {
  LearningReward reward = LearningReward::kLocal;
  double step_cost = 0.1;           // every step in the network (local)
  double halt_cost = 0.1;           // every step standing (< 0.1 m/s) (local)
  // Every step standing inside the control zone (the junction box), on top
  // of halt_cost (local): "do not block the box". A vehicle stopped inside a
  // junction without signals holds its foes (speed mode 7 respects vehicles
  // already inside), which at high demand locks the junction.
  double zone_halt_cost = 0.0;
  double collision_penalty = 30.0;  // the RV's own collision (added to either signal)
  // A crossing vehicle reaches the same conflict point within 1.5 s while
  // both are less than 3 s from it (local; needs the conflict features,
  // computed for this when the observation is the paper's).
  double conflict_cost = 0.5;
  // A collided RV: its transition of the collision step is terminal, none
  // follow while it stands (mtc); paper: it goes on acting until SUMO
  // removes it, and that removal is an arrival (done).
  bool collision_terminal = true;
};

struct EnvConfig {
  double step_length_s = 1.0;
  RuleSet rules = RuleSet::kMtc;
  ObservationKind observation_kind = ObservationKind::kPaper;
  ObservationConfig observation;
  RewardConfig reward;  // the paper's global R: always the reported reward
  LearningConfig learning;
  double action_limit = 10.0;  // |a| <= this (m/s^2)
  // Collisions (recorded with every result): collided vehicles stand still
  // for stoptime, then SUMO removes them (--collision.action remove).
  double collision_stoptime_s = 10.0;
  std::string collision_action = "remove";
  double time_to_teleport_s = 300.0;
  // Car-following model of every vehicle (HV and RV types are copies of
  // SUMO's default type, built with --default.carfollowmodel this).
  std::string car_follow_model = "IDM";
  // Speed mode of every vehicle (RV and HV) of every method without signals:
  // 7 = safe speed, acceleration and deceleration bounds, no right of way,
  // but foes already inside the junction are respected; 39 also ignores those.
  int speed_mode = 7;
  // Upstream's human noise: each HV gets v +/- 10 m/s^2 * dt (50/50) each step.
  bool human_speed_noise = false;
  // Fraction of the RVs whose (non-terminal) transition is emitted per step.
  double transition_fraction = 1.0;
  std::vector<std::string> extra_sumo_args;
  // Safety layer: off, or the shield with these settings. With the shield the
  // transitions carry the applied action (what the RV was commanded after
  // the shield), not the policy's.
  SafetyMode safety = SafetyMode::kOff;
  ShieldConfig shield;
  // Fill Env::profile() (8 clock reads per step; for benchmarks).
  bool profile = false;
};

// Sets the defaults of rule set `r` in *c (rules, speed mode, noise, learning
// signal, collision semantics); other fields are left alone.
void ApplyRuleSet(RuleSet r, EnvConfig* c);

struct EpisodeSpec {
  double penetration = 0;  // P_rv
  uint64_t seed = 0;       // SUMO seed and RV assignment seed
  TrafficRules rules = TrafficRules::kNoRightOfWay;
  int max_steps = 1000;
};

// Per-episode metric sums; see Env::Metrics for the definitions.
struct MetricSums {
  int steps = 0;
  int counted_steps = 0;      // steps with at least one vehicle in the network during it
  double wait_mean_sum = 0;   // sum over counted steps of mean current waiting time
  double throughput_sum = 0;  // sum over counted steps of arrived / in-network
  uint64_t departed = 0, arrived = 0, collisions = 0, collided_vehicles = 0, teleports = 0;
  uint64_t by_kind[5] = {0, 0, 0, 0, 0};  // indexed by CollisionKind
  uint64_t rv_rv = 0, rv_hv = 0, hv_hv = 0, rv_collider = 0;
  uint64_t shield_interventions = 0;  // RV-steps whose command the shield changed
  double trip_wait_sum = 0;  // accumulated waiting of arrived (non-collided) trips
  double return_sum = 0;     // sum of the global reward over steps
};

// Wall time spent in each phase of Env::Step, summed over the episode (s);
// zero unless EnvConfig.profile (a steady-clock read per phase: tens of ns).
struct StepProfile {
  double commands_s = 0;     // speed commands, vType/speed mode of new vehicles
  double shield_s = 0;       // the safety layer's plan (a part of commands_s)
  double sim_step_s = 0;     // SUMO's step and its event lists
  double fetch_s = 0;        // vehicle state
  double bookkeeping_s = 0;  // records, metrics, reward
  double observe_s = 0;      // neighbour search and observations
  double transitions_s = 0;  // transition assembly
};

class Env {
 public:
  // `sim` must outlive the Env.
  Env(Simulator* sim, EnvConfig config);
  ~Env();

  // Starts an episode of `scenario` (the simulator is (re)started). Errors
  // from SUMO (bad files, options) are returned; no episode is then running.
  Status Reset(const ScenarioInfo& scenario, const EpisodeSpec& spec);
  // Applies `actions` (act_dim=1 x rv_count(); checked) to the current RVs,
  // advances one step and appends the finished transitions to *out unless
  // null (obs_dim/act_dim are set, ids are left to the caller). Internal with
  // SUMO's message on a simulator error.
  Status Step(const Eigen::MatrixXf& actions, mtc::v1::TransitionBatch* out);
  // Closes the simulation (no-op when none is running).
  void Close();

  bool running() const { return running_; }
  bool episode_over() const { return sums_.steps >= spec_.max_steps; }
  int steps() const { return sums_.steps; }
  // RVs to act now and their observations (obs_dim x rv_count, column j = rv_ids()[j]).
  const std::vector<std::string>& rv_ids() const { return rv_ids_; }
  int rv_count() const { return static_cast<int>(rv_ids_.size()); }
  // Per current RV (as rv_ids()): 1 when a crossing vehicle reaches the same
  // conflict point within 1.5 s and both are under 3 s from it (filled when
  // the conflict features are computed: conflict observation, or a Step that
  // emits transitions under a local signal with conflict_cost > 0; else empty).
  const std::vector<float>& danger() const { return danger_; }
  const Eigen::MatrixXf& observations() const { return obs_; }
  int obs_dim() const { return ObservationDim(config_.observation_kind); }
  const RewardTerms& last_reward() const { return last_reward_; }
  int vehicles_in_network() const { return static_cast<int>(states_.size()); }
  const MetricSums& sums() const { return sums_; }
  const EnvConfig& config() const { return config_; }
  const StepProfile& profile() const { return profile_; }
  // The actions applied at the last Step (the shield's changes included;
  // equal to the given ones without it), 1 x the RVs of that step.
  const Eigen::MatrixXf& applied_actions() const { return applied_; }
  // The net's junction logic (null when it could not be read and the shield
  // is off).
  const JunctionLogic* junction_logic() const { return logic_.get(); }

  // Metrics of the episode so far:
  //  avg_wait_s: mean over steps of the mean current waiting time of the
  //    vehicles in the network after the step (0 when empty; the paper's);
  //    throughput_rate: mean over steps of arrivals this step / vehicles in
  //    the network during it (those still there + those that arrived; the
  //    paper's). Both skip steps when the network was empty throughout.
  //  arrivals_per_hour: arrivals / simulated hours; mean_trip_wait_s: per
  //    arrived trip, seconds spent at speed < 0.1 m/s (counted by the worker:
  //    SUMO's accumulated waiting time forgets after 100 s).
  //  collisions: collision events (a collider/victim pair with at least one
  //    vehicle not collided before); collisions_per_1000: per 1000 departed.
  //  Arrivals exclude vehicles removed after a collision.
  //  not_inserted: vehicles waiting for insertion now (needs a running sim).
  mtc::v1::EpisodeMetrics Metrics();

 private:
  struct Record {
    bool is_rv = false;
    bool in_zone = false;
    bool collided = false;
    double trip_wait_s = 0;
    double last_command = -1;  // last speed command sent (m/s); <0: none yet
    std::vector<std::string> route;  // edges (read at departure with the shield on)
    int route_hint = 0;
    int held_steps = 0;  // the shield's count (ShieldVehicle.held_steps)
    ShieldCache shield_cache;  // ShieldVehicle.cache
  };
  bool InZone(double x, double y) const;
  int SpeedModeOf(TrafficRules rules) const;
  // The phases of Step, in order.
  Status ApplyActions(const Eigen::MatrixXf& actions);
  void PlanShield();
  void ClassifyCollision(const CollisionEvent& c);
  Status ApplyHumanNoise();
  Status AdmitDeparted();
  int CountCollisions();
  int CountArrivals(int* passed);
  Status ReadNetwork(int arrived_now, int* passed);
  void Observe(bool learning);
  void EmitTransitions(const Eigen::MatrixXf& actions, const Eigen::MatrixXf& prev_obs,
                       const std::vector<std::string>& prev_ids, mtc::v1::TransitionBatch* out);

  Simulator* sim_;
  EnvConfig config_;
  EpisodeSpec spec_;
  ScenarioInfo scenario_;
  ObservationBuilder builder_;
  std::mt19937_64 rv_rng_;
  bool running_ = false;
  std::unordered_map<std::string, Record> records_;
  std::vector<VehicleState> states_;
  std::vector<Kinematics> kin_;
  std::vector<int> rv_index_;        // indices of RVs into states_
  std::vector<Record*> rv_records_;  // records_ entries of the RVs, as rv_index_
  std::vector<std::string> rv_ids_;
  Eigen::MatrixXf obs_;
  std::unordered_map<std::string, int> rv_col_;  // scratch: id -> column of obs_
  StepEvents events_;
  std::vector<float> danger_;  // per current RV: in a predicted conflict
  std::shared_ptr<const JunctionLogic> logic_;
  std::unique_ptr<Shield> shield_;  // env.safety = shield
  std::vector<ShieldVehicle> shield_in_;
  std::vector<ShieldDecision> shield_out_;
  Eigen::MatrixXf applied_;
  std::vector<char> released_;     // per RV of the last ApplyActions: handed to SUMO
  std::vector<double> prev_speed_;  // per RV of the last ApplyActions: its speed then
  std::mt19937_64 noise_rng_, sample_rng_;
  std::unordered_set<std::string> collided_ids_;   // newly collided this step
  std::unordered_set<std::string> arrived_clean_;  // arrived this step, not collided
  std::unordered_set<std::string> arrived_wreck_;  // removed this step after a collision
  double mean_wait_ = 0;                           // mean current waiting time after the step
  RewardTerms last_reward_;
  MetricSums sums_;
  StepProfile profile_;
};

}  // namespace mtc::worker
