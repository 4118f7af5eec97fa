// Observation layouts by name, for the processes that must agree on a
// policy's input size without the worker's code (the learner sizes its
// networks from TrainSpec.env.observation). The worker's ObservationDim
// (worker/env.h) computes the same sizes from its builders; a test checks
// that the two agree.
#pragma once

#include <string>

namespace mtc {

// 60 for "paper" (or empty), 88 for "conflict", -1 for an unknown name.
inline int ObservationDimOf(const std::string& name) {
  if (name.empty() || name == "paper") return 60;
  if (name == "conflict") return 88;
  return -1;
}

}  // namespace mtc
