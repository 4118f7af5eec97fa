// The learner's message handlers: PULL frames (TransitionBatch into the
// replay; tag bit 0 clear) and snapshot requests (WeightsRequest; set), then
// one loop step (SAC updates once the small replay is warm). A fresh
// service per input (obs_dim 4, one hidden layer of 8).
#include "common/log.h"
#include "fuzz/fuzz_frames.h"
#include "learner/learner_service.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static zmq::context_t* ctx = [] {
    mtc::InitLogging("off");
    return new zmq::context_t(1);
  }();
  mtc::learner::LearnerServiceOptions opt;
  auto& c = opt.config;
  c.set_obs_dim(4);
  c.set_act_dim(1);
  c.add_hidden(8);
  c.set_batch_size(4);
  c.set_replay_capacity(256);
  c.set_min_replay(8);
  c.set_samples_per_insert(-1);
  c.set_publish_every(2);
  c.set_seed(1);
  opt.metrics_every_s = 0;
  opt.member_id = "fuzz-learner";
  auto svc = mtc::learner::LearnerService::Create(*ctx, opt);
  if (!svc.ok()) __builtin_trap();  // the fixed config above is valid
  (*svc)->PublishNow();
  for (const auto& f : mtc::fuzz::SplitFrames(data, size)) {
    auto env = mtc::transport::Decode(f.bytes.data(), f.bytes.size());
    if (!env.ok()) continue;
    if (f.tag & 1) {
      (*svc)->HandleSnapshotRequest(mtc::transport::Request{"peer", std::move(*env)});
    } else {
      (void)(*svc)->HandleTransitions(*env);
    }
    (*svc)->Step(std::chrono::milliseconds(0));
  }
  return 0;
}
