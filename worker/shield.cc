#include "worker/shield.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <utility>

namespace mtc::worker {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

std::string EdgeOfLane(const std::string& lane) {
  const size_t us = lane.rfind('_');
  return us == std::string::npos ? lane : lane.substr(0, us);
}

// Index of `edge` in `route`, searching from *hint on, then from the start.
int RouteIndex(const std::vector<std::string>& route, const std::string& edge, int* hint) {
  const int start = hint != nullptr ? std::max(0, *hint) : 0;
  for (int pass = 0; pass < 2; ++pass) {
    for (int i = pass == 0 ? start : 0; i < static_cast<int>(route.size()); ++i) {
      if (route[i] == edge) {
        if (hint != nullptr) *hint = i;
        return i;
      }
    }
  }
  return -1;
}

// Distance covered stopping from v1 (one step at v1, then braking at decel).
double StopDistance(double v1, double decel, double dt) {
  double d = v1 * dt;
  for (double v = v1 - decel * dt; v > 0; v -= decel * dt) d += v * dt;
  return d;
}

}  // namespace

Shield::Shield(std::shared_ptr<const JunctionLogic> logic, ShieldConfig config)
    : logic_(std::move(logic)), config_(config) {}

double Shield::TimeToCover(double dist, double v, double a, double vmax) {
  if (dist <= 0) return 0;
  v = std::max(0.0, v);
  vmax = std::max(vmax, v);
  if (a <= 0 || v >= vmax) return v > 0 ? dist / v : kInf;
  const double t_acc = (vmax - v) / a;
  const double d_acc = v * t_acc + 0.5 * a * t_acc * t_acc;
  if (dist <= d_acc) return (-v + std::sqrt(v * v + 2 * a * dist)) / a;
  return t_acc + (dist - d_acc) / vmax;
}

double Shield::MaxSpeedToStop(double room, double lo, double hi, double decel, double dt) {
  lo = std::max(0.0, lo);
  if (StopDistance(lo, decel, dt) > room) return -1;
  if (StopDistance(hi, decel, dt) <= room) return hi;
  for (int i = 0; i < 40; ++i) {
    const double mid = 0.5 * (lo + hi);
    (StopDistance(mid, decel, dt) <= room ? lo : hi) = mid;
  }
  return lo;
}

void Shield::FindCrossings(const ShieldVehicle& v, std::vector<Crossing>* out,
                           int* lane_index) {
  out->clear();
  ShieldCache* c = v.cache != nullptr ? v.cache : &scratch_cache_;
  if (v.cache == nullptr || c->lane != v.lane || c->route != v.route) {
    c->lane = v.lane;
    c->route = v.route;
    c->lane_index = logic_->LaneIndex(v.lane);
    c->internal = JunctionLogic::IsInternalLane(v.lane);
    c->crossings.clear();
    // Every crossing that is within the horizon from some position on the lane.
    const double len = std::max(0.0, logic_->LaneLength(v.lane));
    WalkRoute(v, 0.0, config_.horizon_m + len + 1.0, &c->crossings);
  }
  *lane_index = c->lane_index;
  for (size_t j = 0; j < c->crossings.size(); ++j) {
    Crossing x = c->crossings[j];
    x.dist -= v.lane_pos;
    // The movement it is inside always counts; the others within the horizon.
    if (!(j == 0 && c->internal) && x.dist > config_.horizon_m) break;
    out->push_back(x);
  }
}

