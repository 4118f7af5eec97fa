#include "worker/collision_kinds.h"

namespace mtc::worker {

const char* CollisionKindName(CollisionKind k) {
  switch (k) {
    case CollisionKind::kSameLane:
      return "same_lane";
    case CollisionKind::kJunctionFoe:
      return "junction_foe";
    case CollisionKind::kJunctionSameMovement:
      return "junction_same_movement";
    case CollisionKind::kJunctionNonFoe:
      return "junction_non_foe";
    case CollisionKind::kUnplaced:
      break;
  }
  return "unplaced";
}

CollisionKind ClassifyCollision(const JunctionLogic* logic, const std::string& collider_lane,
                                const std::string& victim_lane) {
  if (collider_lane.empty() || victim_lane.empty()) return CollisionKind::kUnplaced;
  const bool ci = JunctionLogic::IsInternalLane(collider_lane);
  const bool vi = JunctionLogic::IsInternalLane(victim_lane);
  if (!ci && !vi) return CollisionKind::kSameLane;
  if (logic == nullptr) return CollisionKind::kUnplaced;
  const int mc = ci ? logic->MovementOfLane(collider_lane, nullptr) : -1;
  const int mv = vi ? logic->MovementOfLane(victim_lane, nullptr) : -1;
  if (ci && vi) {
    if (mc < 0 || mv < 0) return CollisionKind::kUnplaced;
    if (mc == mv) return CollisionKind::kJunctionSameMovement;
    return logic->AreFoes(mc, mv) ? CollisionKind::kJunctionFoe : CollisionKind::kJunctionNonFoe;
  }
  // One inside a junction, one on a normal lane.
  const int m = ci ? mc : mv;
  const std::string& normal = ci ? victim_lane : collider_lane;
  if (m < 0) return CollisionKind::kUnplaced;
  const Movement& mm = logic->movements()[m];
  if (normal == mm.to_lane || normal == mm.from_lane) return CollisionKind::kSameLane;
  return CollisionKind::kUnplaced;
}

}  // namespace mtc::worker
