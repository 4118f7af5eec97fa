// The junction logic, collision kinds and the safety layer (worker/shield.h):
// pure tests on a real netconvert network, the Env's plumbing over the
// scripted simulator, and whole episodes on libsumo.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <string>

#include "nn/mlp.h"
#include "nn/policy.h"
#include "tests/worker/env_helpers.h"
#include "tests/worker/fake_simulator.h"
#include "tests/worker/test_nets.h"
#include "worker/collision_kinds.h"
#include "worker/env.h"
#include "worker/junction_logic.h"
#include "worker/rollout.h"
#include "worker/scenario.h"
#include "worker/serve.h"
#include "worker/shield.h"
#include "worker/sumo_sim.h"

namespace mtc::worker {
namespace {

using testing::TempDir;
using testing::WriteText;
namespace fs = std::filesystem;

// A 4-arm priority junction (no signal): E-W is the major road. 200 m arms,
// one lane each way, every turn but U-turns. Flows: `veh_h` straight on
// every arm.
void MakePriorityCross(const fs::path& dir, int veh_h) {
  WriteText(dir / "n.nod.xml", R"(<nodes>
  <node id="C" x="0" y="0" type="priority"/>
  <node id="N" x="0" y="200"/><node id="S" x="0" y="-200"/>
  <node id="E" x="200" y="0"/><node id="W" x="-200" y="0"/>
</nodes>)");
  WriteText(dir / "e.edg.xml", R"(<edges>
  <edge id="NC" from="N" to="C" speed="13.89" priority="1"/>
  <edge id="CN" from="C" to="N" speed="13.89" priority="1"/>
  <edge id="SC" from="S" to="C" speed="13.89" priority="1"/>
  <edge id="CS" from="C" to="S" speed="13.89" priority="1"/>
  <edge id="EC" from="E" to="C" speed="13.89" priority="2"/>
  <edge id="CE" from="C" to="E" speed="13.89" priority="2"/>
  <edge id="WC" from="W" to="C" speed="13.89" priority="2"/>
  <edge id="CW" from="C" to="W" speed="13.89" priority="2"/>
</edges>)");
  ASSERT_TRUE(testing::RunNetconvert(
      dir, "--node-files n.nod.xml --edge-files e.edg.xml -o cross.net.xml"));
  const std::string v = std::to_string(veh_h);
  std::string routes = "<routes>\n";
  for (const char* f : {"NC CS", "SC CN", "EC CW", "WC CE"}) {
    const std::string id = std::string(f).substr(0, 1) + "x";
    routes += "  <flow id=\"" + id + "\" begin=\"0\" end=\"3600\" vehsPerHour=\"" + v +
              "\" route=\"r" + id + "\" departSpeed=\"max\"/>\n";
  }
  routes += "</routes>\n";
  std::string defs = "<routes>\n";
  for (const char* f : {"NC CS", "SC CN", "EC CW", "WC CE"}) {
    const std::string id = std::string(f).substr(0, 1) + "x";
    defs += "  <route id=\"r" + id + "\" edges=\"" + f + "\"/>\n";
  }
  // Routes first, flows after (one file, SUMO reads it in order).
  WriteText(dir / "cross.rou.xml",
            defs.substr(0, defs.size()) + routes.substr(std::string("<routes>\n").size()));
  fs::remove(dir / "n.nod.xml");
  fs::remove(dir / "e.edg.xml");
}

class ShieldNet : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir();
    MakePriorityCross(dir_->path(), 600);
    auto l = JunctionLogic::Read((dir_->path() / "cross.net.xml").string(), JunctionLogicConfig());
    ASSERT_TRUE(l.ok()) << l.status().ToString();
    logic_ = new std::shared_ptr<const JunctionLogic>(*l);
  }
  static void TearDownTestSuite() {
    delete logic_;
    delete dir_;
  }
  static const JunctionLogic& Logic() { return **logic_; }
  static int Move(const std::string& from, const std::string& to) {
    const auto& m = Logic().Between(from, to);
    EXPECT_EQ(m.size(), 1u) << from << " -> " << to;
    return m.empty() ? -1 : m[0];
  }
  static const MovementConflict* Conflict(int a, int b) {
    for (const auto& c : Logic().conflicts(a))
      if (c.other == b) return &c;
    return nullptr;
  }
  static ScenarioInfo Scenario() {
    auto s = LoadScenarioDir(dir_->path().string());
    EXPECT_TRUE(s.ok()) << s.status().ToString();
    return *s;
  }
  static TempDir* dir_;
  static std::shared_ptr<const JunctionLogic>* logic_;
};
TempDir* ShieldNet::dir_ = nullptr;
std::shared_ptr<const JunctionLogic>* ShieldNet::logic_ = nullptr;

