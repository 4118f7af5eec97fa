#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>

#include "common/crc32.h"
#include "nn/dense.h"
#include "nn/gemm.h"
#include "nn/mlp.h"
#include "nn/policy.h"

namespace mtc::nn {
namespace {

Eigen::MatrixXf RandomMatrix(int rows, int cols, std::mt19937_64* rng, float scale = 1.0f) {
  std::normal_distribution<float> n(0.0f, scale);
  Eigen::MatrixXf m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = n(*rng);
  return m;
}

// Loss = sum(c .* y) for a fixed random c, so dL/dy = c.
double Loss(const Mlp& net, const Eigen::MatrixXf& x, const Eigen::MatrixXf& c) {
  Eigen::MatrixXf y;
  net.Forward(x, &y);
  return (y.cast<double>().array() * c.cast<double>().array()).sum();
}

// ReLU on/off pattern of every hidden unit for batch x.
std::vector<bool> ActivationPattern(const Mlp& net, const Eigen::MatrixXf& x) {
  MlpCache cache;
  Eigen::MatrixXf y;
  net.ForwardTrain(x, &cache, &y);
  std::vector<bool> pattern;
  for (size_t l = 1; l < cache.inputs.size(); ++l) {
    for (Eigen::Index i = 0; i < cache.inputs[l].size(); ++i) {
      pattern.push_back(cache.inputs[l].data()[i] > 0.0f);
    }
  }
  return pattern;
}

// Central finite differences against Backward, for every parameter and every
// input element. The network is piecewise linear, so away from ReLU kinks the
// central difference is exact up to rounding; a coordinate whose +-h step
// flips a ReLU is skipped (and counted: at most a few may be).
void CheckGradients(const std::vector<int>& sizes, uint64_t seed) {
  std::mt19937_64 rng(seed);
  Mlp net(sizes);
  net.InitUniform(&rng);
  const int n = 5;
  Eigen::MatrixXf x = RandomMatrix(sizes.front(), n, &rng);
  Eigen::MatrixXf c = RandomMatrix(sizes.back(), n, &rng);

  MlpCache cache;
  Eigen::MatrixXf y, dx;
  net.ForwardTrain(x, &cache, &y);
  Eigen::MatrixXf y_inf;
  net.Forward(x, &y_inf);
  ASSERT_TRUE(y.isApprox(y_inf)) << "ForwardTrain and Forward disagree";
  std::vector<float> grad(net.NumParams());
  net.Backward(cache, c, grad.data(), &dx);
  const std::vector<bool> base = ActivationPattern(net, x);

  const float h = 2e-3f;
  int checked = 0, skipped = 0;
  auto compare = [&](double analytic, double numeric, bool kink, const std::string& what) {
    if (kink) {
      ++skipped;
      return;
    }
    double tol = 1e-3 + 1e-3 * std::max(std::abs(analytic), std::abs(numeric));
    EXPECT_NEAR(analytic, numeric, tol) << what;
    ++checked;
  };
  std::vector<float> p(net.NumParams());
  net.GetParams(p.data());
  for (size_t i = 0; i < p.size(); ++i) {
    float orig = p[i];
    p[i] = orig + h;
    net.SetParams(p.data());
    double lp = Loss(net, x, c);
    bool kink = ActivationPattern(net, x) != base;
    p[i] = orig - h;
    net.SetParams(p.data());
    double lm = Loss(net, x, c);
    kink = kink || ActivationPattern(net, x) != base;
    p[i] = orig;
    compare(grad[i], (lp - lm) / (2 * h), kink, "param " + std::to_string(i));
  }
  net.SetParams(p.data());
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    Eigen::MatrixXf xp = x, xm = x;
    xp.data()[i] += h;
    xm.data()[i] -= h;
    bool kink = ActivationPattern(net, xp) != base || ActivationPattern(net, xm) != base;
    compare(dx.data()[i], (Loss(net, xp, c) - Loss(net, xm, c)) / (2 * h), kink,
            "input " + std::to_string(i));
  }
  EXPECT_EQ(checked + skipped, static_cast<int>(p.size() + x.size()));
  EXPECT_LE(skipped, (checked + skipped) / 10) << "too many coordinates at a ReLU kink";
}

// Every kernel of this build that runs on this CPU against a naive product,
// for all transpose combinations, odd shapes, padded leading dimensions and
// alpha/beta (beta = 0 must ignore NaNs already in C).
TEST(GemmTest, EveryAvailableKernelMatchesNaiveProduct) {
  std::mt19937_64 rng(42);
  std::normal_distribution<float> normal;
  int kernels = 0;
  for (const char* isa : {"generic", "avx2", "avx512"}) {
    if (!GemmIsaAvailable(isa)) {
      std::printf("GEMM kernel %s: not available here\n", isa);
      continue;
    }
    ++kernels;
    for (auto [m, n, k] : {std::tuple{1, 1, 1},
                           {7, 5, 3},
                           {61, 256, 256},
                           {256, 33, 61},
                           {2, 300, 17},
                           {256, 256, 256}}) {
      for (int t = 0; t < 4; ++t) {
        const bool ta = t & 1, tb = t & 2;
        const int ar = ta ? k : m, ac = ta ? m : k, br = tb ? n : k, bc = tb ? k : n;
        const int lda = ar + 3, ldb = br + 1, ldc = m + 2;
        std::vector<float> a(static_cast<size_t>(lda) * ac), b(static_cast<size_t>(ldb) * bc);
        for (float& v : a) v = normal(rng);
        for (float& v : b) v = normal(rng);
        for (float beta : {0.0f, 0.5f}) {
          std::vector<float> c(static_cast<size_t>(ldc) * n);
          for (float& v : c) v = beta == 0.0f ? std::nanf("") : normal(rng);
          std::vector<float> ref = c;
          for (int j = 0; j < n; ++j) {
            for (int i = 0; i < m; ++i) {
              double acc = 0;
              for (int p = 0; p < k; ++p) {
                double x =
                    ta ? a[p + static_cast<size_t>(i) * lda] : a[i + static_cast<size_t>(p) * lda];
                double y =
                    tb ? b[j + static_cast<size_t>(p) * ldb] : b[p + static_cast<size_t>(j) * ldb];
                acc += x * y;
              }
              float& r = ref[i + static_cast<size_t>(j) * ldc];
              r = static_cast<float>(1.5 * acc + (beta == 0.0f ? 0.0 : beta * r));
            }
          }
          GemmWith(isa, ta, tb, m, n, k, 1.5f, a.data(), lda, b.data(), ldb, beta, c.data(), ldc);
          for (int j = 0; j < n; ++j) {
            for (int i = 0; i < m; ++i) {
              const size_t idx = i + static_cast<size_t>(j) * ldc;
              ASSERT_NEAR(c[idx], ref[idx], 1e-4 * (std::abs(ref[idx]) + std::sqrt(k)))
                  << isa << " m" << m << " n" << n << " k" << k << " ta" << ta << " tb" << tb
                  << " beta" << beta << " at " << i << "," << j;
            }
          }
          // Padding between columns is left alone.
          if (ldc > m) {
            ASSERT_EQ(std::isnan(c[m]), std::isnan(ref[m]));
          }
        }
      }
    }
  }
  EXPECT_GE(kernels, 1);
  std::printf("GEMM kernel in use: %s\n", GemmIsa());
}

// The inference kernel (nn/dense.h) against a double-precision reference of
// the same network, for every kernel here: odd layer widths (padding to 16),
// every column-block remainder, one column, none, and the actor's shape.
TEST(PackedMlpTest, EveryAvailableKernelMatchesReferenceForward) {
  std::mt19937_64 rng(7);
  int kernels = 0;
  for (const char* isa : {"generic", "avx2", "avx512"}) {
    if (!GemmIsaAvailable(isa)) continue;
    ++kernels;
    for (const std::vector<int>& sizes :
         {std::vector<int>{60, 256, 256, 2}, {7, 33, 5, 3}, {1, 17}, {40, 16, 48, 1}}) {
      Mlp net(sizes);
      net.InitUniform(&rng);
      // (InitUniform draws the biases too; inputs of scale 2 make ReLUs cut.)
      const PackedMlp packed(net);
      ASSERT_EQ(packed.input_dim(), sizes.front());
      ASSERT_EQ(packed.output_dim(), sizes.back());
      for (int n : {0, 1, 2, 5, 6, 7, 11, 12, 13, 46}) {
        Eigen::MatrixXf x = RandomMatrix(sizes.front(), n, &rng, 2.0f), y;
        packed.ForwardWith(isa, x, &y);
        ASSERT_EQ(y.rows(), sizes.back());
        ASSERT_EQ(y.cols(), n);
        // Reference: the layers in double, W column-major then bias.
        std::vector<float> params(net.NumParams());
        net.GetParams(params.data());
        Eigen::MatrixXd h = x.cast<double>();
        for (int l = 0; l < net.num_layers(); ++l) {
          Eigen::Map<const Eigen::MatrixXf> w(params.data() + net.WeightOffset(l), sizes[l + 1],
                                              sizes[l]);
          Eigen::Map<const Eigen::VectorXf> b(params.data() + net.BiasOffset(l), sizes[l + 1]);
          Eigen::MatrixXd next = w.cast<double>() * h;
          next.colwise() += b.cast<double>();
          if (l + 1 < net.num_layers()) next = next.cwiseMax(0.0);
          h = next;
        }
        for (int j = 0; j < n; ++j) {
          for (int i = 0; i < sizes.back(); ++i) {
            ASSERT_NEAR(y(i, j), h(i, j), 1e-4 * (1.0 + std::abs(h(i, j))))
                << isa << " net " << sizes.size() << " layers, in " << sizes.front() << ", n " << n
                << " at " << i << "," << j;
          }
        }
        // And the training network's own forward agrees as closely.
        Eigen::MatrixXf y_mlp;
        net.Forward(x, &y_mlp);
        if (n > 0) {
          EXPECT_LE((y - y_mlp).cwiseAbs().maxCoeff(), 1e-4f * (1.0f + y_mlp.cwiseAbs().maxCoeff()))
              << isa;
        }
      }
    }
  }
  EXPECT_GE(kernels, 1);
}

TEST(MlpTest, GradientCheckSingleLinearLayer) { CheckGradients({4, 3}, 1); }
TEST(MlpTest, GradientCheckTwoLayers) { CheckGradients({5, 7, 2}, 2); }
TEST(MlpTest, GradientCheckThreeLayersLikeActor) { CheckGradients({6, 8, 8, 2}, 3); }
TEST(MlpTest, GradientCheckFourLayers) { CheckGradients({3, 6, 5, 4, 1}, 4); }

TEST(MlpTest, BackwardWithoutParamGradsGivesSameInputGrad) {
  std::mt19937_64 rng(7);
  Mlp net({6, 8, 8, 1});
  net.InitUniform(&rng);
  Eigen::MatrixXf x = RandomMatrix(6, 9, &rng), dy = RandomMatrix(1, 9, &rng);
  MlpCache cache;
  Eigen::MatrixXf y, dx1, dx2;
  net.ForwardTrain(x, &cache, &y);
  std::vector<float> g(net.NumParams());
  net.Backward(cache, dy, g.data(), &dx1);
  net.Backward(cache, dy, nullptr, &dx2);
  EXPECT_TRUE(dx1.isApprox(dx2));
  std::vector<float> g2(net.NumParams());
  net.Backward(cache, dy, g2.data(), nullptr);
  EXPECT_EQ(g, g2);
}

TEST(MlpTest, ParamsLayoutIsWeightColumnMajorThenBias) {
  Mlp net({2, 3});
  ASSERT_EQ(net.NumParams(), 9u);
  // W = [[1,2],[3,4],[5,6]] column-major -> 1,3,5,2,4,6; b = 10,20,30.
  std::vector<float> p = {1, 3, 5, 2, 4, 6, 10, 20, 30};
  net.SetParams(p.data());
  Eigen::MatrixXf x(2, 1);
  x << 1, -1;
  Eigen::MatrixXf y;
  net.Forward(x, &y);
  EXPECT_FLOAT_EQ(y(0, 0), 1 - 2 + 10);
  EXPECT_FLOAT_EQ(y(1, 0), 3 - 4 + 20);
  EXPECT_FLOAT_EQ(y(2, 0), 5 - 6 + 30);
  std::vector<float> back(9);
  net.GetParams(back.data());
  EXPECT_EQ(back, p);
  EXPECT_EQ(net.BiasOffset(0), 6u);
}

TEST(AdamTest, FirstStepMovesEachParamByLrTimesSign) {
  Adam adam(3, 0.1f);
  std::vector<float> p = {1, 1, 1}, g = {2, -0.5f, 0};
  adam.Step(p.data(), g.data());
  EXPECT_NEAR(p[0], 0.9f, 1e-6);
  EXPECT_NEAR(p[1], 1.1f, 1e-6);
  EXPECT_NEAR(p[2], 1.0f, 1e-6);
  EXPECT_EQ(adam.t(), 1u);
}

TEST(AdamTest, MinimizesQuadraticAndRestoresState) {
  Adam adam(2, 0.05f);
  std::vector<float> p = {3, -2};
  for (int i = 0; i < 500; ++i) {
    std::vector<float> g = {2 * (p[0] - 1), 2 * (p[1] + 1)};
    adam.Step(p.data(), g.data());
  }
  EXPECT_NEAR(p[0], 1.0f, 0.05);
  EXPECT_NEAR(p[1], -1.0f, 0.05);
  Adam copy(2, 0.05f);
  copy.SetState(adam.m().data(), adam.v().data(), adam.t());
  std::vector<float> a = p, b = p, g = {0.3f, -0.7f};
  adam.Step(a.data(), g.data());
  copy.Step(b.data(), g.data());
  EXPECT_EQ(a, b);
}

mtc::v1::PolicyWeights MakeWeights(uint64_t seed = 11) {
  std::mt19937_64 rng(seed);
  Mlp actor({4, 8, 8, 2});
  actor.InitUniform(&rng);
  return ToPolicyWeights(actor, 3, 10.0f, 4, 1);
}

TEST(PolicyTest, ToPolicyWeightsFillsEverything) {
  auto w = MakeWeights();
  EXPECT_EQ(w.version(), 3u);
  EXPECT_EQ(w.obs_dim(), 4u);
  EXPECT_EQ(w.act_dim(), 1u);
  ASSERT_EQ(w.layers_size(), 3);
  EXPECT_EQ(w.layers(0).in(), 4u);
  EXPECT_EQ(w.layers(2).out(), 2u);
  EXPECT_EQ(w.params_size(), 8 * 5 + 8 * 9 + 2 * 9);
  EXPECT_EQ(w.checksum(), Crc32(w.params().data(), w.params_size() * sizeof(float)));
  auto p = Policy::FromWeights(w);
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  EXPECT_EQ(p->version(), 3u);
  EXPECT_EQ(p->obs_dim(), 4);
  EXPECT_EQ(p->act_dim(), 1);
}

TEST(PolicyTest, RejectsBadWeightsNamingTheProblem) {
  auto expect_bad = [](mtc::v1::PolicyWeights w, const std::string& needle) {
    auto p = Policy::FromWeights(w);
    ASSERT_FALSE(p.ok()) << needle;
    EXPECT_EQ(p.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(p.status().message().find(needle), std::string::npos) << p.status().message();
  };
  auto w = MakeWeights();
  {
    auto b = w;
    b.set_checksum(b.checksum() ^ 1u);
    expect_bad(b, "checksum");
  }
  {
    auto b = w;
    b.set_params(5, std::nanf(""));
    b.set_checksum(ParamsChecksum(b.params().data(), b.params_size()));
    expect_bad(b, "params[5] is not finite");
  }
  {
    auto b = w;
    b.mutable_params()->RemoveLast();
    expect_bad(b, "params has");
  }
  {
    auto b = w;
    b.set_obs_dim(5);
    expect_bad(b, "obs_dim");
  }
  {
    auto b = w;
    b.set_act_dim(2);
    expect_bad(b, "2*act_dim");
  }
  {
    auto b = w;
    b.mutable_layers(1)->set_in(7);
    expect_bad(b, "layers[1].in");
  }
  {
    auto b = w;
    b.set_action_scale(0);
    expect_bad(b, "action_scale");
  }
}

TEST(PolicyTest, ActIsBoundedDeterministicAndMatchesForward) {
  auto w = MakeWeights();
  auto p = Policy::FromWeights(w);
  ASSERT_TRUE(p.ok());
  std::mt19937_64 rng(5);
  Eigen::MatrixXf obs = RandomMatrix(4, 64, &rng, 3.0f);
  Eigen::MatrixXf a_det, out;
  p->Act(obs, true, nullptr, &a_det);
  p->network().Forward(obs, &out);
  ASSERT_EQ(a_det.rows(), 1);
  ASSERT_EQ(a_det.cols(), 64);
  for (int j = 0; j < 64; ++j) EXPECT_NEAR(a_det(0, j), 10.0f * std::tanh(out(0, j)), 1e-5);

  std::mt19937_64 r1(9), r2(9);
  Eigen::MatrixXf s1, s2;
  p->Act(obs, false, &r1, &s1);
  p->Act(obs, false, &r2, &s2);
  EXPECT_EQ(s1, s2);
  EXPECT_LE(s1.maxCoeff(), 10.0f);
  EXPECT_GE(s1.minCoeff(), -10.0f);
  EXPECT_FALSE(s1.isApprox(a_det)) << "stochastic actions should differ from the mean";
}

TEST(PolicyTest, StochasticActionsFollowClampedStd) {
  // One linear layer from a constant input: mean = 0, log_std = bias.
  auto make = [](float log_std) {
    Mlp actor({1, 2});
    std::vector<float> params = {0, 0, 0, log_std};  // W = 0, b = (0, log_std)
    actor.SetParams(params.data());
    auto p = Policy::FromWeights(ToPolicyWeights(actor, 1, 1.0f, 1, 1));
    MTC_CHECK(p.ok(), p.status().ToString());
    return std::move(p).value();
  };
  Eigen::MatrixXf obs = Eigen::MatrixXf::Zero(1, 20000), a;
  std::mt19937_64 rng(1);
  make(0.5f).Act(obs, false, &rng, &a);
  Eigen::ArrayXf u = a.row(0).array().atanh();  // pre-squash value ~ N(0, e^0.5)
  EXPECT_NEAR(std::sqrt((u - u.mean()).square().mean()), std::exp(0.5), 0.05);
  // Above kLogStdMax (2) the std is clamped: log_std 5 acts exactly as 2.
  Eigen::MatrixXf a5, a2;
  std::mt19937_64 r5(3), r2(3);
  make(5.0f).Act(obs, false, &r5, &a5);
  make(kLogStdMax).Act(obs, false, &r2, &a2);
  EXPECT_EQ(a5, a2);
  Eigen::MatrixXf a_low, a_min;
  std::mt19937_64 rl(4), rm(4);
  make(-40.0f).Act(obs, false, &rl, &a_low);
  make(kLogStdMin).Act(obs, false, &rm, &a_min);
  EXPECT_EQ(a_low, a_min);
}

TEST(PolicyFileTest, RoundTripAndCorruptFilesRefused) {
  auto dir = std::filesystem::temp_directory_path() / ("mtc_nn_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  std::string path = (dir / "policy.pb").string();
  auto w = MakeWeights();
  ASSERT_TRUE(SavePolicyFile(path, w).ok());
  auto back = LoadPolicyFile(path);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->SerializeAsString(), w.SerializeAsString());

  auto missing = LoadPolicyFile((dir / "nope.pb").string());
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);

  std::string bytes = w.SerializeAsString();
  {
    std::ofstream f(path, std::ios::binary | std::ios::trunc);
    f.write(bytes.data(), static_cast<std::streamsize>(bytes.size() / 2));
  }
  auto truncated = LoadPolicyFile(path);
  ASSERT_FALSE(truncated.ok());
  EXPECT_NE(truncated.status().message().find(path), std::string::npos);
  {
    std::string flipped = bytes;
    flipped[flipped.size() / 2] ^= 0x40;  // inside the packed params
    std::ofstream f(path, std::ios::binary | std::ios::trunc);
    f.write(flipped.data(), static_cast<std::streamsize>(flipped.size()));
  }
  auto corrupt = LoadPolicyFile(path);
  ASSERT_FALSE(corrupt.ok());
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mtc::nn
