// Which build of qshape is running: its version, the git commit it was
// built from, the compiler and flags, and the kernel target. Every file
// qshape writes records it (docs/hdf5_layout.md, "Provenance").
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace qshape {

struct BuildInfo {
  std::string version;        // the project version, "0.1.0"
  std::string git_commit;     // 12 hex digits of the commit configured at, "-dirty" appended if tracked files
                              // differed from it then; "unknown" outside a git checkout
  std::string compiler;       // "GNU 12.2.0"
  std::string compile_flags;  // "Release: -O3 -DNDEBUG -Wall ... -march=native": the library's build type and flags
  std::string kernel_target;  // the instruction set the library was compiled for and the Highway target that
                              // the float dense layers and the environment steps run on this CPU:
                              // "avx512; dense layers and env steps Highway AVX3_DL",
                              // "x86-64; dense layers and env steps Highway AVX2", ...
  std::string isa_features;   // the compiler's predefined ISA macros, "sse2 sse4.2 avx avx2 fma avx512f ..."
};

// This build's information, with the environment steps' target as dispatch
// picks it now.
BuildInfo build_info();

// Its fields as (name, value) pairs under the names files record them by:
// qshape_version, qshape_git_commit, qshape_compiler, qshape_compile_flags,
// qshape_kernel_target, qshape_isa_features.
std::vector<std::pair<std::string, std::string>> build_info_fields();

// The fields as one JSON object on one line.
std::string build_info_json();

}  // namespace qshape
