#include "nn/policy.h"

#include <bit>
#include <cmath>
#include <cstring>
#include <vector>

#include "common/crc32.h"
#include "common/file_util.h"

namespace mtc::nn {

uint32_t ParamsChecksum(const float* params, size_t n) {
  if constexpr (std::endian::native == std::endian::little) {
    return Crc32(params, n * sizeof(float));
  } else {
    uint32_t crc = 0;
    for (size_t i = 0; i < n; ++i) {
      uint32_t u;
      std::memcpy(&u, params + i, 4);
      unsigned char b[4] = {static_cast<unsigned char>(u), static_cast<unsigned char>(u >> 8),
                            static_cast<unsigned char>(u >> 16),
                            static_cast<unsigned char>(u >> 24)};
      crc = Crc32(b, 4, crc);
    }
    return crc;
  }
}

StatusOr<Policy> Policy::FromWeights(const mtc::v1::PolicyWeights& w) {
  const std::string what = "PolicyWeights (version " + std::to_string(w.version()) + "): ";
  if (w.obs_dim() == 0) return InvalidArgument(what + "obs_dim is 0");
  if (w.act_dim() == 0) return InvalidArgument(what + "act_dim is 0");
  if (w.layers_size() == 0) return InvalidArgument(what + "no layers");
  if (!(w.action_scale() > 0.0f) || !std::isfinite(w.action_scale())) {
    return InvalidArgument(what + "action_scale must be finite and > 0, got " +
                           std::to_string(w.action_scale()));
  }
  std::vector<int> sizes;
  size_t expected = 0;
  for (int l = 0; l < w.layers_size(); ++l) {
    const auto& s = w.layers(l);
    if (s.in() == 0 || s.out() == 0 || s.in() > (1u << 20) || s.out() > (1u << 20)) {
      return InvalidArgument(what + "layers[" + std::to_string(l) + "] has shape " +
                             std::to_string(s.out()) + "x" + std::to_string(s.in()));
    }
    if (l == 0) {
      if (s.in() != w.obs_dim()) {
        return InvalidArgument(what + "layers[0].in = " + std::to_string(s.in()) +
                               " but obs_dim = " + std::to_string(w.obs_dim()));
      }
      sizes.push_back(static_cast<int>(s.in()));
    } else if (s.in() != w.layers(l - 1).out()) {
      return InvalidArgument(what + "layers[" + std::to_string(l) +
                             "].in = " + std::to_string(s.in()) + " does not match layers[" +
                             std::to_string(l - 1) +
                             "].out = " + std::to_string(w.layers(l - 1).out()));
    }
    sizes.push_back(static_cast<int>(s.out()));
    expected += static_cast<size_t>(s.out()) * (static_cast<size_t>(s.in()) + 1);
  }
  if (static_cast<uint32_t>(sizes.back()) != 2 * w.act_dim()) {
    return InvalidArgument(what + "last layer outputs " + std::to_string(sizes.back()) +
                           " values, expected 2*act_dim = " + std::to_string(2 * w.act_dim()));
  }
  if (static_cast<size_t>(w.params_size()) != expected) {
    return InvalidArgument(what + "params has " + std::to_string(w.params_size()) +
                           " floats, layer shapes need " + std::to_string(expected));
  }
  for (int i = 0; i < w.params_size(); ++i) {
    if (!std::isfinite(w.params(i))) {
      return InvalidArgument(what + "params[" + std::to_string(i) + "] is not finite");
    }
  }
  uint32_t crc = ParamsChecksum(w.params().data(), static_cast<size_t>(w.params_size()));
  if (crc != w.checksum()) {
    return InvalidArgument(what + "checksum mismatch: stored " + std::to_string(w.checksum()) +
                           ", computed " + std::to_string(crc));
  }
  Mlp net(sizes);
  net.SetParams(w.params().data());
  return Policy(std::move(net), w.version(), static_cast<int>(w.obs_dim()),
                static_cast<int>(w.act_dim()), w.action_scale());
}

void Policy::Act(const Eigen::MatrixXf& obs, bool deterministic, std::mt19937_64* rng,
                 Eigen::MatrixXf* actions) const {
  MTC_CHECK(obs.rows() == obs_dim_, "Policy::Act: obs has " + std::to_string(obs.rows()) +
                                        " rows, expected " + std::to_string(obs_dim_));
  Eigen::MatrixXf out;
  packed_.Forward(obs, &out);
  Eigen::MatrixXf u = out.topRows(act_dim_);
  if (!deterministic) {
    MTC_CHECK(rng != nullptr, "Policy::Act: stochastic actions need an rng");
    std::normal_distribution<float> normal(0.0f, 1.0f);
    Eigen::ArrayXXf std_dev =
        out.bottomRows(act_dim_).array().max(kLogStdMin).min(kLogStdMax).exp();
    for (Eigen::Index j = 0; j < u.cols(); ++j) {
      for (Eigen::Index i = 0; i < u.rows(); ++i) u(i, j) += std_dev(i, j) * normal(*rng);
    }
  }
  *actions = action_scale_ * u.array().tanh();
}

mtc::v1::PolicyWeights ToPolicyWeights(const Mlp& actor, uint64_t version, float action_scale,
                                       int obs_dim, int act_dim) {
  MTC_CHECK(actor.input_dim() == obs_dim && actor.output_dim() == 2 * act_dim,
            "ToPolicyWeights: actor shape does not match obs_dim -> 2*act_dim");
  mtc::v1::PolicyWeights w;
  w.set_version(version);
  w.set_obs_dim(static_cast<uint32_t>(obs_dim));
  w.set_act_dim(static_cast<uint32_t>(act_dim));
  w.set_action_scale(action_scale);
  for (int l = 0; l < actor.num_layers(); ++l) {
    auto* s = w.add_layers();
    s->set_in(static_cast<uint32_t>(actor.sizes()[l]));
    s->set_out(static_cast<uint32_t>(actor.sizes()[l + 1]));
  }
  w.mutable_params()->Resize(static_cast<int>(actor.NumParams()), 0.0f);
  actor.GetParams(w.mutable_params()->mutable_data());
  w.set_checksum(ParamsChecksum(w.params().data(), actor.NumParams()));
  return w;
}

StatusOr<mtc::v1::PolicyWeights> LoadPolicyFile(const std::string& path) {
  auto bytes = ReadFile(path);
  if (!bytes.ok()) return bytes.status();
  mtc::v1::PolicyWeights w;
  if (!w.ParseFromString(*bytes)) {
    return DataLoss("policy file " + path + " is not a serialized mtc.v1.PolicyWeights (" +
                    std::to_string(bytes->size()) + " bytes)");
  }
  auto policy = Policy::FromWeights(w);
  if (!policy.ok())
    return InvalidArgument("policy file " + path + ": " + policy.status().message());
  return w;
}

Status SavePolicyFile(const std::string& path, const mtc::v1::PolicyWeights& w) {
  std::string bytes;
  if (!w.SerializeToString(&bytes)) return Internal("cannot serialize PolicyWeights for " + path);
  return WriteFileAtomic(path, bytes);
}

}  // namespace mtc::nn