TEST_F(ShieldNet, MovementsConflictAreasAndRightOfWay) {
  EXPECT_EQ(Logic().movements().size(), 12u);  // 4 arms x right, straight, left
  EXPECT_TRUE(Logic().unguarded().empty());
  const int ns = Move("NC", "CS"), we = Move("WC", "CE"), ws = Move("WC", "CS");
  const int nw = Move("NC", "CW"), es = Move("EC", "CS"), sn = Move("SC", "CN");
  // Crossing straights: foes, with a conflict area inside both movements;
  // the minor road (N-S) yields to the major one.
  const MovementConflict* c = Conflict(ns, we);
  ASSERT_NE(c, nullptr);
  EXPECT_TRUE(c->foe);
  EXPECT_TRUE(c->yields);
  EXPECT_FALSE(c->merge);
  EXPECT_GT(c->enter_m, 0.5);
  EXPECT_LT(c->leave_m, Logic().movements()[ns].length);
  EXPECT_LE(c->enter_m, c->leave_m);
  const MovementConflict* back = Conflict(we, ns);
  ASSERT_NE(back, nullptr);
  EXPECT_FALSE(back->yields);
  EXPECT_TRUE(Logic().AreFoes(ns, we));
  EXPECT_TRUE(Logic().movements()[we].has_priority);
  EXPECT_FALSE(Logic().movements()[ns].has_priority);
  // Two movements onto one lane: a merge, to the end of both.
  c = Conflict(ns, ws);
  ASSERT_NE(c, nullptr);
  EXPECT_TRUE(c->merge);
  EXPECT_NEAR(c->leave_m, Logic().movements()[ns].length, 1e-9);
  EXPECT_NE(Conflict(ns, es), nullptr);
  // Same entry lane: one queue, not a conflict. Opposite straights never meet.
  EXPECT_EQ(Conflict(ns, nw), nullptr);
  EXPECT_EQ(Conflict(ns, sn), nullptr);
  // Internal lanes map back to their movement.
  double offset = -1;
  EXPECT_EQ(Logic().MovementOfLane(Logic().movements()[ns].lanes[0], &offset), ns);
  EXPECT_EQ(offset, 0.0);
  EXPECT_EQ(Logic().MovementOfLane("NC_0", nullptr), -1);
  EXPECT_GT(Logic().EdgeLength("NC"), 150);
}

TEST_F(ShieldNet, CollisionKindsFromTheLanesOfBothVehicles) {
  const int ns = Move("NC", "CS"), we = Move("WC", "CE"), ws = Move("WC", "CS");
  const auto& m = Logic().movements();
  EXPECT_EQ(ClassifyCollision(&Logic(), "NC_0", "NC_0"), CollisionKind::kSameLane);
  EXPECT_EQ(ClassifyCollision(&Logic(), "CS_0", "NC_0"), CollisionKind::kSameLane);
  EXPECT_EQ(ClassifyCollision(&Logic(), m[ns].lanes[0], m[we].lanes[0]),
            CollisionKind::kJunctionFoe);
  EXPECT_EQ(ClassifyCollision(&Logic(), m[ns].lanes[0], m[ns].lanes[0]),
            CollisionKind::kJunctionSameMovement);
  // A merge just after the junction: one inside, one on the common exit lane.
  EXPECT_EQ(ClassifyCollision(&Logic(), m[ws].lanes[0], "CS_0"), CollisionKind::kSameLane);
  // Two movements whose shapes touch that SUMO does not list as foes: right
  // turns of opposite arms never meet, so take two that the logic does not
  // pair while their shapes are close enough (none on this clean junction):
  // the classifier says "non-foe" for any pair of distinct non-foe movements.
  const int nw = Move("NC", "CW"), se = Move("SC", "CE");
  ASSERT_FALSE(Logic().AreFoes(nw, se));
  EXPECT_EQ(ClassifyCollision(&Logic(), m[nw].lanes[0], m[se].lanes[0]),
            CollisionKind::kJunctionNonFoe);
  EXPECT_EQ(ClassifyCollision(&Logic(), ":nowhere_0_0", m[ns].lanes[0]),
            CollisionKind::kUnplaced);
  EXPECT_EQ(ClassifyCollision(&Logic(), "", "NC_0"), CollisionKind::kUnplaced);
  EXPECT_EQ(ClassifyCollision(nullptr, m[ns].lanes[0], m[we].lanes[0]), CollisionKind::kUnplaced);
}

