// The machine's float multiply-add peak on one thread: the limit that
// `qshape bench nn` reports the dense-layer products and updates against.
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace qshape::kernels {

// GFLOP/s of a register-only loop of independent float multiply-adds (no
// memory traffic) at the Highway target that dispatch picks now, timed on
// the calling thread's CPU clock for at least min_seconds.
double fma_peak_gflops(double min_seconds = 0.2);

// fma_peak_gflops at every SIMD target that dispatch may pick now (those this
// build holds and the CPU supports, or the one held by hold_kernel_target),
// best first, as {Highway target name, GFLOP/s}. It holds dispatch to each
// target in turn, so no other thread may run kernels meanwhile, and leaves
// dispatch as it found it.
std::vector<std::pair<std::string, double>> fma_peak_per_target(double min_seconds = 0.2);

}  // namespace qshape::kernels
