#include "scenarios/tools.h"

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <regex>

#include "scenarios/subprocess.h"

#ifndef MTC_SUMO_BINARY
#define MTC_SUMO_BINARY ""
#endif
#ifndef MTC_SUMO_NETCONVERT
#define MTC_SUMO_NETCONVERT ""
#endif
#ifndef MTC_SUMO_DUAROUTER
#define MTC_SUMO_DUAROUTER ""
#endif
#ifndef MTC_SUMO_HOME
#define MTC_SUMO_HOME ""
#endif

namespace mtc::scenarios {
namespace {

namespace fs = std::filesystem;

std::string Env(const char* name) {
  const char* v = std::getenv(name);
  return v == nullptr ? "" : v;
}

bool IsExecutable(const std::string& path) {
  return !path.empty() && access(path.c_str(), X_OK) == 0;
}

// First of: $override, the build-time path (when it still exists), `name` on PATH.
std::string Resolve(const char* override_env, const std::string& built, const std::string& name) {
  if (std::string v = Env(override_env); !v.empty()) return v;
  if (IsExecutable(built)) return built;
  std::string path = Env("PATH");
  size_t start = 0;
  while (start <= path.size()) {
    size_t end = path.find(':', start);
    if (end == std::string::npos) end = path.size();
    std::string candidate = path.substr(start, end - start) + "/" + name;
    if (IsExecutable(candidate)) return candidate;
    start = end + 1;
  }
  return "";
}

}  // namespace

StatusOr<SumoTools> FindSumoTools() {
  SumoTools t;
  t.netconvert = Resolve("MTC_NETCONVERT", MTC_SUMO_NETCONVERT, "netconvert");
  t.duarouter = Resolve("MTC_DUAROUTER", MTC_SUMO_DUAROUTER, "duarouter");
  t.sumo = Resolve("MTC_SUMO", MTC_SUMO_BINARY, "sumo");
  // Debian's sumolib is importable by the system interpreter only.
  t.python = Resolve("MTC_PYTHON", "/usr/bin/python3", "python3");
  t.sumo_home = Env("SUMO_HOME");
  if (t.sumo_home.empty()) t.sumo_home = MTC_SUMO_HOME;
  if (t.sumo_home.empty()) t.sumo_home = "/usr/share/sumo";
  t.random_trips = t.sumo_home + "/tools/randomTrips.py";
  if (t.netconvert.empty())
    return FailedPrecondition("netconvert not found (install sumo or set MTC_NETCONVERT)");
  if (t.duarouter.empty())
    return FailedPrecondition("duarouter not found (install sumo or set MTC_DUAROUTER)");
  if (t.sumo.empty()) return FailedPrecondition("sumo not found (install sumo or set MTC_SUMO)");
  if (t.python.empty()) return FailedPrecondition("python3 not found (set MTC_PYTHON)");
  std::error_code ec;
  if (!fs::exists(t.random_trips, ec)) {
    return FailedPrecondition(t.random_trips + " not found (install sumo-tools or set SUMO_HOME)");
  }
  return t;
}

StatusOr<std::string> SumoVersion(const SumoTools& tools) {
  static std::mutex mu;
  static std::map<std::string, std::string> cache;
  std::lock_guard<std::mutex> lock(mu);
  if (auto it = cache.find(tools.netconvert); it != cache.end()) return it->second;
  ProcessOptions opts;
  opts.env = tools.Env();
  opts.timeout_s = 30;
  auto r = RunTool("netconvert --version", {tools.netconvert, "--version"}, opts);
  if (!r.ok()) return r.status();
  std::smatch m;
  static const std::regex kVersion(R"(Version\s+v?([0-9][0-9A-Za-z.+_-]*))");
  if (!std::regex_search(r->out, m, kVersion)) {
    return Internal("netconvert --version: no version in output: " + TailLines(r->out, 2));
  }
  cache[tools.netconvert] = m[1];
  return std::string(m[1]);
}

}  // namespace mtc::scenarios