TEST(ShieldMath, StoppingSpeedAndTimeToCover) {
  // v1 then braking 4 m/s^2 in 1 s steps: 8 -> 4 -> 0 covers 12 m.
  EXPECT_NEAR(Shield::MaxSpeedToStop(12.0, 0, 20, 4, 1), 8.0, 1e-6);
  EXPECT_NEAR(Shield::MaxSpeedToStop(0.0, 0, 20, 4, 1), 0.0, 1e-9);
  EXPECT_LT(Shield::MaxSpeedToStop(5.0, 6, 20, 4, 1), 0);  // cannot brake below 6 in one step
  EXPECT_NEAR(Shield::TimeToCover(20, 10, 0, 10), 2.0, 1e-9);
  EXPECT_NEAR(Shield::TimeToCover(8, 0, 4, 10), 2.0, 1e-9);   // 0.5 a t^2
  EXPECT_NEAR(Shield::TimeToCover(0, 3, 1, 10), 0.0, 1e-12);
  EXPECT_TRUE(std::isinf(Shield::TimeToCover(5, 0, 0, 10)));
}

// One vehicle on a lane at `from_end` metres before the lane's end.
ShieldVehicle On(const JunctionLogic& logic, const std::string& lane, double from_end,
                 double speed, bool rv, const std::vector<std::string>* route) {
  ShieldVehicle v;
  v.lane = lane;
  v.lane_pos = logic.LaneLength(lane) - from_end;
  v.speed = speed;
  v.max_speed = 13.89;
  v.acting_rv = rv;
  v.route = route;
  return v;
}

TEST_F(ShieldNet, StopsBeforeAFoeThatHasTheGapAndGoesWhenTheGapIsThere) {
  const std::vector<std::string> ns = {"NC", "CS"}, we = {"WC", "CE"};
  Shield shield(*logic_, ShieldConfig());
  std::vector<ShieldDecision> d;
  // The RV (minor road) and an HV (major road) both 15 m out at 10 m/s:
  // they would meet in the middle. The RV must be able to stop at its line.
  std::vector<ShieldVehicle> v = {On(Logic(), "NC_0", 15, 10, true, &ns),
                                  On(Logic(), "WC_0", 15, 10, false, &we)};
  shield.Plan(v, 1.0, &d);
  ASSERT_EQ(d.size(), 2u);
  EXPECT_TRUE(d[0].yielding);
  EXPECT_LT(d[0].cap, 10.0);
  EXPECT_GE(d[0].cap, 10.0 - 4.0 - 1e-9);  // never harder than the planned braking
  // Following the cap, the RV can still stop before the line.
  double covered = d[0].cap;
  for (double s = d[0].cap - 4.0; s > 0; s -= 4.0) covered += s;
  EXPECT_LE(covered, 15.0);
  // Farther out (40 m) it yields too, but may still drive on at full speed
  // this step: the cap binds only where the stopping distance needs it.
  v[0] = On(Logic(), "NC_0", 40, 10, true, &ns);
  v[1] = On(Logic(), "WC_0", 40, 10, false, &we);
  shield.Plan(v, 1.0, &d);
  EXPECT_TRUE(d[0].yielding);
  EXPECT_NEAR(d[0].cap, 13.89, 1e-9);
  v[0] = On(Logic(), "NC_0", 15, 10, true, &ns);
  EXPECT_FALSE(d[1].yielding);  // HVs are never limited
  EXPECT_TRUE(std::isinf(d[1].cap));
  // The HV far away (150 m at 10 m/s: 15 s): the RV goes.
  v[1] = On(Logic(), "WC_0", 150, 10, false, &we);
  shield.Plan(v, 1.0, &d);
  EXPECT_FALSE(d[0].yielding);
  EXPECT_TRUE(std::isinf(d[0].cap));
  // The HV already through the crossing: it goes too.
  v[1] = On(Logic(), "CE_0", 190, 10, false, &we);
  shield.Plan(v, 1.0, &d);
  EXPECT_FALSE(d[0].yielding);
  // Too close to stop (3 m out at 13 m/s): committed, not braked into the box.
  v[0] = On(Logic(), "NC_0", 3, 13, true, &ns);
  v[1] = On(Logic(), "WC_0", 30, 10, false, &we);
  shield.Plan(v, 1.0, &d);
  EXPECT_FALSE(d[0].yielding);
}

