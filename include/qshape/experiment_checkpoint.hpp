// Checkpoints of an experiment grid: every run that completes is saved at
// once to its own file in a checkpoint directory, so that a grid stopped
// part-way (killed, out of time, a crash) loses at most the runs in flight.
// Running the same grid with the same directory loads those runs instead of
// training them again; since every run is a pure function of the grid and its
// seed, the resumed grid's results equal an uninterrupted run's (wall times
// aside).
//
// Directory layout (docs/results_layout.md, "Checkpoints"):
//   run_<index>.h5     one finished run: the attributes and curves a results
//                      file stores for it, and for a source its networks
//   run_<index>.z.h5   a source's Z, as a Z file (z_file.hpp)
// Each file is written atomically (a temporary renamed on success), the Z
// file before the run file, so a run file's presence means the run is whole.
// Every run file records the hash of the grid's text: a directory holding
// runs of another grid (or of an edited grid file) is refused, not mixed in.
#pragma once

#include <cstddef>
#include <filesystem>
#include <optional>
#include <vector>

#include "qshape/experiment.hpp"

namespace qshape {

inline constexpr std::string_view kCheckpointFormat = "qshape-checkpoint";
inline constexpr std::int64_t kCheckpointFormatVersion = 1;

// The checkpoint directory `qshape experiment --out F` uses: "F.runs".
std::filesystem::path default_checkpoint_dir(const std::filesystem::path& results_path);

// Saves one complete run of `grid` (throws std::invalid_argument for an
// outcome that is not Complete). The directory must exist.
void save_run_checkpoint(const std::filesystem::path& dir, const GridConfig& grid, std::size_t run_index,
                         const RunOutcome& outcome);

// Reads every run file of `dir` (none if the directory does not exist): one
// entry per grid run, filled for the runs found, marked resumed. Throws
// std::runtime_error naming the file for a file of another grid, a run index
// or id that does not fit the grid, or a malformed file. Leftover temporaries
// of an interrupted write are ignored.
std::vector<std::optional<RunOutcome>> load_run_checkpoints(const std::filesystem::path& dir, const GridConfig& grid);

// Removes the checkpoint files of `dir` (run_<index>.h5, run_<index>.z.h5 and
// their temporaries), then the directory itself if nothing else is in it.
void remove_run_checkpoints(const std::filesystem::path& dir);

}  // namespace qshape
