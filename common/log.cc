#include "common/log.h"

#include <spdlog/sinks/stdout_color_sinks.h>

#include <cstdlib>

namespace mtc {

bool InitLogging(const std::string& level) {
  std::string name = level;
  if (name.empty()) {
    const char* env = std::getenv("MTC_LOG");
    name = env ? env : "info";
  }
  static bool sink_set = false;
  if (!sink_set) {
    spdlog::set_default_logger(spdlog::stderr_color_mt("mtc"));
    spdlog::set_pattern("%Y-%m-%d %H:%M:%S.%e %^%l%$ [%P] %v");
    sink_set = true;
  }
  auto lvl = spdlog::level::from_str(name);
  bool known = !(lvl == spdlog::level::off && name != "off");
  if (!known) lvl = spdlog::level::info;
  spdlog::set_level(lvl);
  if (!known) spdlog::warn("unknown log level '{}', using info", name);
  return known;
}

}  // namespace mtc