// Against a vehicle that can no longer stop before its crossing, an RV's own
// window opens at its earliest arrival (accelerating at `accel`), not at the
// gentle `commit_accel` it is assumed to go on with: the policy may drive it
// there that fast. Scanned over the RV's distance at 2 m/s, with an HV 3 m
// before its line at 13 m/s (committed) on the crossing road.
TEST_F(ShieldNet, AgainstAVehicleThatCannotStopTheRvsEarliestArrivalCounts) {
  const std::vector<std::string> ns = {"NC", "CS"}, we = {"WC", "CE"};
  const ShieldConfig cfg;
  Shield shield(*logic_, cfg);
  const MovementConflict* cf = Conflict(Move("NC", "CS"), Move("WC", "CE"));
  ASSERT_NE(cf, nullptr);
  const double hv_from_end = 3, hv_speed = 13;
  // When the HV has cleared the area (the shield's clearance estimate).
  const double hv_out = (hv_from_end + cf->other_leave_m + cfg.vehicle_length_m) / hv_speed;
  int yields_only_by_earliest = 0;
  for (double from_end = 1; from_end <= 60; from_end += 0.5) {
    std::vector<ShieldDecision> d;
    std::vector<ShieldVehicle> v = {On(Logic(), "NC_0", from_end, 2, true, &ns),
                                    On(Logic(), "WC_0", hv_from_end, hv_speed, false, &we)};
    shield.Plan(v, 1.0, &d);
    const double to_area = from_end + cf->enter_m;
    const double earliest = Shield::TimeToCover(to_area, 2, cfg.accel, 13.89);
    const double gentle = Shield::TimeToCover(to_area, 2, cfg.commit_accel, 13.89);
    if (earliest < hv_out + cfg.margin_s - 0.05) {
      // Close enough to meet it at full acceleration: held (where it can stop).
      if (from_end - cfg.stop_buffer_m > 0.5) {
        EXPECT_TRUE(d[0].yielding) << from_end << " m";
      }
      if (gentle >= hv_out + cfg.margin_s) ++yields_only_by_earliest;
    } else if (earliest > hv_out + cfg.margin_s + 0.05) {
      EXPECT_FALSE(d[0].yielding) << from_end << " m: it cannot be there before the HV is gone";
    }
  }
  // Distances where the gentle window alone would have let it go.
  EXPECT_GT(yields_only_by_earliest, 0);
}

TEST_F(ShieldNet, OfTwoRvsThatWouldMeetExactlyOneGoes) {
  const std::vector<std::string> ns = {"NC", "CS"}, we = {"WC", "CE"};
  Shield shield(*logic_, ShieldConfig());
  std::vector<ShieldDecision> d;
  std::vector<ShieldVehicle> v = {On(Logic(), "NC_0", 40, 10, true, &ns),
                                  On(Logic(), "WC_0", 40, 10, true, &we)};
  shield.Plan(v, 1.0, &d);
  EXPECT_NE(d[0].yielding, d[1].yielding);
  EXPECT_TRUE(d[0].yielding) << "the major road (W-E) has the right of way";
  // Both standing at their lines: still exactly one goes (no deadlock).
  v = {On(Logic(), "NC_0", 1, 0, true, &ns), On(Logic(), "WC_0", 1, 0, true, &we)};
  v[0].waiting_s = 30;  // the one waiting longer goes first... unless the other has priority
  shield.Plan(v, 1.0, &d);
  EXPECT_NE(d[0].yielding, d[1].yielding);
}

TEST_F(ShieldNet, KeepsAGapItCanStopInBehindTheVehicleAhead) {
  const std::vector<std::string> ns = {"NC", "CS"};
  const ShieldConfig cfg;
  Shield shield(*logic_, cfg);
  std::vector<ShieldDecision> d;
  // An RV at 13 m/s, 30 m behind (25 m bumper to bumper) a standing car on its lane.
  std::vector<ShieldVehicle> v = {On(Logic(), "NC_0", 150, 13, true, &ns),
                                  On(Logic(), "NC_0", 120, 0, false, &ns)};
  shield.Plan(v, 1.0, &d);
  EXPECT_TRUE(d[0].following);
  EXPECT_EQ(d[0].leader, 1);
  EXPECT_FALSE(d[0].yielding) << "no junction conflict";
  // The cap lets it stop (one step at the cap, then braking at decel) short of the car.
  EXPECT_LT(d[0].cap, 13.0);
  EXPECT_GE(d[0].cap, 13.0 - cfg.decel);
  double travel = 0;
  for (double s = d[0].cap; s > 0; s -= cfg.decel) travel += s;
  EXPECT_LE(travel, 25.0 - cfg.follow_buffer_m + 1e-6);
  EXPECT_GT(travel, 25.0 - cfg.follow_buffer_m - 13.0) << "not needlessly slow";
  // The same car 60 m ahead driving at 13 m/s: no cap from following.
  v[1] = On(Logic(), "NC_0", 90, 13, false, &ns);
  shield.Plan(v, 1.0, &d);
  EXPECT_FALSE(d[0].following);
  EXPECT_TRUE(std::isinf(d[0].cap));
  // The vehicle ahead is past the junction, standing at the start of the exit
  // lane: found through the RV's movement, and the RV is capped.
  v[0] = On(Logic(), "NC_0", 12, 13, true, &ns);
  v[1] = On(Logic(), "CS_0", Logic().LaneLength("CS_0") - 8, 0, false, nullptr);
  shield.Plan(v, 1.0, &d);
  EXPECT_FALSE(d[0].yielding) << "the exit lane has room";
  EXPECT_TRUE(d[0].following);
  EXPECT_EQ(d[0].leader, 1);
  EXPECT_LT(d[0].cap, 13.89) << "the gap binds";
  const double gap = 12 + Logic().movements()[Move("NC", "CS")].length + 8 - cfg.vehicle_length_m;
  travel = 0;
  for (double s = d[0].cap; s > 0; s -= cfg.decel) travel += s;
  EXPECT_LE(travel, gap - cfg.follow_buffer_m + 1e-6);
  // HVs get no limits.
  EXPECT_TRUE(std::isinf(d[1].cap));
}

