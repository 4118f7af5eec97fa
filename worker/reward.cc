#include "worker/reward.h"

#include <algorithm>
#include <cmath>

namespace mtc::worker {

double ThroughputTerm(const RewardConfig& c, int passed) {
  if (passed <= 0 || c.throughput_norm <= 0) return 0.0;
  return std::min(1.0, passed / c.throughput_norm);
}

double CollisionTerm(const RewardConfig& c, int collided_vehicles) {
  if (collided_vehicles < 1) return 1.0;
  return -std::min(1.0, collided_vehicles / std::max(1e-9, c.collision_norm));
}

double WaitTerm(const RewardConfig& c, double w) {
  if (w >= c.wait_low_s && w <= c.wait_high_s) return 1.0;
  const double mid = 0.5 * (c.wait_low_s + c.wait_high_s);
  if (mid <= 0) return -1.0;
  return -std::min(1.0, std::abs(w - mid) / mid);
}

RewardTerms ComputeReward(const RewardConfig& c, int passed, int collided_vehicles,
                          double mean_wait_s) {
  RewardTerms t;
  t.throughput = ThroughputTerm(c, passed);
  t.collision = CollisionTerm(c, collided_vehicles);
  t.wait = WaitTerm(c, mean_wait_s);
  t.total = c.alpha * t.throughput + c.beta * t.collision + c.gamma * t.wait;
  return t;
}

}  // namespace mtc::worker
