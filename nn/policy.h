// Inference-only SAC actor used by workers, and the PolicyWeights contract.
//
// Actor output layout (2*act_dim rows): rows [0, act_dim) are the Gaussian
// mean, rows [act_dim, 2*act_dim) the log-std, clamped to
// [kLogStdMin, kLogStdMax] = [-20, 2]. Actions are squashed:
// action = action_scale * tanh(u), u = mean (+ exp(log_std) * N(0,1)).
//
// A policy file is one binary-serialized mtc.v1.PolicyWeights (conventionally
// `policy.pb`).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <random>
#include <string>

#include "common/status.h"
#include "mtc/v1/policy.pb.h"
#include "nn/dense.h"
#include "nn/mlp.h"

namespace mtc::nn {

inline constexpr float kLogStdMin = -20.0f;
inline constexpr float kLogStdMax = 2.0f;

// CRC-32 (common/crc32.h) of the little-endian bytes of `params`.
uint32_t ParamsChecksum(const float* params, size_t n);

class Policy {
 public:
  // Validates obs/act dims, layer shapes (chained, first in = obs_dim, last
  // out = 2*act_dim) vs params size, CRC-32 checksum, finiteness and
  // action_scale > 0. InvalidArgument naming what was wrong.
  static StatusOr<Policy> FromWeights(const mtc::v1::PolicyWeights& w);

  // obs: obs_dim x n. *actions: act_dim x n, in [-action_scale, action_scale].
  // deterministic: scale*tanh(mean); else scale*tanh(mean + exp(clamped log_std) * N(0,1))
  // drawing normals from *rng (may be null when deterministic). Const, thread-compatible.
  void Act(const Eigen::MatrixXf& obs, bool deterministic, std::mt19937_64* rng,
           Eigen::MatrixXf* actions) const;

  uint64_t version() const { return version_; }
  int obs_dim() const { return obs_dim_; }
  int act_dim() const { return act_dim_; }
  float action_scale() const { return action_scale_; }
  const Mlp& network() const { return net_; }

 private:
  Policy(Mlp net, uint64_t version, int obs_dim, int act_dim, float scale)
      : net_(std::move(net)),
        packed_(net_),
        version_(version),
        obs_dim_(obs_dim),
        act_dim_(act_dim),
        action_scale_(scale) {}
  Mlp net_;
  PackedMlp packed_;  // net_'s weights repacked for inference (nn/dense.h)
  uint64_t version_;
  int obs_dim_, act_dim_;
  float action_scale_;
};

// Builds PolicyWeights from an actor Mlp (fills layers, params, checksum,
// dims, scale, version). The actor must map obs_dim -> 2*act_dim (checked).
mtc::v1::PolicyWeights ToPolicyWeights(const Mlp& actor, uint64_t version, float action_scale,
                                       int obs_dim, int act_dim);

// Reads a policy file and validates it as Policy::FromWeights does. NotFound
// for a missing file, DataLoss for bytes that do not parse, InvalidArgument
// for bad content; each message names the path.
StatusOr<mtc::v1::PolicyWeights> LoadPolicyFile(const std::string& path);
// Writes `w` atomically (temp + rename). Blocking.
Status SavePolicyFile(const std::string& path, const mtc::v1::PolicyWeights& w);

}  // namespace mtc::nn