TEST_F(ShieldNet, PerVehicleCacheGivesTheSameDecisions) {
  const std::vector<std::string> ns = {"NC", "CS"}, we = {"WC", "CE"}, sn = {"SC", "CN"};
  Shield cached(*logic_, ShieldConfig()), fresh(*logic_, ShieldConfig());
  std::vector<ShieldCache> caches(3);
  std::vector<ShieldDecision> dc, df;
  // Three steps of three vehicles moving on (a lane change of the cache's
  // lane too: the first moves into the junction).
  const double pos[3][3] = {{40, 30, 60}, {28, 20, 50}, {16, 10, 40}};
  for (int step = 0; step < 4; ++step) {
    std::vector<ShieldVehicle> v;
    if (step < 3) {
      v = {On(Logic(), "NC_0", pos[step][0], 10, true, &ns),
           On(Logic(), "WC_0", pos[step][1], 10, false, &we),
           On(Logic(), "SC_0", pos[step][2], 10, true, &sn)};
    } else {
      const int m = Move("NC", "CS");
      v = {On(Logic(), Logic().movements()[m].lanes[0], 2, 8, true, &ns),
           On(Logic(), "WC_0", 2, 10, false, &we), On(Logic(), "SC_0", 30, 10, true, &sn)};
    }
    std::vector<ShieldVehicle> w = v;
    for (int i = 0; i < 3; ++i) w[i].cache = &caches[i];
    fresh.Plan(v, 1.0, &df);
    cached.Plan(w, 1.0, &dc);
    ASSERT_EQ(dc.size(), df.size());
    for (size_t i = 0; i < dc.size(); ++i) {
      EXPECT_EQ(dc[i].cap, df[i].cap) << "step " << step << " vehicle " << i;
      EXPECT_EQ(dc[i].floor, df[i].floor) << "step " << step << " vehicle " << i;
      EXPECT_EQ(dc[i].yielding, df[i].yielding) << "step " << step << " vehicle " << i;
      EXPECT_EQ(dc[i].blocker, df[i].blocker) << "step " << step << " vehicle " << i;
    }
    EXPECT_EQ(caches[0].lane, v[0].lane);
  }
}