void Shield::WalkRoute(const ShieldVehicle& v, double lane_pos, double horizon,
                       std::vector<Crossing>* out) const {
  if (v.route == nullptr || v.route->empty() || v.lane.empty()) return;
  const std::vector<std::string>& route = *v.route;
  const JunctionLogic& net = *logic_;
  double dist = 0;  // to the next movement's start
  int k = -1;       // route index of the edge the next movement leaves from
  const bool internal = JunctionLogic::IsInternalLane(v.lane);
  if (internal) {
    double offset = 0;
    const int m = net.MovementOfLane(v.lane, &offset);
    if (m < 0) return;
    const Movement& mv = net.movements()[m];
    Crossing c;
    c.movements = net.Single(m);
    c.count = 1;
    c.dist = -(offset + lane_pos);
    c.room_before = kInf;
    out->push_back(c);
    k = RouteIndex(route, mv.to_edge, v.route_hint);
    if (k < 0) return;
    const double edge_len = net.EdgeLength(mv.to_edge);
    if (edge_len < 0) return;
    dist = c.dist + mv.length + edge_len;
  } else {
    k = RouteIndex(route, EdgeOfLane(v.lane), v.route_hint);
    if (k < 0) return;
    const double lane_len = net.LaneLength(v.lane);
    if (lane_len < 0) return;
    dist = lane_len - lane_pos;
  }
  double room = kInf;
  bool first_lane = true;
  while (k + 1 < static_cast<int>(route.size()) && dist <= horizon) {
    const std::vector<int>& all = net.Between(route[k], route[k + 1]);
    if (all.empty()) return;  // no movement known (unguarded junction, or a route jump)
    Crossing c;
    const std::vector<int>* list = &all;
    if (first_lane && !internal) {
      const std::vector<int>& own = net.FromLane(v.lane, route[k + 1]);
      if (!own.empty()) list = &own;
      else c.lane_change = true;
    }
    c.movements = list->data();
    c.count = static_cast<int>(list->size());
    c.dist = dist;
    c.room_before = out->empty() ? kInf : room;
    out->push_back(c);
    first_lane = false;
    double len = 0;
    for (int m : c) len = std::max(len, net.movements()[m].length);
    const double next_len = net.EdgeLength(route[k + 1]);
    if (next_len < 0) return;
    room = next_len;
    dist += len + next_len;
    ++k;
  }
}

bool Shield::Window(const ShieldVehicle& veh, double dist, double enter, double leave,
                    double accel, double* t_in, double* t_out) const {
  const double d_in = dist + enter;
  const double d_out = dist + leave + config_.vehicle_length_m;
  if (d_out <= 0) return false;
  *t_in = TimeToCover(d_in, veh.speed, accel, veh.max_speed);
  *t_out = d_out / std::max(veh.speed, config_.min_clear_speed);
  *t_out = std::max(*t_out, *t_in);
  return true;
}

bool Shield::Behind(const std::vector<ShieldVehicle>& vehicles, int h, int e) const {
  const ShieldVehicle& vh = vehicles[h];
  const ShieldVehicle& ve = vehicles[e];
  const bool same_lane = lane_of_[h] >= 0 && lane_of_[e] >= 0 ? lane_of_[h] == lane_of_[e]
                                                               : vh.lane == ve.lane;
  if (same_lane) return vh.lane_pos < ve.lane_pos;
  if (JunctionLogic::IsInternalLane(ve.lane)) {
    // e inside movement M: h merges onto M's exit lane through a movement
    // of its own and is farther from that lane than e; SUMO's car following
    // on merging internal lanes makes it wait for e.
    return MergesFromBehind(*logic_, crossings_[e], crossings_[h]);
  }
  // h reaches e's lane first through a movement ahead of it: it queues behind e.
  for (const Crossing& c : crossings_[h]) {
    for (int m : c) {
      const Movement& mv = logic_->movements()[m];
      if (lane_of_[e] >= 0 ? mv.to_lane_index == lane_of_[e] : mv.to_lane == ve.lane) return true;
    }
  }
  return false;
}

bool Shield::MergesFromBehind(const JunctionLogic& logic, const std::vector<ShieldCrossing>& e,
                              const std::vector<ShieldCrossing>& h) {
  if (e.empty() || e.front().dist >= 0 || e.front().count != 1) return false;
  const int own = e.front().movements[0];
  const Movement& me = logic.movements()[own];
  const double e_left = e.front().dist + me.length;  // to its exit lane
  for (const ShieldCrossing& c : h) {
    for (int m : c) {
      const Movement& mh = logic.movements()[m];
      if (m != own && mh.to_lane_index == me.to_lane_index && c.dist + mh.length > e_left)
        return true;
    }
  }
  return false;
}

bool Shield::ExitBlocked(int movement) const {
  const int lane = logic_->movements()[movement].to_lane_index;
  return lane >= 0 && standing_[lane] < config_.exit_room_m;
}

bool Shield::CanStop(const ShieldVehicle& v, double room, double dt) const {
  // MaxSpeedToStop(room, v - decel dt, v, ...) >= 0, without its bisection.
  return StopDistance(std::max(0.0, v.speed - config_.decel * dt), config_.decel, dt) <= room;
}

