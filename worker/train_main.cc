// mtc-worker train (placeholder until the training loop lands).
#include <iostream>

int TrainMain(int, char**) {
  std::cerr << "mtc-worker train: not implemented yet\n";
  return 1;
}