// Two 2-lane roads merging into one 2-lane road: each internal edge has two
// lanes, and a vehicle may change lanes on it.
TEST(ShieldSiblings, AMovementMergesWithWhatItsParallelMovementMergesWith) {
  TempDir dir;
  WriteText(dir.path() / "n.nod.xml", R"(<nodes>
  <node id="A" x="-200" y="40"/><node id="B" x="-200" y="-40"/>
  <node id="C" x="0" y="0" type="priority"/><node id="D" x="200" y="0"/>
</nodes>)");
  WriteText(dir.path() / "e.edg.xml", R"(<edges>
  <edge id="AC" from="A" to="C" numLanes="2" speed="13.89" priority="2"/>
  <edge id="BC" from="B" to="C" numLanes="2" speed="13.89" priority="1"/>
  <edge id="CD" from="C" to="D" numLanes="2" speed="13.89"/>
</edges>)");
  ASSERT_TRUE(testing::RunNetconvert(
      dir.path(), "--node-files n.nod.xml --edge-files e.edg.xml -o merge.net.xml"));
  auto l = JunctionLogic::Read((dir.path() / "merge.net.xml").string(), JunctionLogicConfig());
  ASSERT_TRUE(l.ok()) << l.status().ToString();
  const JunctionLogic& logic = **l;
  auto edge_of = [](const std::string& lane) { return lane.substr(0, lane.rfind('_')); };
  auto conflict = [&](int a, int b) -> const MovementConflict* {
    for (const auto& c : logic.conflicts(a))
      if (c.other == b) return &c;
    return nullptr;
  };
  int pairs = 0;
  const int n = static_cast<int>(logic.movements().size());
  for (int a = 0; a < n; ++a) {
    for (int s = 0; s < n; ++s) {
      const Movement& ma = logic.movements()[a];
      const Movement& ms = logic.movements()[s];
      if (a == s || ma.from_lane == ms.from_lane) continue;
      if (edge_of(ma.lanes[0]) != edge_of(ms.lanes[0])) continue;  // not parallel
      for (const auto& c : logic.conflicts(s)) {
        if (!c.merge || c.other == a || logic.movements()[c.other].from_lane == ma.from_lane)
          continue;
        ++pairs;
        EXPECT_NE(conflict(a, c.other), nullptr)
            << ma.from_lane << " may change onto " << ms.from_lane << "'s movement, which merges with "
            << logic.movements()[c.other].from_lane;
        EXPECT_NE(conflict(c.other, a), nullptr) << "both sides see it";
      }
    }
  }
  EXPECT_GT(pairs, 0) << "the net has parallel movements with merges";

  // Merging from behind: e inside AC->CD 2 m before its end; h on BC->CD.
  auto on = [&](const std::string& from_lane, double dist) {
    const std::vector<int>& ms = logic.FromLane(from_lane, "CD");
    EXPECT_FALSE(ms.empty()) << from_lane;
    ShieldCrossing c;
    c.movements = ms.data();
    c.count = 1;
    c.dist = dist;
    return std::vector<ShieldCrossing>{c};
  };
  const int ac = logic.FromLane("AC_0", "CD")[0];
  const double len = logic.movements()[ac].length;
  const std::vector<ShieldCrossing> e = on("AC_0", -(len - 2));
  // h inside its movement near the start, onto the same lane: behind.
  const int bc0 = logic.FromLane("BC_0", "CD")[0];
  ASSERT_EQ(logic.movements()[bc0].to_lane, logic.movements()[ac].to_lane);
  EXPECT_TRUE(Shield::MergesFromBehind(logic, e, on("BC_0", -1)));
  EXPECT_TRUE(Shield::MergesFromBehind(logic, e, on("BC_0", 10))) << "still on its approach";
  // h nearer the exit lane than e: not behind.
  EXPECT_FALSE(Shield::MergesFromBehind(logic, e, on("BC_0", -(logic.movements()[bc0].length - 1))));
  // h onto the other lane: not behind.
  if (logic.movements()[logic.FromLane("BC_1", "CD")[0]].to_lane != logic.movements()[ac].to_lane) {
    EXPECT_FALSE(Shield::MergesFromBehind(logic, e, on("BC_1", -1)));
  }
  // e not inside yet: the rule does not apply.
  EXPECT_FALSE(Shield::MergesFromBehind(logic, on("AC_0", 5), on("BC_0", -1)));
}

TEST_F(ShieldNet, AFullExitLaneHoldsTheRvBeforeTheJunction) {
  const std::vector<std::string> ns = {"NC", "CS"};
  Shield shield(*logic_, ShieldConfig());
  std::vector<ShieldDecision> d;
  std::vector<ShieldVehicle> v = {On(Logic(), "NC_0", 30, 8, true, &ns),
                                  On(Logic(), "CS_0", Logic().LaneLength("CS_0") - 2, 0, false,
                                     nullptr)};
  shield.Plan(v, 1.0, &d);
  EXPECT_TRUE(d[0].yielding);
  v[1].lane_pos = 40;  // room now
  shield.Plan(v, 1.0, &d);
  EXPECT_FALSE(d[0].yielding);
}

