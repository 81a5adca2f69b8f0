// Which code the Highway kernels run: the environment steps, the float
// dense layers and the FMA-peak loop are compiled for several targets, and
// each call dispatches to the best of them that the CPU supports
// (docs/kernels.md, "Kernel targets").
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace qshape::kernels {

// Highway's name of the target the kernels run now: "AVX3_DL" (AVX-512 with
// VNNI and friends), "AVX3", "AVX2", "SSE4", "NEON", ...
std::string kernel_target();

// The targets the kernels were compiled for that the CPU supports, best
// first, as Highway's target bits (HWY_AVX2, ...): dispatch runs the first.
std::vector<std::int64_t> kernel_targets();

// Whether a target of kernel_targets has vectors (not Highway's scalar or
// 128-bit emulation fallbacks).
bool is_simd_target(std::int64_t target);

// Holds dispatch to the target of that name (one of kernel_targets) for the
// whole process: benchmarks time the code that other machines run with it.
// Throws std::invalid_argument naming the choices for any other name.
void hold_kernel_target(const std::string& name);

// The version of Highway the kernels were compiled with, "1.0.3".
std::string highway_version();

}  // namespace qshape::kernels
