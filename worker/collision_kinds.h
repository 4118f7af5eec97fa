// What kind of collision a SUMO collision event is, placed on the net's
// junction logic (worker/junction_logic.h) from the lanes the two vehicles
// are on right after the step (EpisodeMetrics.collisions_*).
#pragma once

#include <string>

#include "worker/junction_logic.h"

namespace mtc::worker {

enum class CollisionKind {
  kSameLane,              // both on normal lanes: rear-end or lane change
  kJunctionFoe,           // on internal lanes, movements that are <request> foes
  kJunctionSameMovement,  // both on one movement
  kJunctionNonFoe,        // movements SUMO does not list as foes (shapes touch)
  kUnplaced,              // a lane or movement could not be read
};
const char* CollisionKindName(CollisionKind k);

// Places a collision between vehicles on `collider_lane` and `victim_lane`
// (empty: unknown). A vehicle on a normal lane that is the entry or exit
// lane of the other's movement is a same-lane collision (a merge just after
// the junction, or a queue just before it). `logic` may be null (nothing
// can be placed on a junction then). Pure.
CollisionKind ClassifyCollision(const JunctionLogic* logic, const std::string& collider_lane,
                                const std::string& victim_lane);

}  // namespace mtc::worker