void Shield::Plan(const std::vector<ShieldVehicle>& vehicles, double dt,
                  std::vector<ShieldDecision>* decisions) {
  decisions->assign(vehicles.size(), ShieldDecision());
  const std::vector<int> rvs = Collect(vehicles, decisions);
  MarkCommitted(vehicles, dt);
  for (int i : Order(vehicles, rvs)) Decide(vehicles, i, dt, &(*decisions)[i]);
  // Following, for every acting RV (those with no junction ahead too).
  for (int i = 0; i < static_cast<int>(vehicles.size()); ++i) {
    ShieldDecision& d = (*decisions)[i];
    if (!vehicles[i].acting_rv || d.release) continue;
    int leader = -1;
    const double cap = FollowCap(vehicles, i, dt, &leader);
    if (cap < d.cap) d.cap = cap, d.following = true, d.leader = leader;
    d.floor = std::min(d.floor, d.cap);  // a committed RV never runs into the vehicle ahead
  }
}

int Shield::Leader(const std::vector<ShieldVehicle>& vehicles, int i, double* gap) const {
  const ShieldVehicle& v = vehicles[i];
  const int lane = lane_of_[i];
  if (lane < 0) return -1;
  const std::vector<OnLane>& here = on_lane_[lane];
  auto it = std::upper_bound(here.begin(), here.end(), OnLane{v.lane_pos, i});
  for (; it != here.end(); ++it) {
    if (it->vehicle == i) continue;
    *gap = it->pos - config_.vehicle_length_m - v.lane_pos;
    return it->vehicle;
  }
  // The lanes ahead: the rest of its movement (or the next one's; every
  // candidate when it has several), then the lane it leads to.
  const JunctionLogic& net = *logic_;
  const double ahead0 = net.LaneLengthAt(lane) - v.lane_pos;
  const std::vector<Crossing>& cs = crossings_[i];
  int best = -1;
  double best_gap = kInf;
  auto look = [&](int lane_index, double* ahead) {
    const std::vector<OnLane>& occ = on_lane_[lane_index];
    if (!occ.empty()) {
      const double g = *ahead + occ.front().pos - config_.vehicle_length_m;
      if (g < best_gap) best_gap = g, best = occ.front().vehicle;
      return true;
    }
    *ahead += net.LaneLengthAt(lane_index);
    return *ahead > config_.follow_lookahead_m;
  };
  if (cs.empty()) return -1;
  const Crossing& c = cs.front();
  if (c.dist < 0 && c.count == 1) {  // inside movement m
    const Movement& m = net.movements()[c.movements[0]];
    double ahead = ahead0;
    bool past = false, done = false;
    for (int l : m.lane_indices) {
      if (past && (done = look(l, &ahead))) break;
      past = past || l == lane;
    }
    if (!done && m.to_lane_index >= 0) look(m.to_lane_index, &ahead);
  } else if (c.dist >= 0 && !c.lane_change && ahead0 <= config_.follow_lookahead_m) {
    for (int mi : c) {
      const Movement& m = net.movements()[mi];
      double ahead = ahead0;
      bool done = false;
      for (int l : m.lane_indices)
        if ((done = look(l, &ahead))) break;
      if (!done && m.to_lane_index >= 0) look(m.to_lane_index, &ahead);
    }
  }
  *gap = best_gap;
  return best;
}

double Shield::FollowCap(const std::vector<ShieldVehicle>& vehicles, int i, double dt,
                         int* leader) const {
  double gap = kInf;
  *leader = Leader(vehicles, i, &gap);
  if (*leader < 0) return kInf;
  const ShieldVehicle& v = vehicles[i];
  const double lead_v = std::max(0.0, vehicles[*leader].speed - config_.leader_decel * dt);
  const double lead_travel = lead_v > 0 ? StopDistance(lead_v, config_.leader_decel, dt) : 0.0;
  const double room = gap - config_.follow_buffer_m + lead_travel;
  const double lo = std::max(0.0, v.speed - config_.decel * dt);
  const double hi = std::max(v.max_speed, v.speed);
  const double cap = MaxSpeedToStop(room, lo, hi, config_.decel, dt);
  if (cap >= hi) return kInf;  // the gap does not bind
  return cap < 0 ? lo : cap;   // too close already: brake as hard as planned
}

void Shield::Hold(int movement, int vehicle, double dist) {
  if (holders_[movement].empty()) touched_.push_back(movement);
  holders_[movement].push_back({vehicle, dist});
}

