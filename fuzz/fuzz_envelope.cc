// Envelope decoding: Decode() of arbitrary bytes, then Unpack() into the
// message type the envelope names (any mtc.v1 type), and re-encoding.
// Invariant checked: what Decode accepts re-encodes and decodes again.
#include <google/protobuf/descriptor.h>
#include <google/protobuf/dynamic_message.h>

#include <cstdlib>
#include <memory>

#include "common/log.h"
#include "common/transport.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static bool init = [] {
    mtc::InitLogging("off");
    return true;
  }();
  (void)init;
  auto env = mtc::transport::Decode(data, size);
  if (!env.ok()) return 0;
  if (!env->payload_type().empty()) {
    const auto* desc = google::protobuf::DescriptorPool::generated_pool()->FindMessageTypeByName(
        env->payload_type());
    if (desc != nullptr) {
      const auto* proto = google::protobuf::MessageFactory::generated_factory()->GetPrototype(desc);
      std::unique_ptr<google::protobuf::Message> msg(proto->New());
      if (mtc::transport::Unpack(*env, msg.get()).ok()) {
        const std::string again = mtc::transport::Encode(*msg, env->request_id(), env->sender_id());
        auto env2 = mtc::transport::Decode(again.data(), again.size());
        if (!env2.ok() || env2->payload_type() != env->payload_type()) std::abort();
      }
    }
  }
  mtc::v1::Error e;
  if (env->has_error()) (void)mtc::transport::StatusFromError(env->error());
  return 0;
}
