// Safe model selection of a train job's periodic evaluations (README
// "Periodic evaluation"): each snapshot's "all" row against TL's on the same
// scenarios. Pure functions; thread-safe.
#pragma once

#include "mtc/v1/eval.pb.h"

namespace mtc::server {

// Safe model selection of periodic evaluations: tier 2 beats TL on all three
// (collisions per 1000 at most TL's, wait at most TL's, throughput at least
// TL's), tier 1 is as safe as TL, tier 0 is neither (or TL is not measured).
inline int SnapshotTier(const mtc::v1::EvalRow& row, const mtc::v1::EvalRow* tl) {
  if (tl == nullptr || row.collisions_per_1000() > tl->collisions_per_1000()) return 0;
  if (row.avg_wait_s() <= tl->avg_wait_s() && row.throughput_rate_e3() >= tl->throughput_rate_e3())
    return 2;
  return 1;
}

// Whether `row` (of `tier`) replaces the best so far: a higher tier wins; in
// tiers 1 and 2 the higher throughput (ties: lower wait), in tier 0 the fewer
// collisions.
inline bool BetterSnapshot(int tier, const mtc::v1::EvalRow& row, bool has_best, int best_tier,
                    double best_thr, double best_wait, double best_coll) {
  if (!has_best || tier > best_tier) return true;
  if (tier < best_tier) return false;
  if (tier == 0) return row.collisions_per_1000() < best_coll;
  return row.throughput_rate_e3() > best_thr ||
         (row.throughput_rate_e3() == best_thr && row.avg_wait_s() < best_wait);
}

}  // namespace mtc::server
