// The FMA-peak loop, compiled for every Highway target (as env_fast.cpp).
#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "fma_peak.cpp"  // found through this folder, added to the include path
#include <hwy/foreach_target.h>  // IWYU pragma: keep

#include <hwy/highway.h>

#ifndef QSHAPE_KERNELS_FMA_PEAK_ONCE
#define QSHAPE_KERNELS_FMA_PEAK_ONCE
#include <time.h>

#include <cstdint>

#include "qshape/kernels/fma_peak.hpp"
#include "qshape/kernels/kernel_target.hpp"

namespace qshape::kernels::fma_peak {

inline double thread_seconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

}  // namespace qshape::kernels::fma_peak
#endif  // QSHAPE_KERNELS_FMA_PEAK_ONCE

HWY_BEFORE_NAMESPACE();
namespace qshape::kernels::fma_peak::HWY_NAMESPACE {
namespace hn = hwy::HWY_NAMESPACE;

// kChains independent multiply-add chains: more than the 8 that keep two
// FMA pipes of 4 cycles' latency busy, and with the two constants within the
// 16 vector registers of SSE4 and AVX2.
double FmaPeak(double min_seconds) {
  constexpr int kChains = 12;
  constexpr long kSteps = 1 << 16;
  const hn::ScalableTag<float> d;
  using V = hn::Vec<decltype(d)>;
  V acc[kChains];
  for (int c = 0; c < kChains; ++c) acc[c] = hn::Set(d, 1.0f + 1e-3f * static_cast<float>(c));
  // x -> x a + b with a just below 1 stays finite and normal for ever.
  const V a = hn::Set(d, 0.999999f), b = hn::Set(d, 1e-6f);
  long steps = 0;
  const double start = thread_seconds();
  double elapsed = 0;
  do {
    for (long s = 0; s < kSteps; ++s)
      for (int c = 0; c < kChains; ++c) acc[c] = hn::MulAdd(acc[c], a, b);
    steps += kSteps;
    elapsed = thread_seconds() - start;
  } while (elapsed < min_seconds);
  V sum = acc[0];
  for (int c = 1; c < kChains; ++c) sum = hn::Add(sum, acc[c]);
  volatile float sink = hn::GetLane(sum);
  (void)sink;
  return 2.0 * kChains * static_cast<double>(hn::Lanes(d)) * static_cast<double>(steps) / elapsed * 1e-9;
}

}  // namespace qshape::kernels::fma_peak::HWY_NAMESPACE
HWY_AFTER_NAMESPACE();

#if HWY_ONCE
namespace qshape::kernels {

namespace fma_peak {
HWY_EXPORT(FmaPeak);
}  // namespace fma_peak

double fma_peak_gflops(double min_seconds) {
  using namespace fma_peak;
  return HWY_DYNAMIC_DISPATCH(FmaPeak)(min_seconds);
}

std::vector<std::pair<std::string, double>> fma_peak_per_target(double min_seconds) {
  std::vector<std::pair<std::string, double>> peaks;
  // The targets dispatch may pick now, as a mask: restoring it keeps a hold (hold_kernel_target) in force.
  std::int64_t allowed = 0;
  for (const std::int64_t target : kernel_targets()) {
    allowed |= target;
    if (!is_simd_target(target)) continue;
    hwy::SetSupportedTargetsForTest(target);
    peaks.emplace_back(hwy::TargetName(target), fma_peak_gflops(min_seconds));
  }
  hwy::SetSupportedTargetsForTest(allowed);
  return peaks;
}

}  // namespace qshape::kernels
#endif
