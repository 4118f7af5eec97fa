// Every message handler of mtc-server: each frame is an Envelope handed to
// Server::Dispatch on the client API (tag bit 0 clear) or the cluster API
// (set), from one of four peers (tag bits 1-2); tag bit 7 runs one
// scheduler iteration after it. A fresh server and store per input.
// Cluster frames are answered as if the member they name were genuine
// unless tag bit 6 is set: the harness fills in Envelope.session and an
// empty assignment_id with what the server gave that member (random per
// run, so a fuzzer could never guess them), so the handlers behind the
// identity checks are reached too; with bit 6 the frame goes as it is.
#include <unistd.h>

#include <chrono>
#include <filesystem>

#include <google/protobuf/descriptor.h>
#include <google/protobuf/message.h>

#include <memory>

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
// Session and assignment of the member a cluster report names (member_id).
void AsGenuine(const mtc::server::Server& server, mtc::v1::Envelope* env) {
  const auto* desc =
      google::protobuf::DescriptorPool::generated_pool()->FindMessageTypeByName(env->payload_type());
  if (!desc) return;
  const auto* proto = google::protobuf::MessageFactory::generated_factory()->GetPrototype(desc);
  if (!proto) return;
  std::unique_ptr<google::protobuf::Message> msg(proto->New());
  if (!msg->ParseFromString(env->payload())) return;
  const auto* refl = msg->GetReflection();
  const auto* member = desc->FindFieldByName("member_id");
  if (!member || member->type() != google::protobuf::FieldDescriptor::TYPE_STRING ||
      member->is_repeated()) {
    return;
  }
  const std::string id = refl->GetString(*msg, member);
  if (env->session().empty()) env->set_session(server.SessionOf(id));
  const auto* assignment = desc->FindFieldByName("assignment_id");
  if (assignment && assignment->type() == google::protobuf::FieldDescriptor::TYPE_STRING &&
      !assignment->is_repeated() && refl->GetString(*msg, assignment).empty()) {
    refl->SetString(msg.get(), assignment, server.AssignmentOf(id));
    msg->SerializeToString(env->mutable_payload());
  }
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
      if ((f.tag & 1) != 0 && (f.tag & 0x40) == 0) AsGenuine(server, &*env);
      mtc::transport::Request req{"peer-" + std::to_string((f.tag >> 1) & 3), std::move(*env)};
      server.Dispatch((f.tag & 1) != 0, req);
    }
    if (f.tag & 0x80) server.RunOnce(std::chrono::milliseconds(0));
  }
  server.RunOnce(std::chrono::milliseconds(0));
  return 0;
}
