// The junction logic of a SUMO network, as the safety layer (worker/shield.h)
// and the collision classifier (worker/collision_kinds.h) need it: every
// movement through a junction (a connection from a normal lane, followed
// through its chain of internal lanes to the next normal lane), its shape,
// and for each pair of movements whether and where they conflict.
//
// Two movements conflict when their internal-lane centre lines come within
// `conflict_width_m` of each other (SUMO's junction collision check is
// geometric: outlines overlapping on internal lanes), or when they end on the
// same lane (a merge), unless they start on the same lane (one queue, SUMO's
// car following); a movement also merges with whatever a parallel movement
// (one sharing a multi-lane internal edge, where SUMO may change lanes)
// merges with. The conflict area on each movement is the stretch of it
// (metres from its start) within that width of the other. `<request foes>`
// and `<request response>` are read beside it: a pair may conflict
// geometrically without being foes in SUMO's logic (joined OSM junctions),
// and the response bits say who has the right of way.
//
// Immutable after Read; thread-safe to share. Read blocks (parses the file).
#pragma once

#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "common/status.h"
#include "scenarios/net_reader.h"

namespace mtc::worker {

// A point of a SUMO shape (the catalog's net reader's type and parser,
// mtc::scenarios::ParseShape).
using NetPoint = mtc::scenarios::Point;

struct Movement {
  std::string junction;  // the junction whose <request> lists it
  std::string from_edge, to_edge, from_lane, to_lane;
  int link_index = -1;  // index of its <request> (its lanes' place in intLanes); -1 none
  std::vector<std::string> lanes;  // internal lanes, in driving order
  std::vector<double> lane_start;  // offset of each internal lane along the movement (m)
  double length = 0;               // sum of the internal lanes' lengths (m)
  std::vector<NetPoint> shape;     // centre line, the internal lanes' shapes joined
  bool has_priority = true;        // its <request response> is all zero (a major movement)
  bool ring = false;   // from a roundabout's ring edge to a ring edge (<roundabout edges>)
  bool entry = false;  // from outside onto a ring edge
  int to_lane_index = -1;  // JunctionLogic::LaneIndex(to_lane)
  std::vector<int> lane_indices;  // JunctionLogic::LaneIndex of each of `lanes`
};

struct MovementConflict {
  int other = -1;                           // index into movements()
  double enter_m = 0, leave_m = 0;          // conflict area along this movement
  double other_enter_m = 0, other_leave_m = 0;  // ... and along the other
  bool foe = false;     // listed in the junction's <request foes>
  bool yields = false;  // this movement must yield to the other (<request response>)
  bool merge = false;   // both end on the same lane
};

struct JunctionLogicConfig {
  double conflict_width_m = 2.8;  // centre lines closer than this conflict
  double sample_m = 0.5;          // resolution of the conflict areas
};

class JunctionLogic {
 public:
  // Parses `net_path`. NotFound / DataLoss (XML error, naming the file and
  // offset) / InvalidArgument (root not <net>). A net without any movement is
  // valid (nothing to guard).
  static StatusOr<std::shared_ptr<const JunctionLogic>> Read(const std::string& net_path,
                                                             const JunctionLogicConfig& config);
  // Read, cached per (path, config) for the life of the process (episodes of
  // one scenario share it). Thread-safe.
  static StatusOr<std::shared_ptr<const JunctionLogic>> ReadCached(
      const std::string& net_path, const JunctionLogicConfig& config);

  const std::vector<Movement>& movements() const { return movements_; }
  const std::vector<MovementConflict>& conflicts(int movement) const {
    return conflicts_[movement];
  }
  // Movements from normal edge `from` to normal edge `to` (empty if none).
  const std::vector<int>& Between(const std::string& from, const std::string& to) const;
  // ... those of them that leave from normal lane `from_lane` (empty if none).
  const std::vector<int>& FromLane(const std::string& from_lane, const std::string& to) const;
  // A stored one-element list {m} (a span of it stays valid as long as this).
  const int* Single(int m) const { return &singles_[m]; }
  // Dense index of a lane (normal or internal) in [0, lane_count()); -1 unknown.
  int LaneIndex(const std::string& lane) const;
  int lane_count() const { return static_cast<int>(lane_index_.size()); }
  // Length of the lane with that index (m).
  double LaneLengthAt(int index) const { return lane_length_at_[index]; }
  // The movement an internal lane belongs to (-1 when `lane` is not one) and
  // the offset of the lane's start along it.
  int MovementOfLane(const std::string& lane, double* offset) const;
  // Length of a lane (normal or internal); -1 when unknown.
  double LaneLength(const std::string& lane) const;
  // Length of a normal edge (its first lane); -1 when unknown.
  double EdgeLength(const std::string& edge) const;
  // Whether `a` and `b` are foes in their junction's <request foes>.
  bool AreFoes(int a, int b) const;
  // Junctions that have connections but cannot be guarded, each with the
  // reason ("J7: no internal lanes", "J9: no <request> for link 3").
  const std::vector<std::string>& unguarded() const { return unguarded_; }
  static bool IsInternalLane(const std::string& lane) { return !lane.empty() && lane[0] == ':'; }

 private:
  void BuildConflicts(const JunctionLogicConfig& config);
  void AddSiblingConflicts();
  std::vector<Movement> movements_;
  std::vector<std::vector<MovementConflict>> conflicts_;
  std::unordered_map<std::string, std::vector<int>> between_;  // "from\tto"
  std::unordered_map<std::string, std::vector<int>> from_lane_;  // "from_lane\tto"
  std::vector<int> singles_;  // singles_[m] == m
  std::unordered_map<std::string, int> lane_index_;
  std::vector<double> lane_length_at_;
  std::unordered_map<std::string, std::pair<int, double>> lane_movement_;
  std::unordered_map<std::string, double> lane_length_, edge_length_;
  // Per junction: foes bit strings by link index (rightmost char = link 0).
  std::unordered_map<std::string, std::vector<std::string>> foes_;
  std::unordered_map<std::string, std::vector<std::string>> responses_;  // ... and responses
  std::vector<std::string> unguarded_;
};

// Shortest distance between two polylines (each >= 1 point).
double PolylineDistance(const std::vector<NetPoint>& a, const std::vector<NetPoint>& b);

}  // namespace mtc::worker
