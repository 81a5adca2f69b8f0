// Where qshape finds its data (presets, tasks, grids: the source tree's
// data/, installed as <prefix>/share/qshape) and its Python tools.
#pragma once

#include <filesystem>
#include <string>

namespace qshape {

// The data directory, the first of: $QSHAPE_DATA_DIR if set and not empty;
// <the running program's directory>/../share/qshape if it has presets/ (an
// installed qshape, wherever its prefix was moved); the source tree's data/
// if the program runs from the build tree; else the installed location,
// which then does not exist. Never throws.
std::filesystem::path data_dir();

// data_dir() / relative; throws std::runtime_error naming where qshape
// looked if data_dir() is not a directory.
std::filesystem::path data_path(const std::string& relative);

// The Python tools (plot_results.py, ...): data_dir()/tools when installed,
// else the source tree's tools/ next to its data/.
std::filesystem::path tools_dir();

}  // namespace qshape
