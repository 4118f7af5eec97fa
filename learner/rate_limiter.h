// Samples-per-insert limiter with a tolerance band (the semantics of
// Reverb's SampleToInsertRatio). With S = samples_per_insert and
// diff = inserted * S - sampled (counting transitions, not batches):
// - inserts are allowed while inserted <= min_size or diff <= S*min_size + tolerance;
// - samples are allowed once inserted >= min_size and diff - n >= S*min_size - tolerance.
// So the learner neither trains far past its data (starving: it waits for
// inserts) nor lets inserts run far ahead of training (flooded: the caller's
// flood policy blocks the sender or drops and counts). S <= 0 disables the
// ratio; only min_size applies. tolerance >= S + batch keeps the band wide
// enough that one of the two is always allowed (checked by the caller's
// config validation). Counters are per process: a resumed learner refills
// its replay. Not thread-safe.
#pragma once

#include <cstdint>

namespace mtc::learner {

class SampleToInsertLimiter {
 public:
  SampleToInsertLimiter(double samples_per_insert, uint64_t min_size, double tolerance);

  // How many of `n` transitions may be inserted now (0..n).
  uint64_t InsertAllowance(uint64_t n) const;
  // Whether a batch of n samples may be drawn now.
  bool CanSample(uint64_t n) const;
  void Inserted(uint64_t n) { inserted_ += n; }
  void Sampled(uint64_t n) { sampled_ += n; }

  uint64_t inserted() const { return inserted_; }
  uint64_t sampled() const { return sampled_; }
  bool enabled() const { return spi_ > 0; }
  double samples_per_insert() const { return spi_; }

 private:
  double spi_;
  uint64_t min_size_;
  double tolerance_;
  uint64_t inserted_ = 0, sampled_ = 0;
};

}  // namespace mtc::learner
