// Compiled like the Highway kernels (CMakeLists.txt), so that HWY_TARGETS
// here is the set they were compiled for.
#include "qshape/kernels/kernel_target.hpp"

#include <hwy/highway.h>

#include <stdexcept>

namespace qshape::kernels {

std::string kernel_target() { return hwy::TargetName(kernel_targets().front()); }

std::vector<std::int64_t> kernel_targets() { return hwy::SupportedAndGeneratedTargets(); }

bool is_simd_target(std::int64_t target) { return (target & (HWY_EMU128 | HWY_SCALAR)) == 0; }

void hold_kernel_target(const std::string& name) {
  std::string choices;
  for (const std::int64_t target : kernel_targets()) {
    if (name == hwy::TargetName(target)) {
      hwy::SetSupportedTargetsForTest(target);  // Highway's one way to restrict dispatch
      return;
    }
    choices += (choices.empty() ? "" : ", ") + std::string(hwy::TargetName(target));
  }
  throw std::invalid_argument("kernel target '" + name + "' is not one this build holds for this CPU: " + choices);
}

std::string highway_version() {
  return std::to_string(HWY_MAJOR) + "." + std::to_string(HWY_MINOR) + "." + std::to_string(HWY_PATCH);
}

}  // namespace qshape::kernels