// Phase 1: every vehicle's movements ahead; the vehicles that do not yield
// hold theirs; the standing ones per lane (exit room); the RVs to decide.
std::vector<int> Shield::Collect(const std::vector<ShieldVehicle>& vehicles,
                                 std::vector<ShieldDecision>* decisions) {
  const int n = static_cast<int>(vehicles.size());
  crossings_.resize(n);
  const int movements = static_cast<int>(logic_->movements().size());
  if (holders_.size() != static_cast<size_t>(movements)) holders_.assign(movements, {});
  for (int m : touched_) holders_[m].clear();
  touched_.clear();
  if (standing_.size() != static_cast<size_t>(logic_->lane_count()))
    standing_.assign(logic_->lane_count(), kInf);
  for (int l : standing_lanes_) standing_[l] = kInf;
  standing_lanes_.clear();
  lane_of_.assign(n, -1);
  if (on_lane_.size() != static_cast<size_t>(logic_->lane_count()))
    on_lane_.assign(logic_->lane_count(), {});
  for (int l : occupied_lanes_) on_lane_[l].clear();
  occupied_lanes_.clear();
  std::vector<int> rvs;
  for (int i = 0; i < n; ++i) {
    const ShieldVehicle& v = vehicles[i];
    FindCrossings(v, &crossings_[i], &lane_of_[i]);
    if (lane_of_[i] >= 0) {
      if (on_lane_[lane_of_[i]].empty()) occupied_lanes_.push_back(lane_of_[i]);
      on_lane_[lane_of_[i]].push_back({v.lane_pos, i});
    }
    if (v.speed < 1.0 && lane_of_[i] >= 0) {
      double& pos = standing_[lane_of_[i]];
      if (pos == kInf) standing_lanes_.push_back(lane_of_[i]);
      pos = std::min(pos, v.lane_pos);
    }
    if (v.acting_rv && !crossings_[i].empty() && crossings_[i].front().lane_change) {
      (*decisions)[i].release = true;  // SUMO drives it (and it yields to no one)
    } else if (v.acting_rv) {
      if (!crossings_[i].empty()) rvs.push_back(i);
      continue;
    }
    // A vehicle standing before a junction (SUMO's speed mode 7 gives way to
    // vehicles already inside it) holds nothing there until it moves again:
    // otherwise every RV would wait for a car that waits itself.
    const bool standing = v.speed < 0.1 && v.waiting_s >= config_.standing_s;
    for (const Crossing& c : crossings_[i]) {
      if (standing && c.dist >= 0) continue;
      for (int m : c) Hold(m, i, c.dist);
    }
  }
  for (int l : occupied_lanes_) std::sort(on_lane_[l].begin(), on_lane_[l].end());
  return rvs;
}

// Phase 2: which vehicles can no longer stop before their next crossing.
void Shield::MarkCommitted(const std::vector<ShieldVehicle>& vehicles, double dt) {
  committed_.assign(vehicles.size(), 0);
  for (size_t i = 0; i < vehicles.size(); ++i) {
    if (crossings_[i].empty()) continue;
    const Crossing& c = crossings_[i].front();
    committed_[i] = c.dist < 0 || !CanStop(vehicles[i], c.dist - config_.stop_buffer_m, dt);
  }
}

// Phase 3: the order in which RVs are let go (the class comment).
std::vector<int> Shield::Order(const std::vector<ShieldVehicle>& vehicles,
                               const std::vector<int>& rvs) const {
  struct Key {
    int committed;
    int off_ring;  // 0: on a roundabout ring (ring traffic goes before entering traffic)
    double t;
    double wait;
    int index;
  };
  std::vector<Key> keys;
  keys.reserve(rvs.size());
  for (int i : rvs) {
    const ShieldVehicle& v = vehicles[i];
    const Crossing& c = crossings_[i].front();
    const bool committed = committed_[i] != 0;
    double t = TimeToCover(c.dist, v.speed, config_.accel, v.max_speed);
    bool ring = true, major = true;
    for (int m : c) {
      ring = ring && logic_->movements()[m].ring;
      major = major && logic_->movements()[m].has_priority;
    }
    if (major) t -= config_.priority_bonus_s;
    keys.push_back({committed ? 0 : 1, ring ? 0 : 1, t, -v.waiting_s, i});
  }
  std::sort(keys.begin(), keys.end(), [](const Key& a, const Key& b) {
    if (a.committed != b.committed) return a.committed < b.committed;
    if (a.off_ring != b.off_ring) return a.off_ring < b.off_ring;
    if (a.t != b.t) return a.t < b.t;
    if (a.wait != b.wait) return a.wait < b.wait;
    return a.index < b.index;
  });

  std::vector<int> out;
  out.reserve(keys.size());
  for (const Key& k : keys) out.push_back(k.index);
  return out;
}

