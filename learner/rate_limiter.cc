#include "learner/rate_limiter.h"

#include <algorithm>
#include <cmath>

namespace mtc::learner {

SampleToInsertLimiter::SampleToInsertLimiter(double samples_per_insert, uint64_t min_size,
                                             double tolerance)
    : spi_(samples_per_insert), min_size_(min_size), tolerance_(std::max(0.0, tolerance)) {}

uint64_t SampleToInsertLimiter::InsertAllowance(uint64_t n) const {
  if (spi_ <= 0) return n;
  const double max_diff = spi_ * static_cast<double>(min_size_) + tolerance_;
  // Largest total insert count k with k * S - sampled <= max_diff.
  const double by_ratio = std::floor((max_diff + static_cast<double>(sampled_)) / spi_);
  const double limit = std::max(by_ratio, static_cast<double>(min_size_));
  const double room = limit - static_cast<double>(inserted_);
  if (room <= 0) return 0;
  return std::min<uint64_t>(n, static_cast<uint64_t>(room));
}

bool SampleToInsertLimiter::CanSample(uint64_t n) const {
  if (inserted_ < min_size_) return false;
  if (spi_ <= 0) return true;
  const double min_diff = spi_ * static_cast<double>(min_size_) - tolerance_;
  const double diff = static_cast<double>(inserted_) * spi_ - static_cast<double>(sampled_);
  return diff - static_cast<double>(n) >= min_diff;
}

}  // namespace mtc::learner
