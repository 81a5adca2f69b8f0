// The runs and learning curves of a results file as two tidy tables, the
// ones the Python module's qshape.read_results returns (docs/python.md,
// "Results"), which `qshape report --csv` writes.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace qshape {

// A table of CSV fields, "" where a value is missing.
struct TidyTable {
  std::vector<std::string> columns;
  std::vector<std::vector<std::string>> rows;
};

// runs: one row per run in /runs order: `run` = i, every attribute of
// /runs/<i> its own column, the cell split into algo, source_task and
// target_task, the method label into base_method, potential,
// terminal_potential and direct_optimizer, and `episodes` (training
// episodes recorded); columns
// run, run_id, cell, role, algo, source_task, target_task, method,
// base_method, potential, terminal_potential, seed, task, status, message,
// episodes first, the other attributes after them in name order.
// curves: one row per training episode of every run (long format): run_id,
// cell, algo, source_task, target_task, method, potential, seed, episode
// (1, 2, ... within the run), end_step, return (raw), length.
struct TidyResults {
  TidyTable runs;
  TidyTable curves;
};

// Reads both tables; throws std::runtime_error naming the file if it is not
// a qshape results file of version 1, or a run's cell is described neither
// by /summary, the grid nor its runs (as read_results, which says how).
TidyResults read_tidy_results(const std::string& path);

// Writes a table as CSV: quoted where needed, integers in decimal, reals in
// shortest round-trip form always with a '.' or an exponent ("-500.0").
void write_tidy_csv(const std::filesystem::path& path, const TidyTable& table);

}  // namespace qshape