// Phase 4: RV i goes through its movements until one clashes with a holder
// (or has a full exit); there it is capped to stop, or, unable to, goes on.
void Shield::Decide(const std::vector<ShieldVehicle>& vehicles, int i, double dt,
                    ShieldDecision* decision) {
  ShieldDecision& d = *decision;
  const ShieldVehicle& v = vehicles[i];
  const std::vector<Crossing>& cs = crossings_[i];
  size_t stop_at = cs.size();  // first crossing not granted
  for (size_t c = 0; c < cs.size(); ++c) {
    const Crossing& x = cs[c];
    bool clash = false;
    int blocker = -1;
    for (int mi = 0; mi < x.count && !clash; ++mi) {
      const int m = x.movements[mi];
      // A full exit holds a vehicle before the junction, not inside it; ring
      // traffic keeps moving (the ring's own queue is car following).
      if (x.dist >= 0 && !logic_->movements()[m].ring && ExitBlocked(m))
        clash = true, blocker = -2;
      for (const MovementConflict& cf : logic_->conflicts(m)) {
        if (clash) break;
        if (holders_[cf.other].empty()) continue;  // nobody there: no window to compare
        double e_in, e_out;
        if (!Window(v, x.dist, cf.enter_m, cf.leave_m, config_.commit_accel, &e_in, &e_out))
          continue;
        // Own window: it goes on accelerating (commit_accel) through the area;
        // against a holder that can no longer stop it opens at its earliest
        // arrival (accel): the policy may well get it there that soon, and
        // that holder cannot wait for it.
        e_out = std::max(e_in, TimeToCover(x.dist + cf.leave_m + config_.vehicle_length_m,
                                            v.speed, config_.commit_accel, v.max_speed));
        const double e_in_earliest =
            std::min(e_in, TimeToCover(x.dist + cf.enter_m, v.speed, config_.accel, v.max_speed));
        const double margin = cf.merge ? config_.merge_margin_s : config_.margin_s;
        for (const Holder& h : holders_[cf.other]) {
          if (h.vehicle == i || Behind(vehicles, h.vehicle, i)) continue;
          const double own_in = committed_[h.vehicle] ? e_in_earliest : e_in;
          double f_in, f_out;
          if (!Window(vehicles[h.vehicle], h.dist, cf.other_enter_m, cf.other_leave_m,
                      config_.accel, &f_in, &f_out))
            continue;
          if (own_in < f_out + margin && f_in < e_out + margin) {
            clash = true;
            blocker = h.vehicle;
            break;
          }
        }
      }
    }
    if (!clash) continue;
    // Stop before this crossing, or before an earlier one with no room between.
    size_t s = c;
    while (s > 0 && cs[s].room_before < config_.vehicle_length_m + 2.0) --s;
    const double room = cs[s].dist - config_.stop_buffer_m;
    if (cs[s].dist >= 0 && CanStop(v, room, dt)) {
      stop_at = s;
      d.yielding = true;
      d.blocker = blocker;
      d.cap = MaxSpeedToStop(room, v.speed - config_.decel * dt, v.max_speed, config_.decel, dt);
      break;
    }
    // Cannot stop: committed to it; it keeps its hold and later RVs yield.
  }
  // Let go and yet standing: SUMO holds it (a lane change, its own
  // junction rules); after a few steps it holds nothing before its junction.
  int held = 0;
  if (!d.yielding && v.speed < 0.1) held = (v.held_steps != nullptr ? *v.held_steps : 0) + 1;
  if (v.held_steps != nullptr) *v.held_steps = held;
  const bool sumo_held = held >= config_.held_steps;
  for (size_t c = 0; c < stop_at; ++c) {
    if (sumo_held && cs[c].dist >= 0) continue;
    for (int m : cs[c]) Hold(m, i, cs[c].dist);
  }
  if (!d.yielding && !cs.empty() && cs.front().dist < 0)
    d.floor = std::min(v.max_speed, v.speed + config_.commit_accel * dt);
}

}  // namespace mtc::worker
