// The worker's message handlers: PolicyWeights from the learner (tag % 3 ==
// 0: the worker's acceptance check, then one inference on a zero
// observation), its Assignment from the server (1: the job's environment
// knobs, EnvConfigFromProto, for train and eval work and every eval task)
// and the server's replies to the member agent (2: HeartbeatReply /
// RegisterReply).
#include <random>

#include "common/log.h"
#include "common/transport.h"
#include "fuzz/fuzz_frames.h"
#include "mtc/v1/cluster.pb.h"
#include "worker/serve.h"
#include "worker/train_loop.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static bool init = mtc::InitLogging("off");
  (void)init;
  for (const auto& f : mtc::fuzz::SplitFrames(data, size)) {
    auto env = mtc::transport::Decode(f.bytes.data(), f.bytes.size());
    if (!env.ok()) continue;
    switch (f.tag % 3) {
      case 0: {
        mtc::v1::PolicyWeights w;
        if (!mtc::transport::Unpack(*env, &w).ok()) break;
        auto policy = mtc::worker::AcceptPolicyWeights(w, 60);
        if (!policy.ok()) break;
        Eigen::MatrixXf obs = Eigen::MatrixXf::Zero(60, 3), actions;
        std::mt19937_64 rng(1);
        (*policy)->Act(obs, (f.tag & 8) != 0, &rng, &actions);
        if (actions.rows() != 1 || actions.cols() != 3) __builtin_trap();
        for (int i = 0; i < 3; ++i) {
          if (!(std::abs(actions(0, i)) <= (*policy)->action_scale())) __builtin_trap();
        }
        break;
      }
      case 1: {
        mtc::v1::Assignment a;
        if (!mtc::transport::Unpack(*env, &a).ok()) break;
        if (a.has_train()) (void)mtc::worker::EnvConfigFromProto(a.train().spec().env());
        if (a.has_eval()) {
          (void)mtc::worker::EnvConfigFromProto(a.eval().spec().env());
          for (const auto& t : a.eval().tasks()) (void)mtc::worker::EnvConfigFromProto(t.env());
        }
        break;
      }
      default: {
        mtc::v1::HeartbeatReply hb;
        mtc::v1::RegisterReply reg;
        if (!mtc::transport::Unpack(*env, &hb).ok()) (void)mtc::transport::Unpack(*env, &reg);
        break;
      }
    }
  }
  return 0;
}
