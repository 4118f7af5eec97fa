// The global reward shared by all RVs, R = α·R_throughput + β·R_collision +
// γ·R_wait (paper eq. 2, ARCHITECTURE.md "Environment"). Each term lies in
// [-1, 1]:
//  - R_throughput = min(1, passed / throughput_norm), in [0, 1]: `passed` is
//    the number of vehicles that left the control zone this step (crossed its
//    boundary outwards or arrived from inside it, collisions excluded);
//    throughput_norm is the count that earns the full term (default 3
//    vehicles per step: about three lanes discharging at saturation flow with
//    1 s steps).
//  - R_collision = 1 when no vehicle collided this step, else
//    -min(1, collided / collision_norm), where `collided` counts the vehicles
//    newly involved in collisions this step (paper: "number of vehicles that
//    have experienced collisions"); collision_norm default 2, so one collision
//    (two vehicles) gives -1.
//  - R_wait = 1 when W_l <= W <= W_h, else -min(1, |W - W_m| / W_m) with
//    W_m = (W_l + W_h) / 2 (the paper's formula, clipped at -1), W the mean
//    current waiting time of the vehicles in the network (0 when empty).
//    As in the paper, W below W_l is penalized too.
#pragma once

namespace mtc::worker {

struct RewardConfig {
  double alpha = 1.0;         // throughput weight
  double beta = 2.0;          // collision weight
  double gamma = 5.0;         // wait weight
  double wait_low_s = 20.0;   // W_l
  double wait_high_s = 30.0;  // W_h
  double throughput_norm = 3.0;
  double collision_norm = 2.0;
};

struct RewardTerms {
  double throughput = 0, collision = 0, wait = 0;
  double total = 0;
};

// Pure and thread-safe.
double ThroughputTerm(const RewardConfig& c, int passed);
double CollisionTerm(const RewardConfig& c, int collided_vehicles);
double WaitTerm(const RewardConfig& c, double mean_wait_s);
RewardTerms ComputeReward(const RewardConfig& c, int passed, int collided_vehicles,
                          double mean_wait_s);

}  // namespace mtc::worker
