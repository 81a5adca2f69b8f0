// data_dir: QSHAPE_SOURCE_DIR and QSHAPE_BINARY_DIR (the source and build
// trees, from CMake, on this file only) are used only by programs run from
// the build tree.
#include "qshape/core/data_dir.hpp"

#include <algorithm>
#include <cstdlib>
#include <stdexcept>
#include <system_error>

#ifndef QSHAPE_SOURCE_DIR
#error "QSHAPE_SOURCE_DIR and QSHAPE_BINARY_DIR must be defined"
#endif

namespace qshape {

namespace fs = std::filesystem;

namespace {

// The directory of the running program ("" if /proc/self/exe cannot be read).
fs::path program_dir() {
  std::error_code error;
  const fs::path exe = fs::read_symlink("/proc/self/exe", error);
  return error ? fs::path() : exe.parent_path();
}

// True if `path` lies inside directory `dir` (both made canonical where they exist).
bool inside(const fs::path& path, const fs::path& dir) {
  std::error_code path_error, dir_error;
  const fs::path p = fs::weakly_canonical(path, path_error), d = fs::weakly_canonical(dir, dir_error);
  if (path_error || dir_error) return false;
  return std::mismatch(d.begin(), d.end(), p.begin(), p.end()).first == d.end();
}

}  // namespace

fs::path data_dir() {
  const char* chosen = std::getenv("QSHAPE_DATA_DIR");
  if (chosen != nullptr && *chosen) return chosen;
  const fs::path program = program_dir();
  const fs::path installed = program.empty() ? fs::path() : (program.parent_path() / "share" / "qshape");
  std::error_code error;
  if (!installed.empty() && fs::is_directory(installed / "presets", error)) return installed;
  if (!program.empty() && inside(program, QSHAPE_BINARY_DIR)) return fs::path(QSHAPE_SOURCE_DIR) / "data";
  return installed;
}

fs::path data_path(const std::string& relative) {
  const fs::path dir = data_dir();
  std::error_code error;
  if (!fs::is_directory(dir, error)) {
    const char* chosen = std::getenv("QSHAPE_DATA_DIR");
    throw std::runtime_error(chosen != nullptr && *chosen
                                 ? "QSHAPE_DATA_DIR '" + dir.string() + "' is not a directory"
                                 : "no qshape data directory (presets, tasks, grids): looked for '" + dir.string() +
                                       "' next to the program; set QSHAPE_DATA_DIR to the data directory");
  }
  return dir / relative;
}

fs::path tools_dir() {
  const fs::path dir = data_dir();
  std::error_code error;
  return fs::is_directory(dir / "tools", error) ? dir / "tools" : dir.parent_path() / "tools";
}

}  // namespace qshape
