// The results file of an experiment grid (layout, version 1:
// docs/results_layout.md): the grid config, per run the raw curves and
// attributes, the source models and Z, and per (cell, method) the summary
// curves on two x axes (episodes and environment steps). This header gives
// the pieces that do not depend on how runs are scheduled: the file header,
// the curves of one run, and the /summary group computed with qshape::stats.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "qshape/io/hdf5_io.hpp"
#include "qshape/io/run_file.hpp"
#include "qshape/core/stats.hpp"
#include "qshape/agents/training.hpp"

namespace qshape {

struct GridConfig;

inline constexpr std::string_view kResultsFormat = "qshape-results";
inline constexpr std::int64_t kResultsFormatVersion = 1;

// Marks `root` as a results file (qshape_format = "qshape-results", version
// 1) and stores the grid's name and full TOML text (attributes grid_name and
// grid_config).
void write_results_header(const h5::Group& root, const std::string& grid_name, const std::string& grid_config_text);

// The curves of each run: write_run_curves / read_run_curves (run_file.hpp).

// How the summary curves are computed.
struct SummaryOptions {
  std::size_t window = stats::kPaperWindow;  // centred moving average over episodes, per run
  std::size_t resamples = 2000;              // bootstrap resamples per point
  double confidence = 0.95;                  // level of ci_low / ci_high
  std::uint64_t seed = 0;                    // bootstrap seed (the same at every point)
  // Spacing of the steps axis: x = interval, 2 interval, ..., up to the
  // group's largest run budget (TrainCurves::steps), the last point being
  // the budget itself. 0: ceil(budget / step_points).
  std::int64_t step_interval = 0;
  std::int64_t step_points = 500;
};

// The runs of one method in one cell (pointers must stay valid during the call).
struct MethodCurves {
  std::string cell;    // HDF5 group name of the cell (no '/')
  std::string method;  // "scratch", "direct", "shaping", "direct+shaping" (or "source")
  std::vector<const TrainCurves*> runs;
};

// The summary curves of one group of runs, per axis.
struct MethodSummary {
  // x = episode number 1..E_max; each run's curve is the moving average of
  // its training returns (runs with fewer episodes stop early, see n_runs).
  stats::CurveSummary episodes;
  // x = the step grid; each run's smoothed curve resampled onto it
  // (stats::resample_on_steps: the last episode finished at or before x).
  stats::CurveSummary steps;
  // x = every evaluation step of any run; each run's mean greedy return at
  // that step (NaN where the run has no evaluation), not smoothed.
  stats::CurveSummary eval;
  std::int64_t step_interval = 0;
};

// Computes the summary curves of `runs` (may be empty: every axis empty).
MethodSummary summarise_method(const std::vector<const TrainCurves*>& runs, const SummaryOptions& options);

// Computes and writes /summary/<cell>/<method>/{episodes, steps, eval}/
// {x, mean, std, ci_low, ci_high, iqm, n_runs} for every group under `root`
// (creating /summary), with the options as attributes. If `grid` is given,
// each /summary/<cell> also gets the cell's algo, source_task, target_task,
// preset, source_steps and target_steps (a cell missing from the grid is an
// error). Throws if a (cell, method) pair appears twice.
void write_summary(const h5::Group& root, const std::vector<MethodCurves>& groups, const SummaryOptions& options,
                   const GridConfig* grid = nullptr);

}  // namespace qshape
