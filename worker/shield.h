// The safety layer for RV actions (env.safety = shield): a first-come,
// first-served reservation of junction conflict areas over the net's own
// junction logic (worker/junction_logic.h).
//
// Each step, for every vehicle, the junction movements ahead of it on its
// route within `horizon_m` are found from its lane, lane position and route,
// with the distance to each. A vehicle's time window at a conflict area is
// [earliest arrival accelerating at `accel` up to the lane speed, clearance
// of the area plus its length at max(speed, min_clear_speed)]. HVs (and
// standing wrecks) never yield; RVs are taken in order -- those that can no
// longer stop first, then those on a roundabout's ring (the net's
// <roundabout>: entering traffic that went first would lock the ring), then
// by earliest arrival at their next movement (a movement with the right of
// way in the net's <request> counts `priority_bonus_s` earlier), then longer
// waiting, then SUMO's order -- and
// an RV may enter a movement only when the window of every vehicle already
// holding a conflicting movement (every HV, every RV granted before it) is
// `margin_s` apart from its own (a holder queued behind it on its lane, or
// arriving on its lane through a movement ahead, or -- when the RV is inside
// its movement -- merging onto the same exit lane from farther back, does not
// count; an HV that has stood `standing_s` before its
// junction, or an RV let go that stood `held_steps` steps -- SUMO holds it --
// holds nothing there: SUMO's speed mode 7 gives way to vehicles already
// inside) (`merge_margin_s` where both end on one lane),
// and its exit lane has room (not asked on the ring). Against a holder that
// can no longer stop, the RV's own window opens at its earliest arrival
// (`accel`), not at `commit_accel` (layer revision 3). Otherwise its speed command is capped so that
// it can stop (planning with `decel`) before the movement, or before an
// earlier one when there is no room to wait between them. An RV that can no
// longer stop goes on (it holds its movements, and later RVs yield to it),
// with its speed floored at v + commit_accel*dt inside a junction so that it
// clears the area as its window assumed. Every acting RV is also capped to
// keep a gap it can stop in behind the vehicle ahead on its path (following;
// the floor never exceeds that cap).
//
// Not thread-safe; one per Env. Plan is O(vehicles x movements ahead x
// conflicts x holders) per step.
#pragma once

#include <limits>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "worker/junction_logic.h"

namespace mtc::worker {

struct ShieldConfig {
  double margin_s = 2.0;        // time gap at a crossing conflict area (s, >= 0)
  double merge_margin_s = 4.0;  // ... where both movements end on one lane (2 x margin_s)
  double decel = 4.0;           // planned braking (m/s^2; SUMO's default type brakes 4.5)
  double accel = 2.6;           // assumed acceleration of the others (SUMO's default type)
  double commit_accel = 1.0;    // an RV's own acceleration once committed (m/s^2)
  double horizon_m = 150;       // movements ahead considered (m)
  double vehicle_length_m = 5;  // SUMO's default passenger car
  double stop_buffer_m = 0.5;   // stop this far before a movement's start
  double min_clear_speed = 1.0; // speed assumed for clearing an area (m/s)
  double exit_room_m = 7.0;     // a standing vehicle this close to the exit lane's start blocks it
  double priority_bonus_s = 0.5;  // a movement with the right of way counts this much earlier
  double standing_s = 1.0;      // an HV waiting this long before a junction holds nothing there
  int held_steps = 3;           // an RV let go that stood this many steps holds nothing there
  // Following: an RV keeps a gap from the vehicle ahead on its path (same
  // lane, or the lanes of its next movement and the lane after) that lets it
  // stop braking at `decel` even when that vehicle brakes at `leader_decel`.
  double leader_decel = 4.5;      // the vehicle ahead's braking assumed (SUMO's default type)
  double follow_buffer_m = 1.0;   // bumper-to-bumper gap kept when both stand (m)
  double follow_lookahead_m = 100;  // how far ahead a vehicle is looked for (m)
};

// A junction movement ahead of a vehicle on its route.
struct ShieldCrossing {
  const int* movements = nullptr;  // candidates (the lane's own, else all between the edges),
  int count = 0;                   // a list JunctionLogic holds
  bool lane_change = false;  // the vehicle's lane has none of them: it must change lanes
  double dist = 0;           // to the movement's start (m; < 0: inside it)
  double room_before = 0;    // normal lane before it (m; +inf for the first)
  const int* begin() const { return movements; }
  const int* end() const { return movements + count; }
};

// A vehicle's crossings as found on one lane at lane position 0 (each
// crossing's distance falls by the lane position), kept by the caller across
// steps so that the route is walked only when the vehicle changes lanes.
struct ShieldCache {
  std::string lane;
  const std::vector<std::string>* route = nullptr;
  int lane_index = -1;  // JunctionLogic::LaneIndex(lane)
  bool internal = false;
  std::vector<ShieldCrossing> crossings;
};

// One vehicle in the network after the last step.
struct ShieldVehicle {
  std::string lane;
  double lane_pos = 0;
  double speed = 0;
  double max_speed = 13.89;  // the fastest it may go on its lanes ahead (m/s)
  double waiting_s = 0;
  bool acting_rv = false;  // an RV whose command the shield limits
  const std::vector<std::string>* route = nullptr;  // edges; null: unknown
  int* route_hint = nullptr;  // cached index into route (read and written); may be null
  // Steps in a row it was let go and yet stood (SUMO held it); read and
  // written by Plan; may be null.
  int* held_steps = nullptr;
  ShieldCache* cache = nullptr;  // this vehicle's, kept across steps; may be null
};

struct ShieldDecision {
  double cap = std::numeric_limits<double>::infinity();  // highest next speed allowed (m/s)
  double floor = 0;                                      // lowest next speed (committed)
  bool yielding = false;                                 // stopping for a conflict or a full exit
  int blocker = -1;  // why: the vehicle (index) it yields to; -2 a full exit lane
  bool following = false;  // the cap is from the gap to the vehicle ahead (not a junction)
  int leader = -1;         // that vehicle (index)
  // On a lane with no connection to its route's next edge: it must change
  // lanes first, and SUMO's lane-change model can do so only when it sets the
  // speed itself (a TraCI speed command overrides the model's slowing down
  // for a gap, and the vehicle strands at the lane's end, locking the
  // junction). The caller hands the vehicle back to SUMO for the step; the
  // shield treats it as a vehicle that does not yield.
  bool release = false;
};

class Shield {
 public:
  Shield(std::shared_ptr<const JunctionLogic> logic, ShieldConfig config);
  // Decides, for every vehicle (decisions[i] for vehicles[i]; only acting
  // RVs get limits), the speed limits of the next step of length dt.
  void Plan(const std::vector<ShieldVehicle>& vehicles, double dt,
            std::vector<ShieldDecision>* decisions);
  const ShieldConfig& config() const { return config_; }
  const JunctionLogic& logic() const { return *logic_; }

