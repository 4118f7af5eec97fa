// Sum-tree, prioritized replay and samples-per-insert limiter.
#include "learner/replay.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <random>

#include "learner/rate_limiter.h"

namespace mtc::learner {
namespace {

TEST(SumTreeTest, TotalsAndFindFollowPrefixSums) {
  SumTree t(5);  // not a power of two
  const double p[5] = {1, 0, 3, 2, 4};
  for (int i = 0; i < 5; ++i) t.Set(i, p[i]);
  EXPECT_DOUBLE_EQ(t.Total(), 10);
  EXPECT_EQ(t.Find(0.0), 0u);
  EXPECT_EQ(t.Find(0.999), 0u);
  EXPECT_EQ(t.Find(1.0), 2u);  // leaf 1 has priority 0: never found
  EXPECT_EQ(t.Find(3.999), 2u);
  EXPECT_EQ(t.Find(4.0), 3u);
  EXPECT_EQ(t.Find(6.0), 4u);
  EXPECT_EQ(t.Find(9.9999), 4u);
  EXPECT_EQ(t.Find(1e9), 4u);  // clamped
  t.Set(2, 0.5);
  EXPECT_DOUBLE_EQ(t.Total(), 7.5);
  EXPECT_EQ(t.Find(1.2), 2u);
  EXPECT_EQ(t.Find(1.6), 3u);
}

TEST(SumTreeTest, ManyUpdatesDoNotDrift) {
  SumTree t(1000);
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<double> ref(1000, 0);
  for (int k = 0; k < 100000; ++k) {
    size_t i = rng() % 1000;
    ref[i] = u(rng);
    t.Set(i, ref[i]);
  }
  double sum = 0;
  for (double r : ref) sum += r;
  EXPECT_NEAR(t.Total(), sum, 1e-9);
}

PrioritizedReplay FilledReplay(int n, float alpha) {
  PrioritizedReplay r(static_cast<size_t>(n), 2, 1, alpha, 1e-6f);
  for (int i = 0; i < n; ++i) {
    float obs[2] = {static_cast<float>(i), 0}, act[1] = {0}, next[2] = {0, 0};
    r.Insert(obs, act, static_cast<float>(i), next, i % 2 == 0);
  }
  return r;
}

TEST(PrioritizedReplayTest, SamplingProportionsFollowPriorityToTheAlpha) {
  const int n = 4;
  PrioritizedReplay r = FilledReplay(n, 0.5f);
  // |td| = 0, 1, 4, 9 -> p = (td + eps)^0.5 ~ 0, 1, 2, 3 -> P = 0, 1/6, 2/6, 3/6.
  Eigen::VectorXf td(4);
  td << 0, 1, 4, 9;
  r.UpdatePriorities({0, 1, 2, 3}, td);
  EXPECT_NEAR(r.Probability(3), 0.5, 1e-3);
  std::mt19937_64 rng(2);
  Batch b;
  std::vector<uint32_t> idx;
  std::map<uint32_t, int> counts;
  const int rounds = 3000, bs = 32;
  for (int k = 0; k < rounds; ++k) {
    r.Sample(bs, 0.4f, &rng, &b, &idx);
    for (uint32_t i : idx) ++counts[i];
    for (int j = 0; j < bs; ++j)
      ASSERT_EQ(b.obs(0, j), static_cast<float>(idx[j]));  // rows match slots
  }
  const double total = rounds * bs;
  EXPECT_LT(counts[0] / total, 1e-3);
  EXPECT_NEAR(counts[1] / total, 1.0 / 6, 0.01);
  EXPECT_NEAR(counts[2] / total, 2.0 / 6, 0.01);
  EXPECT_NEAR(counts[3] / total, 3.0 / 6, 0.01);
}

TEST(PrioritizedReplayTest, ImportanceWeightsAreNormalizedInverseProbabilities) {
  PrioritizedReplay r = FilledReplay(3, 1.0f);
  Eigen::VectorXf td(3);
  td << 1, 2, 5;  // P = 1/8, 2/8, 5/8
  r.UpdatePriorities({0, 1, 2}, td);
  std::mt19937_64 rng(3);
  Batch b;
  std::vector<uint32_t> idx;
  const float beta = 0.7f;
  bool saw_all = false;
  for (int k = 0; k < 50 && !saw_all; ++k) {
    r.Sample(16, beta, &rng, &b, &idx);
    std::map<uint32_t, float> w;
    for (int j = 0; j < 16; ++j) w[idx[j]] = b.weight[j];
    float max_w = b.weight.maxCoeff();
    EXPECT_FLOAT_EQ(max_w, 1.0f);
    if (w.size() == 3) {
      saw_all = true;
      // w_i / w_0 = (P_i / P_0)^-beta
      EXPECT_NEAR(w[1] / w[0], std::pow(2.0, -beta), 1e-5);
      EXPECT_NEAR(w[2] / w[0], std::pow(5.0, -beta), 1e-5);
      EXPECT_FLOAT_EQ(w[0], 1.0f);
    }
  }
  EXPECT_TRUE(saw_all);
}

TEST(PrioritizedReplayTest, NewItemsGetMaxPriorityAndOldestIsOverwritten) {
  PrioritizedReplay r = FilledReplay(4, 0.5f);
  Eigen::VectorXf td(2);
  td << 15, 0;
  r.UpdatePriorities({1, 2}, td);
  const double max_p = std::pow(15.0 + 1e-6, 0.5);
  EXPECT_NEAR(r.max_priority(), max_p, 1e-5);
  float obs[2] = {100, 0}, act[1] = {0}, next[2] = {0, 0};
  r.Insert(obs, act, 1, next, false);  // overwrites slot 0 (the oldest)
  EXPECT_EQ(r.size(), 4u);
  std::mt19937_64 rng(4);
  Batch b;
  std::vector<uint32_t> idx;
  r.Sample(64, 1.0f, &rng, &b, &idx);
  bool saw_new = false;
  for (int j = 0; j < 64; ++j) {
    if (idx[j] == 0) {
      EXPECT_EQ(b.obs(0, j), 100.0f);
      EXPECT_EQ(b.done[j], 0.0f);
      saw_new = true;
    }
  }
  EXPECT_TRUE(saw_new);
  EXPECT_NEAR(r.Probability(0) / r.Probability(1), 1.0, 1e-6);
}

TEST(SampleToInsertLimiterTest, BlocksSamplingUntilMinSizeThenKeepsRatioInBand) {
  // S = 4 samples per insert, min size 100, tolerance 300 samples.
  SampleToInsertLimiter l(4.0, 100, 300);
  EXPECT_FALSE(l.CanSample(32));
  EXPECT_EQ(l.InsertAllowance(1000), 100u + 75u);  // min size, then (400+300)/4 = 175 total
  l.Inserted(100);
  EXPECT_TRUE(l.CanSample(32));
  l.Inserted(75);
  EXPECT_EQ(l.InsertAllowance(10), 0u);  // flooded: diff = 700 = 400 + 300
  l.Sampled(32);
  EXPECT_EQ(l.InsertAllowance(10), 8u);  // 32 samples buy 8 inserts
  // Starving: sample until the diff hits the lower edge (400 - 300 = 100).
  uint64_t batches = 0;
  while (l.CanSample(32)) {
    l.Sampled(32);
    ++batches;
  }
  const double diff = 175 * 4.0 - static_cast<double>(l.sampled());
  EXPECT_GE(diff, 100 - 32);
  EXPECT_LT(diff - 32, 100);
  EXPECT_GT(batches, 10u);
  EXPECT_GT(l.InsertAllowance(1000), 0u);  // and inserts are welcome again
}

TEST(SampleToInsertLimiterTest, DisabledRatioOnlyGatesMinSize) {
  SampleToInsertLimiter l(-1, 10, 0);
  EXPECT_EQ(l.InsertAllowance(12345), 12345u);
  EXPECT_FALSE(l.CanSample(1));
  l.Inserted(10);
  for (int i = 0; i < 1000; ++i) l.Sampled(256);
  EXPECT_TRUE(l.CanSample(256));
}

TEST(SampleToInsertLimiterTest, NeverDeadlocksWithValidTolerance) {
  // tolerance >= S + batch: at every point one of insert / sample is allowed.
  for (double spi : {0.5, 1.0, 8.0, 32.0}) {
    const uint64_t batch = 64;
    SampleToInsertLimiter l(spi, 200, spi + batch);
    std::mt19937_64 rng(5);
    for (int step = 0; step < 20000; ++step) {
      bool can_insert = l.InsertAllowance(1) > 0, can_sample = l.CanSample(batch);
      ASSERT_TRUE(can_insert || can_sample) << "spi " << spi << " step " << step;
      if (can_sample && (!can_insert || rng() % 2)) {
        l.Sampled(batch);
      } else {
        l.Inserted(l.InsertAllowance(1 + rng() % 50));
      }
    }
  }
}

}  // namespace
}  // namespace mtc::learner
