#include "worker/reward.h"

#include <gtest/gtest.h>

namespace mtc::worker {
namespace {

TEST(RewardTest, ThroughputNormalizedToUnit) {
  RewardConfig c;
  EXPECT_DOUBLE_EQ(ThroughputTerm(c, 0), 0.0);
  EXPECT_DOUBLE_EQ(ThroughputTerm(c, 1), 1.0 / 3);
  EXPECT_DOUBLE_EQ(ThroughputTerm(c, 3), 1.0);
  EXPECT_DOUBLE_EQ(ThroughputTerm(c, 10), 1.0);
  c.throughput_norm = 5;
  EXPECT_DOUBLE_EQ(ThroughputTerm(c, 2), 0.4);
}

TEST(RewardTest, CollisionTerm) {
  RewardConfig c;
  EXPECT_DOUBLE_EQ(CollisionTerm(c, 0), 1.0);
  EXPECT_DOUBLE_EQ(CollisionTerm(c, 1), -0.5);
  EXPECT_DOUBLE_EQ(CollisionTerm(c, 2), -1.0);
  EXPECT_DOUBLE_EQ(CollisionTerm(c, 7), -1.0);
  c.collision_norm = 10;
  EXPECT_DOUBLE_EQ(CollisionTerm(c, 4), -0.4);
}

TEST(RewardTest, WaitTermFollowsThePaper) {
  RewardConfig c;  // W_l 20, W_h 30, midpoint 25
  EXPECT_DOUBLE_EQ(WaitTerm(c, 20), 1.0);
  EXPECT_DOUBLE_EQ(WaitTerm(c, 25), 1.0);
  EXPECT_DOUBLE_EQ(WaitTerm(c, 30), 1.0);
  EXPECT_DOUBLE_EQ(WaitTerm(c, 35), -10.0 / 25);
  EXPECT_DOUBLE_EQ(WaitTerm(c, 10), -15.0 / 25);
  EXPECT_DOUBLE_EQ(WaitTerm(c, 0), -1.0);
  EXPECT_DOUBLE_EQ(WaitTerm(c, 50), -1.0);
  EXPECT_DOUBLE_EQ(WaitTerm(c, 500), -1.0);  // clipped
  c.wait_low_s = 2;
  c.wait_high_s = 4;
  EXPECT_DOUBLE_EQ(WaitTerm(c, 3.5), 1.0);
  EXPECT_DOUBLE_EQ(WaitTerm(c, 4.5), -1.5 / 3);
}

TEST(RewardTest, WeightedSum) {
  RewardConfig c;  // 1, 2, 5
  RewardTerms t = ComputeReward(c, 3, 0, 25);
  EXPECT_DOUBLE_EQ(t.total, 1 + 2 + 5);
  t = ComputeReward(c, 0, 2, 0);
  EXPECT_DOUBLE_EQ(t.throughput, 0);
  EXPECT_DOUBLE_EQ(t.collision, -1);
  EXPECT_DOUBLE_EQ(t.wait, -1);
  EXPECT_DOUBLE_EQ(t.total, -2 - 5);
  c.alpha = 0.5;
  c.beta = 0;
  c.gamma = 1;
  t = ComputeReward(c, 3, 2, 35);
  EXPECT_DOUBLE_EQ(t.total, 0.5 - 0.4);
}

}  // namespace
}  // namespace mtc::worker