// The Env's plumbing: scripted collisions placed by kind and by who, and the
// shield's applied action in the transitions.
TEST_F(ShieldNet, EnvCountsCollisionsByKindAndByWho) {
  const int ns = Move("NC", "CS"), we = Move("WC", "CE");
  const auto& m = Logic().movements();
  testing::FakeSimulator sim;
  auto veh = [](const std::string& id, const std::string& lane, double pos) {
    VehicleState v = testing::V(id, 0, 0, 5);
    v.lane = lane;
    v.lane_pos = pos;
    return v;
  };
  testing::Frame f1;
  f1.events.departed = {"a", "b", "c", "d", "e", "f"};
  f1.vehicles = {veh("a", "NC_0", 10), veh("b", "NC_0", 20), veh("c", m[ns].lanes[0], 3),
                 veh("d", m[we].lanes[0], 4), veh("e", "CS_0", 1), veh("f", "CS_0", 9)};
  testing::Frame f2 = f1;
  f2.events.departed.clear();
  f2.events.collisions = {{"a", "b", "collision", "NC_0"},
                          {"c", "d", "junction", m[ns].lanes[0]},
                          {"f", "e", "collision", "CS_0"}};
  sim.frames = {f1, f2};
  ScenarioInfo s = Scenario();
  EnvConfig config;
  Env env(&sim, config);
  EpisodeSpec spec;
  spec.penetration = 0;  // every vehicle an HV
  spec.max_steps = 2;
  ASSERT_TRUE(env.Reset(s, spec).ok());
  ASSERT_TRUE(env.Step(testing::Actions(0, 0), nullptr).ok());
  ASSERT_TRUE(env.Step(testing::Actions(env.rv_count(), 0), nullptr).ok());
  const auto metrics = env.Metrics();
  EXPECT_EQ(metrics.collisions(), 3u);
  EXPECT_EQ(metrics.collisions_same_lane(), 2u);
  EXPECT_EQ(metrics.collisions_junction_foe(), 1u);
  EXPECT_EQ(metrics.collisions_junction_same_movement() + metrics.collisions_junction_non_foe() +
                metrics.collisions_unplaced(),
            0u);
  EXPECT_EQ(metrics.collisions_hv_hv(), 3u);
  EXPECT_EQ(metrics.collisions_rv_rv() + metrics.collisions_rv_hv(), 0u);
  EXPECT_EQ(metrics.rv_collisions_per_1000(), 0.0);
  EXPECT_EQ(metrics.safety(), "off");
  EXPECT_FALSE(sim.read_lanes) << "lanes are read only for the shield";

  // The same collisions among RVs: every one RV-involved, RVs the colliders.
  Env rv_env(&sim, config);
  spec.penetration = 1;
  ASSERT_TRUE(rv_env.Reset(s, spec).ok());
  ASSERT_TRUE(rv_env.Step(testing::Actions(0, 0), nullptr).ok());
  ASSERT_TRUE(rv_env.Step(testing::Actions(rv_env.rv_count(), 0), nullptr).ok());
  const auto rv_metrics = rv_env.Metrics();
  EXPECT_EQ(rv_metrics.collisions_rv_rv(), 3u);
  EXPECT_EQ(rv_metrics.collisions_rv_collider(), 3u);
  EXPECT_NEAR(rv_metrics.rv_collisions_per_1000(), 500.0, 1e-9);  // 3 of 6 departed
}

TEST_F(ShieldNet, EnvAppliesTheShieldAndEmitsTheAppliedAction) {
  const std::vector<std::string> ns = {"NC", "CS"}, we = {"WC", "CE"};
  testing::FakeSimulator sim;
  sim.routes = {{"rv", ns}, {"hv", we}};
  auto veh = [&](const std::string& id, const std::string& lane, double from_end) {
    VehicleState v = testing::V(id, 0, 0, 10);
    v.lane = lane;
    v.lane_pos = Logic().LaneLength(lane) - from_end;
    return v;
  };
  testing::Frame f1;
  f1.events.departed = {"rv", "hv"};
  f1.vehicles = {veh("rv", "NC_0", 15), veh("hv", "WC_0", 15)};
  testing::Frame f2 = f1;
  f2.events.departed.clear();
  sim.frames = {f1, f2, f2};
  EnvConfig config;
  config.safety = SafetyMode::kShield;
  Env env(&sim, config);
  EpisodeSpec spec;
  spec.penetration = 1;
  spec.max_steps = 3;
  ScenarioInfo s = Scenario();
  ASSERT_TRUE(env.Reset(s, spec).ok());
  EXPECT_TRUE(sim.read_lanes);
  ASSERT_TRUE(env.Step(testing::Actions(0, 0), nullptr).ok());
  ASSERT_EQ(env.rv_count(), 2);  // both RVs: the W-E one has the right of way
  mtc::v1::TransitionBatch out;
  ASSERT_TRUE(env.Step(testing::Actions(2, 10.0f), &out).ok());
  // rv (minor road) was capped below 10 + 10; hv (major road) drove on.
  EXPECT_LT(sim.speeds["rv"], 10.0);
  EXPECT_NEAR(sim.speeds["hv"], 13.89, 1e-9);
  EXPECT_LT(env.applied_actions()(0, 0), 0.0f);
  EXPECT_EQ(env.applied_actions()(0, 1), 10.0f);
  ASSERT_EQ(out.action_size(), 2);
  EXPECT_FLOAT_EQ(out.action(0), env.applied_actions()(0, 0));
  EXPECT_FLOAT_EQ(out.action(1), 10.0f);
  const auto metrics = env.Metrics();
  EXPECT_EQ(metrics.safety(), "shield");
  EXPECT_EQ(metrics.shield_interventions(), 1u);
  EXPECT_EQ(metrics.shield_unguarded_size(), 0);
}

