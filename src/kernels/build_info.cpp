// build_info: the configured values (QSHAPE_BUILD_* definitions from CMake,
// on this file only), the ISA this library is compiled for and the target
// the dense layers and environment steps dispatch to.
#include "qshape/kernels/build_info.hpp"

#include "qshape/core/text.hpp"
#include "qshape/kernels/kernel_target.hpp"

#ifndef QSHAPE_BUILD_VERSION
#error "QSHAPE_BUILD_VERSION, QSHAPE_BUILD_GIT_COMMIT, QSHAPE_BUILD_COMPILER and QSHAPE_BUILD_FLAGS must be defined"
#endif

namespace qshape {

namespace {

// The ISA features this file, compiled with the library's flags, sees, lowest first.
const std::vector<std::string>& isa_features() {
  static const std::vector<std::string> features{
#ifdef __SSE2__
      "sse2",
#endif
#ifdef __SSE4_2__
      "sse4.2",
#endif
#ifdef __AVX__
      "avx",
#endif
#ifdef __AVX2__
      "avx2",
#endif
#ifdef __FMA__
      "fma",
#endif
#ifdef __AVX512F__
      "avx512f",
#endif
#ifdef __AVX512DQ__
      "avx512dq",
#endif
#ifdef __AVX512BW__
      "avx512bw",
#endif
#ifdef __AVX512VL__
      "avx512vl",
#endif
#ifdef __ARM_NEON
      "neon",
#endif
  };
  return features;
}

// The highest level of sse2, sse4.2, avx, avx2, avx512 among them, else the architecture.
std::string isa_level() {
  std::string level =
#if defined(__x86_64__)
      "x86-64";
#elif defined(__aarch64__)
      "aarch64";
#else
      "generic";
#endif
  for (const std::string& f : isa_features())
    if (f == "sse2" || f == "sse4.2" || f == "avx" || f == "avx2" || f == "avx512f") level = f == "avx512f" ? "avx512" : f;
  return level;
}

}  // namespace

BuildInfo build_info() {
  static const BuildInfo compiled = [] {
    std::string features;
    for (const std::string& f : isa_features()) features += (features.empty() ? "" : " ") + f;
    return BuildInfo{QSHAPE_BUILD_VERSION, QSHAPE_BUILD_GIT_COMMIT, QSHAPE_BUILD_COMPILER, QSHAPE_BUILD_FLAGS,
                     isa_level(), features.empty() ? "none" : features};
  }();
  BuildInfo info = compiled;
  // Read at each call: a benchmark may hold dispatch to another target.
  info.kernel_target += "; dense layers and env steps Highway " + kernels::highway_version() + " " +
                        kernels::kernel_target();
  return info;
}

std::vector<std::pair<std::string, std::string>> build_info_fields() {
  const BuildInfo b = build_info();
  return {{"qshape_version", b.version},         {"qshape_git_commit", b.git_commit},
          {"qshape_compiler", b.compiler},       {"qshape_compile_flags", b.compile_flags},
          {"qshape_kernel_target", b.kernel_target}, {"qshape_isa_features", b.isa_features}};
}

std::string build_info_json() {
  std::string json = "{";
  for (const auto& [name, value] : build_info_fields())
    json += (json.size() > 1 ? ", " : "") + json_quote(name) + ": " + json_quote(value);
  return json + "}";
}

}  // namespace qshape
