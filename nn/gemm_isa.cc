#include <spdlog/spdlog.h>

#include <cstdlib>
#include <string>

#include "common/status.h"
#include "nn/gemm.h"

namespace mtc::nn {
namespace detail {
using GemmFn = void (*)(bool, bool, int, int, int, float, const float*, int, const float*, int,
                        float, float*, int);
void GemmGeneric(bool, bool, int, int, int, float, const float*, int, const float*, int, float,
                 float*, int);
#if MTC_GEMM_X86_VARIANTS
void GemmAvx2(bool, bool, int, int, int, float, const float*, int, const float*, int, float, float*,
              int);
void GemmAvx512(bool, bool, int, int, int, float, const float*, int, const float*, int, float,
                float*, int);
#endif
}  // namespace detail

namespace {

struct Kernel {
  detail::GemmFn fn;
  const char* name;
};

bool HasAvx2() {
#if MTC_GEMM_X86_VARIANTS
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
  return false;
#endif
}

bool HasAvx512() {
#if MTC_GEMM_X86_VARIANTS
  return HasAvx2() && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
         __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bw");
#else
  return false;
#endif
}

Kernel Choose() {
  Kernel generic{&detail::GemmGeneric, "generic"};
#if MTC_GEMM_X86_VARIANTS
  const bool has_avx2 = HasAvx2(), has_avx512 = HasAvx512();
  Kernel avx2{&detail::GemmAvx2, "avx2"}, avx512{&detail::GemmAvx512, "avx512"};
  const char* env = std::getenv("MTC_GEMM_ISA");
  const std::string want = env ? env : "";
  if (want == "generic") return generic;
  if (want == "avx2") {
    if (has_avx2) return avx2;
    spdlog::warn("MTC_GEMM_ISA=avx2 but this CPU lacks AVX2/FMA; using the best available");
  } else if (want == "avx512") {
    if (has_avx512) return avx512;
    spdlog::warn("MTC_GEMM_ISA=avx512 but this CPU lacks AVX-512; using the best available");
  } else if (!want.empty()) {
    spdlog::warn("MTC_GEMM_ISA={} is not generic|avx2|avx512; ignored", want);
  }
  if (has_avx512) return avx512;
  if (has_avx2) return avx2;
#endif
  return generic;
}

const Kernel& Selected() {
  static const Kernel k = Choose();  // thread-safe initialization
  return k;
}

}  // namespace

void Gemm(bool trans_a, bool trans_b, int m, int n, int k, float alpha, const float* a, int lda,
          const float* b, int ldb, float beta, float* c, int ldc) {
  Selected().fn(trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
}

const char* GemmIsa() { return Selected().name; }

bool GemmIsaAvailable(const char* isa) {
  const std::string name = isa;
  if (name == "generic") return true;
  if (name == "avx2") return HasAvx2();
  if (name == "avx512") return HasAvx512();
  return false;
}

void GemmWith(const char* isa, bool trans_a, bool trans_b, int m, int n, int k, float alpha,
              const float* a, int lda, const float* b, int ldb, float beta, float* c, int ldc) {
  MTC_CHECK(GemmIsaAvailable(isa), std::string("GemmWith: kernel not available: ") + isa);
  const std::string name = isa;
  detail::GemmFn fn = &detail::GemmGeneric;
#if MTC_GEMM_X86_VARIANTS
  if (name == "avx2") fn = &detail::GemmAvx2;
  if (name == "avx512") fn = &detail::GemmAvx512;
#endif
  fn(trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
}

}  // namespace mtc::nn
