// Logging through spdlog. Level from the --log flag, else the MTC_LOG
// environment variable, else "info". Logs go to stderr.
#pragma once

#include <spdlog/spdlog.h>

#include <string>

namespace mtc {

// Sets the global spdlog level and pattern. `level` is one of
// trace|debug|info|warn|error|off; empty means "use MTC_LOG or info".
// Returns false (and keeps "info") when the name is unknown.
bool InitLogging(const std::string& level);

}  // namespace mtc
