// Shared helpers of the scenario tests: temporary directories, the benchmark
// location, small file utilities.
#pragma once

#include <string>

namespace mtc::scenarios::testing {

// A fresh directory under $TMPDIR, removed (recursively) on destruction.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::string& path() const { return path_; }
  std::string operator/(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

// $MTC_BENCHMARK_DIR, else <source dir>/../shared/benchmark.
std::string BenchmarkDir();
// True when the benchmark maps are present (tests needing them skip otherwise).
bool HaveBenchmark();
void WriteText(const std::string& path, const std::string& text);
std::string ReadText(const std::string& path);
// Names of the entries of a directory (hidden ones included), sorted.
std::string ListDir(const std::string& path);

}  // namespace mtc::scenarios::testing
