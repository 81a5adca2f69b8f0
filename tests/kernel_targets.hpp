// The Highway targets that the kernel tests run at: every SIMD target that
// the fast kernels were compiled for and the CPU supports (on an AVX-512 x86 machine AVX3_DL, AVX3, AVX2
// and SSE4, so that the code of machines without AVX-512 is tested here too),
// or the portable fallback where there is none.
#pragma once

#include <gtest/gtest.h>
#include <hwy/highway.h>

#include <cstdint>
#include <string>
#include <vector>

#include "qshape/kernels/kernel_target.hpp"

namespace qshape::test {

inline std::vector<std::int64_t> kernel_test_targets() {
  std::vector<std::int64_t> simd, all = kernels::kernel_targets();
  for (const std::int64_t t : all)
    if (kernels::is_simd_target(t)) simd.push_back(t);
  return simd.empty() ? all : simd;
}

// Whether the target has fused multiply-adds (x86: AVX2 and above; Arm: all).
inline bool target_has_fma(std::int64_t target) {
  return (target & (HWY_SSE4 | HWY_SSSE3 | HWY_EMU128 | HWY_SCALAR)) == 0;
}

// Calls f(target) with Highway's dispatch held to each target in turn, best
// first, then lifts the restriction.
template <class F>
void for_each_kernel_target(F f) {
  for (const std::int64_t target : kernel_test_targets()) {
    hwy::SetSupportedTargetsForTest(target);
    SCOPED_TRACE(std::string("Highway target ") + hwy::TargetName(target));
    f(target);
  }
  hwy::SetSupportedTargetsForTest(0);
}

}  // namespace qshape::test
