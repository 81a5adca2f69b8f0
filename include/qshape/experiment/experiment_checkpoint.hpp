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
#include <string>
#include <vector>

#include "qshape/experiment/experiment.hpp"

namespace qshape {

inline constexpr std::string_view kCheckpointFormat = "qshape-checkpoint";
// Version 2: source runs also store their optimiser states (/optimizer).
inline constexpr std::int64_t kCheckpointFormatVersion = 2;

// The checkpoint directory `qshape experiment --out F` uses: "F.runs".
std::filesystem::path default_checkpoint_dir(const std::filesystem::path& results_path);

// Saves one complete run of `grid` (throws std::invalid_argument for an
// outcome that is not Complete). The directory must exist.
void save_run_checkpoint(const std::filesystem::path& dir, const GridConfig& grid, std::size_t run_index,
                         const RunOutcome& outcome);

// Reads every run file of `dir` (none if the directory does not exist): one
// entry per grid run, filled for the runs found, marked resumed. Throws
// std::runtime_error naming the file for a file of another grid, or a run
// index or id that does not fit the grid. A damaged checkpoint (unreadable,
// truncated, a source without its Z file) is left out, to be run again, with
// a line in `warnings` naming it. Leftover temporaries of an interrupted
// write are ignored (remove_stale_temporaries_in cleans them).
std::vector<std::optional<RunOutcome>> load_run_checkpoints(const std::filesystem::path& dir, const GridConfig& grid,
                                                            std::vector<std::string>* warnings = nullptr);

// Removes the checkpoint files of `dir` (run_<index>.h5, run_<index>.z.h5 and
// their temporaries), then the directory itself if nothing else is in it.
// Each run file goes before its Z file, so that a removal stopped part-way
// leaves only whole runs and Z files that no run file claims.
void remove_run_checkpoints(const std::filesystem::path& dir);
// The files remove_run_checkpoints removes, in the order it removes them.
std::vector<std::filesystem::path> checkpoint_removal_order(const std::filesystem::path& dir);

// True if `results` is a readable results file of exactly `grid` (same grid
// text) in which every run is complete: the grid has nothing left to do.
bool results_are_finished(const std::filesystem::path& results, const GridConfig& grid);

}  // namespace qshape
