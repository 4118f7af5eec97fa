// mtc-server: job store, scheduler and supervisor of the mtc cluster.
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "common/flags.h"
#include "common/security.h"
#include <spdlog/spdlog.h>

#include "scenarios/catalog.h"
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

void AddServerFlags(mtc::Flags& flags) {
  const char* home_env = std::getenv("MTC_HOME");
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
  mtc::transport::AddCurveFlags(flags, /*connects=*/false);
  const char* allow_clients = std::getenv("MTC_CURVE_ALLOW_CLIENTS");
  const char* allow_members = std::getenv("MTC_CURVE_ALLOW_MEMBERS");
  flags.Add("curve-allow-clients", allow_clients ? allow_clients : "",
            "file of client public keys allowed on the client API ($MTC_CURVE_ALLOW_CLIENTS)");
  flags.Add("curve-allow-members", allow_members ? allow_members : "",
            "file of learner/worker public keys allowed on the cluster API and learner sockets "
            "($MTC_CURVE_ALLOW_MEMBERS)");
  flags.AddBool("allow-plain-remote", false,
                "accept binds beyond loopback without CURVE (unauthenticated plain text)");
  flags.AddList("policy-dir", "",
            "comma-separated directories whose policy files evaluation jobs may name by path "
            "(default: MTC_HOME/policies; job:<id> references always work)");
  flags.AddBool("init", false,
                "when MTC_HOME/jobs.sqlite is damaged (empty, corrupt), move it aside and start a "
                "new store instead of refusing to start");
  flags.EnableConfig();  // --config FILE: these options as `name = value` lines
}

// The CURVE settings and allow-lists; false (said on stderr) on a usage error.
bool CurveOptions(const mtc::Flags& flags, mtc::server::ServerOptions* options) {
  auto curve = mtc::transport::CurveFromFlags(flags, /*connects=*/false);
  if (!curve.ok()) {
    std::cerr << "mtc-server: " << curve.status().ToString() << "\n";
    return false;
  }
  options->curve = *curve;
  options->curve.allow_plain_remote = flags.GetBool("allow-plain-remote");
  for (const char* which : {"curve-allow-clients", "curve-allow-members"}) {
    const std::string path = flags.Get(which);
    if (path.empty()) continue;
    if (!options->curve.curve()) {
      std::cerr << "mtc-server: --" << which << " needs --curve-secret (the server's key pair)\n";
      return false;
    }
    auto list = mtc::transport::ReadAllowList(path);
    if (!list.ok()) {
      std::cerr << "mtc-server: --" << which << ": " << list.status().ToString() << "\n";
      return false;
    }
    (std::string(which) == "curve-allow-clients" ? options->allowed_clients
                                                 : options->allowed_members) = *list;
  }
  return true;
}

// ServerOptions from the flags; false (said on stderr) on a usage error.
bool ServerOptionsFrom(const mtc::Flags& flags, mtc::server::ServerOptions* options) {
  options->home = flags.Get("home");
  options->client_endpoint = flags.Get("client-bind");
  options->cluster_endpoint = flags.Get("cluster-bind");
  options->heartbeat_interval = std::chrono::milliseconds(flags.GetInt("heartbeat-ms"));
  options->liveness = static_cast<uint32_t>(flags.GetInt("liveness"));
  if (options->heartbeat_interval.count() <= 0 || options->liveness == 0) {
    std::cerr << "mtc-server: --heartbeat-ms and --liveness must be positive\n";
    return false;
  }
  if (!CurveOptions(flags, options)) return false;
  options->init_store = flags.GetBool("init");
  for (const auto& d : flags.GetList("policy-dir")) {
    options->policy_dirs.push_back(std::filesystem::absolute(d).string());
  }
  return true;
}

// --catalog as an absolute path, checked now, not at the first job: a typo
// is a usage error at start. False (said on stderr) when it does not load.
bool CheckCatalog(std::string* catalog) {
  if (catalog->empty()) {
    spdlog::warn("no --catalog: jobs are refused until the server is started with one");
    return true;
  }
  *catalog = std::filesystem::absolute(*catalog).string();
  auto loaded = mtc::scenarios::LoadCatalog(*catalog);
  if (!loaded.ok()) {
    std::cerr << "mtc-server: --catalog " << *catalog << ": " << loaded.status().message()
              << " (build one with `mtc-scenarios build --out DIR` or `mtc-scenarios synth`)\n";
    return false;
  }
  spdlog::info("catalog {}: {} scenarios", *catalog, loaded->scenarios_size());
  return true;
}