TEST(ShieldConfigTest, MarginAndNamesAreChecked) {
  mtc::v1::EnvConfig p;
  p.set_safety("shield");
  p.set_shield_margin_s(1.5);
  auto c = EnvConfigFromProto(p);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_EQ(c->safety, SafetyMode::kShield);
  EXPECT_DOUBLE_EQ(c->shield.margin_s, 1.5);
  EXPECT_DOUBLE_EQ(c->shield.merge_margin_s, 3.0);
  for (double bad : {-0.1, std::nan(""), static_cast<double>(INFINITY)}) {
    p.set_shield_margin_s(bad);
    auto r = EnvConfigFromProto(p);
    ASSERT_FALSE(r.ok()) << bad;
    EXPECT_NE(r.status().message().find("shield_margin_s"), std::string::npos);
  }
  p.clear_shield_margin_s();
  p.set_safety("helmet");
  auto r = EnvConfigFromProto(p);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("env.safety"), std::string::npos);
  EXPECT_NE(r.status().message().find("helmet"), std::string::npos);
}

TEST(ShieldConfigTest, APolicyRunsWithTheLayerItWasTrainedWith) {
  TempDir dir;
  nn::Mlp actor({60, 8, 2});
  std::mt19937_64 rng(3);
  actor.InitUniform(&rng);
  auto w = nn::ToPolicyWeights(actor, 1, 10.0f, 60, 1);
  w.set_rules("mtc");
  w.set_observation("paper");
  w.set_safety("shield");
  const std::string path = (dir.path() / "shielded.pb").string();
  ASSERT_TRUE(nn::SavePolicyFile(path, w).ok());
  EvalRequest r;
  r.method = "policy";
  r.policy_ref = path;
  auto s = PrepareEval(&r, mtc::v1::EnvConfig(), true);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s->env.safety, SafetyMode::kShield);
  mtc::v1::EnvConfig off;
  off.set_safety("off");
  r.policy_ref = path;
  s = PrepareEval(&r, off, true);
  ASSERT_FALSE(s.ok());
  for (const char* part : {"safety", "'shield'", "'off'", "shielded.pb"})
    EXPECT_NE(s.status().message().find(part), std::string::npos) << s.status().ToString();
  // An ablation may force the other layer (mtc-worker rollout --force-safety).
  r.policy_ref = path;
  r.force_safety = "off";
  s = PrepareEval(&r, mtc::v1::EnvConfig(), true);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s->env.safety, SafetyMode::kOff);
  r.force_safety.clear();
  // A file that records no layer was trained without one.
  w.clear_safety();
  ASSERT_TRUE(nn::SavePolicyFile(path, w).ok());
  mtc::v1::EnvConfig on;
  on.set_safety("shield");
  r.policy_ref = path;
  s = PrepareEval(&r, on, true);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.status().message().find("'off'"), std::string::npos);
  // The shielded baseline always runs it.
  EvalRequest b;
  b.method = "shielded-full-throttle";
  s = PrepareEval(&b, mtc::v1::EnvConfig(), true);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s->env.safety, SafetyMode::kShield);
}

// Whole episodes on libsumo: crossing flows at 600 veh/h per arm, every
// vehicle an RV at full throttle; the shield removes the crossing crashes.
TEST_F(ShieldNet, ShieldedFullThrottleOnSumoAvoidsTheCrashesOfFullThrottle) {
  LibsumoSimulator sim;
  ScenarioInfo s = Scenario();
  EvalRequest plain;
  plain.method = "full-throttle";
  plain.penetration = 1;
  plain.seed = 1;
  plain.steps = 400;
  EvalRequest shielded = plain;
  shielded.method = "shielded-full-throttle";
  ConstantActions throttle(10.0f);
  const auto a = RunEvalEpisode(&sim, EnvConfig(), s, plain, &throttle);
  const auto b = RunEvalEpisode(&sim, EnvConfig(), s, shielded, &throttle);
  ASSERT_FALSE(a.failed()) << a.error();
  ASSERT_FALSE(b.failed()) << b.error();
  EXPECT_EQ(a.safety(), "off");
  EXPECT_EQ(b.safety(), "shield");
  EXPECT_GT(a.collisions(), 0u);
  EXPECT_GT(a.collisions_junction_foe(), 0u) << a.ShortDebugString();
  EXPECT_EQ(a.collisions(), a.collisions_same_lane() + a.collisions_junction_foe() +
                                a.collisions_junction_same_movement() +
                                a.collisions_junction_non_foe() + a.collisions_unplaced());
  EXPECT_EQ(a.collisions(), a.collisions_rv_rv() + a.collisions_rv_hv() + a.collisions_hv_hv());
  EXPECT_EQ(b.collisions(), 0u) << b.ShortDebugString();
  EXPECT_GT(b.shield_interventions(), 0u);
  EXPECT_GT(b.arrived(), a.arrived() / 2) << "the shield holds RVs, it does not jam them";
}

}  // namespace
}  // namespace mtc::worker