  // Largest v1 in [lo, hi] such that driving v1 for one step and then braking
  // at `decel` (Euler steps of dt, as SUMO moves) covers at most `room`
  // metres; -1 when even lo covers more.
  static double MaxSpeedToStop(double room, double lo, double hi, double decel, double dt);
  // Time to cover `dist` from speed v accelerating at a up to vmax (s).
  static double TimeToCover(double dist, double v, double a, double vmax);
  // Whether a vehicle with crossings `h` merges onto the exit lane of the
  // movement that a vehicle with crossings `e` is inside, from farther back
  // (SUMO's car following makes it wait for e).
  static bool MergesFromBehind(const JunctionLogic& logic, const std::vector<ShieldCrossing>& e,
                               const std::vector<ShieldCrossing>& h);

 private:
  using Crossing = ShieldCrossing;
  struct Holder {
    int vehicle;
    double dist;  // to the movement's start
  };
  // The crossings ahead of v within the horizon (from its cache when it is on
  // the cached lane and route); *lane_index = its lane's index.
  void FindCrossings(const ShieldVehicle& v, std::vector<Crossing>* out, int* lane_index);
  // The walk along the route from lane position `lane_pos`, up to `horizon`.
  void WalkRoute(const ShieldVehicle& v, double lane_pos, double horizon,
                 std::vector<Crossing>* out) const;
  // The phases of Plan.
  std::vector<int> Collect(const std::vector<ShieldVehicle>& vehicles,
                           std::vector<ShieldDecision>* decisions);
  void MarkCommitted(const std::vector<ShieldVehicle>& vehicles, double dt);
  std::vector<int> Order(const std::vector<ShieldVehicle>& vehicles,
                         const std::vector<int>& rvs) const;
  void Decide(const std::vector<ShieldVehicle>& vehicles, int i, double dt,
              ShieldDecision* decision);
  void Hold(int movement, int vehicle, double dist);
  // The window of vehicle `veh` at distance `dist` from the start of a
  // movement, for an area [enter, leave] along it; false when already past.
  bool Window(const ShieldVehicle& veh, double dist, double enter, double leave, double accel,
              double* t_in, double* t_out) const;
  bool ExitBlocked(int movement) const;
  // Vehicle h is behind vehicle e on e's lane, or reaches e's lane through a
  // movement ahead of it: it queues behind e and cannot reach e's conflict
  // area first (else each waits for the other).
  bool Behind(const std::vector<ShieldVehicle>& vehicles, int h, int e) const;
  bool CanStop(const ShieldVehicle& v, double room, double dt) const;
  // The vehicle ahead of RV i on its path: its index (-1 none within the
  // lookahead) and the bumper-to-bumper gap to it.
  int Leader(const std::vector<ShieldVehicle>& vehicles, int i, double* gap) const;
  // The highest next speed of RV i that keeps the following gap (+inf: none ahead).
  double FollowCap(const std::vector<ShieldVehicle>& vehicles, int i, double dt, int* leader) const;

  std::shared_ptr<const JunctionLogic> logic_;
  ShieldConfig config_;
  // Scratch, per step.
  std::vector<std::vector<Crossing>> crossings_;
  std::vector<std::vector<Holder>> holders_;  // per movement
  std::vector<int> touched_;                  // movements with holders
  std::vector<int> lane_of_;                   // per vehicle: its lane's index (-1 unknown)
  std::vector<char> committed_;  // per vehicle: cannot stop before its next crossing
  std::vector<double> standing_;  // per lane index: the nearest standing vehicle's position
  std::vector<int> standing_lanes_;  // lanes with a standing vehicle
  struct OnLane {
    double pos;
    int vehicle;
    bool operator<(const OnLane& o) const { return pos < o.pos; }
  };
  std::vector<std::vector<OnLane>> on_lane_;  // per lane index, by position
  std::vector<int> occupied_lanes_;
  ShieldCache scratch_cache_;
};

}  // namespace mtc::worker