// Local members of a CURVE server get a key pair of their own, made now
// and allowed for this run only ($MTC_HOME/curve/local-member.key): the
// arguments that give it to them. False (said on stderr) when it cannot be
// written.
bool LocalMemberKeys(mtc::server::Server& server, const mtc::server::ServerOptions& options,
                     std::vector<std::string>* member_curve_args) {
  auto keys = mtc::transport::GenerateCurveKeyPair();
  const std::string base =
      (std::filesystem::path(options.home) / "curve" / "local-member").string();
  mtc::Status st =
      keys.ok() ? mtc::transport::WriteKeyFiles(base, *keys, /*overwrite=*/true) : keys.status();
  if (!st.ok()) {
    std::cerr << "mtc-server: local member key: " << st.ToString() << "\n";
    return false;
  }
  server.AllowMember(keys->public_key, "local-member");
  *member_curve_args = {"--curve-secret", base + ".key", "--curve-server-key",
                        options.curve.keys.public_key};
  return true;
}

// `n` local members of one kind ("learner" or "worker") under supervision.
// Each has its own home under MTC_HOME/members (its content cache, a
// learner's job files). (--member-id comes last: tests find a child by it.)
void AddLocalMembers(mtc::server::Server& server, const std::string& home, const std::string& bin,
                     const std::string& kind, int64_t n, const std::string& log,
                     const std::vector<std::string>& member_curve_args) {
  for (int64_t i = 0; i < n; ++i) {
    const std::string id = "local-" + kind + "-" + std::to_string(i);
    std::vector<std::string> args = {bin + "/mtc-" + kind,
                                     "serve",
                                     "--server",
                                     server.cluster_endpoint(),
                                     "--home",
                                     (std::filesystem::path(home) / "members" / id).string(),
                                     "--member-id",
                                     id};
    if (!log.empty()) args.push_back("--log=" + log);
    args.insert(args.end(), member_curve_args.begin(), member_curve_args.end());
    server.supervisor().Add(id, args);
  }
}

}  // namespace

// Flags -> options -> catalog -> the home locked -> local member keys ->
// Init -> local members -> serve until SIGINT/SIGTERM.
int main(int argc, char** argv) {
  mtc::Flags flags(
      "mtc-server", "mtc-server [options]",
      "Serves the mtc client API (jobs) and cluster API (learners, workers), keeps the "
      "job store in $MTC_HOME/jobs.sqlite and artifacts in $MTC_HOME/artifacts/, and "
      "optionally starts and supervises local learner and worker processes.");
  AddServerFlags(flags);
  if (auto rc = flags.Parse(argc, argv)) return *rc;

  mtc::server::ServerOptions options;
  if (!ServerOptionsFrom(flags, &options)) return 2;
  int64_t workers = flags.GetInt("local-workers");
  int64_t learners = flags.GetInt("local-learners");
  if (learners < 0) learners = workers > 0 ? 1 : 0;
  std::string catalog = flags.Get("catalog");
  if (!CheckCatalog(&catalog)) return 2;
  mtc::server::Server server(options, mtc::server::MakeCatalogResolver(catalog));
  // One server per home, before anything is written into it.
  if (auto st = server.LockHome(); !st.ok()) {
    std::cerr << "mtc-server: " << st.ToString() << "\n";
    return 1;
  }
  std::vector<std::string> member_curve_args;
  if (options.curve.curve() && workers + learners > 0 &&
      !LocalMemberKeys(server, options, &member_curve_args)) {
    return 1;
  }
  if (auto st = server.Init(); !st.ok()) {
    std::cerr << "mtc-server: " << st.ToString() << "\n";
    return 1;
  }
  std::cout << "{\"client\":\"" << server.client_endpoint() << "\",\"cluster\":\""
            << server.cluster_endpoint() << "\"}" << std::endl;

  const std::string bin = flags.Get("bin-dir").empty() ? SelfDir() : flags.Get("bin-dir");
  const std::string log = flags.Get("log");
  AddLocalMembers(server, options.home, bin, "learner", learners, log, member_curve_args);
  AddLocalMembers(server, options.home, bin, "worker", workers, log, member_curve_args);

  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  server.Run(&g_stop);
  server.supervisor().StopAll();
  return 0;
}
