// mtc-server: job store, scheduler and supervisor of the mtc cluster.
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <iostream>

#include "common/flags.h"
#include "server/catalog_resolver.h"
#include "server/server.h"

namespace {
std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop = true; }

std::string SelfDir() {
  std::error_code ec;
  auto p = std::filesystem::read_symlink("/proc/self/exe", ec);
  return ec ? std::string(".") : p.parent_path().string();
}
}  // namespace

int main(int argc, char** argv) {
  const char* home_env = std::getenv("MTC_HOME");
  mtc::Flags flags(
      "mtc-server", "mtc-server [options]",
      "Serves the mtc client API (jobs) and cluster API (learners, workers), keeps the "
      "job store in $MTC_HOME/jobs.sqlite and artifacts in $MTC_HOME/artifacts/, and "
      "optionally starts and supervises local learner and worker processes.");
  flags.Add("home", home_env ? home_env : "./mtc-data", "data directory (MTC_HOME)");
  flags.Add("client-bind", "tcp://127.0.0.1:7700", "client API endpoint (port * = ephemeral)");
  flags.Add("cluster-bind", "tcp://127.0.0.1:7701", "cluster API endpoint (port * = ephemeral)");
  flags.Add("catalog", "", "scenario catalog directory (built by mtc-scenarios)");
  flags.Add("local-workers", "0", "start and supervise N local mtc-worker processes");
  flags.Add("local-learners", "-1", "local mtc-learner processes (default: 1 when local workers)");
  flags.Add("bin-dir", "",
            "directory of mtc-worker and mtc-learner (default: next to this binary)");
  flags.Add("heartbeat-ms", "500", "heartbeat interval asked of members");
  flags.Add("liveness", "6", "missed heartbeats before a member is declared dead");
  if (auto rc = flags.Parse(argc, argv)) return *rc;

  mtc::server::ServerOptions options;
  options.home = flags.Get("home");
  options.client_endpoint = flags.Get("client-bind");
  options.cluster_endpoint = flags.Get("cluster-bind");
  options.heartbeat_interval = std::chrono::milliseconds(flags.GetInt("heartbeat-ms"));
  options.liveness = static_cast<uint32_t>(flags.GetInt("liveness"));
  if (options.heartbeat_interval.count() <= 0 || options.liveness == 0) {
    std::cerr << "mtc-server: --heartbeat-ms and --liveness must be positive\n";
    return 2;
  }
  std::string catalog = flags.Get("catalog");
  if (!catalog.empty()) catalog = std::filesystem::absolute(catalog).string();
  mtc::server::Server server(options, mtc::server::MakeCatalogResolver(catalog));
  if (auto st = server.Init(); !st.ok()) {
    std::cerr << "mtc-server: " << st.ToString() << "\n";
    return 1;
  }
  std::cout << "{\"client\":\"" << server.client_endpoint() << "\",\"cluster\":\""
            << server.cluster_endpoint() << "\"}" << std::endl;

  int64_t workers = flags.GetInt("local-workers");
  int64_t learners = flags.GetInt("local-learners");
  if (learners < 0) learners = workers > 0 ? 1 : 0;
  std::string bin = flags.Get("bin-dir").empty() ? SelfDir() : flags.Get("bin-dir");
  std::string log = flags.Get("log");
  for (int64_t i = 0; i < learners; ++i) {
    std::vector<std::string> args = {bin + "/mtc-learner", "serve",
                                     "--server",           server.cluster_endpoint(),
                                     "--member-id",        "local-learner-" + std::to_string(i)};
    if (!log.empty()) args.push_back("--log=" + log);
    server.supervisor().Add("local-learner-" + std::to_string(i), args);
  }
  for (int64_t i = 0; i < workers; ++i) {
    std::vector<std::string> args = {bin + "/mtc-worker", "serve",
                                     "--server",          server.cluster_endpoint(),
                                     "--member-id",       "local-worker-" + std::to_string(i)};
    if (!log.empty()) args.push_back("--log=" + log);
    server.supervisor().Add("local-worker-" + std::to_string(i), args);
  }

  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  server.Run(&g_stop);
  server.supervisor().StopAll();
  return 0;
}
