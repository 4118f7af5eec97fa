// Every message handler of mtc-server: each frame is an Envelope handed to
// Server::Dispatch on the client API (tag bit 0 clear) or the cluster API
// (set), from one of four peers (tag bits 1-2); tag bit 7 runs one
// scheduler iteration after it. A fresh server and store per input.
#include <unistd.h>

#include <chrono>
#include <filesystem>

#include "common/log.h"
#include "fuzz/fuzz_frames.h"
#include "server/server.h"

namespace {
namespace fs = std::filesystem;

mtc::server::ScenarioResolver Resolver() {
  return [](const mtc::v1::ScenarioSelector& sel)
             -> mtc::StatusOr<std::vector<mtc::server::ResolvedScenario>> {
    for (const auto& id : sel.ids()) {
      if (id.rfind("missing", 0) == 0) return mtc::NotFound("scenario " + id + " not in catalog");
    }
    return std::vector<mtc::server::ResolvedScenario>{
        {"i1-1000", "/nonexistent/i1-1000", mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION},
        {"r1-1000", "/nonexistent/r1-1000", mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT}};
  };
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const fs::path home = [] {
    mtc::InitLogging("off");
    const char* shm = fs::is_directory("/dev/shm") ? "/dev/shm" : nullptr;
    fs::path base = shm ? fs::path(shm) : fs::temp_directory_path();
    return base / ("mtc-fuzz-server-" + std::to_string(getpid()));
  }();
  std::error_code ec;
  fs::remove_all(home, ec);
  mtc::server::ServerOptions opt;
  opt.home = home.string();
  opt.client_endpoint = "inproc://fuzz-client";
  opt.cluster_endpoint = "inproc://fuzz-cluster";
  opt.heartbeat_interval = std::chrono::milliseconds(1);
  opt.liveness = 1000000;  // members never expire by wall clock: inputs replay alike
  mtc::server::Server server(opt, Resolver());
  if (!server.Init().ok()) return 0;
  for (const auto& f : mtc::fuzz::SplitFrames(data, size)) {
    auto env = mtc::transport::Decode(f.bytes.data(), f.bytes.size());
    if (env.ok() && !env->has_error()) {
      mtc::transport::Request req{"peer-" + std::to_string((f.tag >> 1) & 3), std::move(*env)};
      server.Dispatch((f.tag & 1) != 0, req);
    }
    if (f.tag & 0x80) server.RunOnce(std::chrono::milliseconds(0));
  }
  server.RunOnce(std::chrono::milliseconds(0));
  return 0;
}
