#include "qshape/experiment/results_file.hpp"

#include <algorithm>
#include <limits>
#include <set>
#include <stdexcept>

#include "qshape/experiment/experiment_config.hpp"

namespace qshape {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

void write_curve_summary(const h5::Group& group, const stats::CurveSummary& s) {
  group.write<double>("x", s.x);
  group.write<double>("mean", s.mean);
  group.write<double>("std", s.std);
  group.write<double>("ci_low", s.ci_low);
  group.write<double>("ci_high", s.ci_high);
  group.write<double>("iqm", s.iqm);
  group.write<std::int64_t>("n_runs", s.n_runs);
}

// The largest budget of the runs: their steps, or the last end step if larger.
std::int64_t budget_of(const std::vector<const TrainCurves*>& runs) {
  std::int64_t budget = 0;
  for (const TrainCurves* run : runs) {
    budget = std::max(budget, run->steps);
    if (!run->episodes.empty()) budget = std::max(budget, run->episodes.back().end_step);
  }
  return budget;
}

}  // namespace

void write_results_header(const h5::Group& root, const std::string& grid_name, const std::string& grid_config_text) {
  h5::write_format(root, kResultsFormat, kResultsFormatVersion);
  root.set_attr_string("grid_name", grid_name);
  root.set_attr_string("grid_config", grid_config_text);
}

MethodSummary summarise_method(const std::vector<const TrainCurves*>& runs, const SummaryOptions& options) {
  if (options.step_interval < 0) throw std::invalid_argument("summarise_method: step_interval must be >= 0");
  if (options.step_interval == 0 && options.step_points <= 0)
    throw std::invalid_argument("summarise_method: step_points must be >= 1");
  MethodSummary out;

  // Episodes axis: per-run moving averages over episodes 1..E_max.
  std::vector<std::vector<double>> smoothed;
  std::size_t max_episodes = 0;
  for (const TrainCurves* run : runs) {
    std::vector<double> returns;
    for (const auto& e : run->episodes) returns.push_back(e.episode_return);
    smoothed.push_back(stats::moving_average(returns, options.window));
    max_episodes = std::max(max_episodes, returns.size());
  }
  std::vector<double> episode_x(max_episodes);
  for (std::size_t i = 0; i < max_episodes; ++i) episode_x[i] = static_cast<double>(i + 1);
  out.episodes = stats::summarise_curves(smoothed, episode_x, options.seed, options.resamples, options.confidence);

  // Steps axis: the smoothed curves resampled onto a common grid.
  const std::int64_t budget = budget_of(runs);
  std::vector<std::int64_t> grid;
  if (budget > 0) {
    out.step_interval = options.step_interval > 0 ? options.step_interval
                                                  : std::max<std::int64_t>(1, (budget + options.step_points - 1) /
                                                                                  options.step_points);
    for (std::int64_t x = out.step_interval; x < budget; x += out.step_interval) grid.push_back(x);
    grid.push_back(budget);
  }
  std::vector<std::vector<double>> on_steps;
  for (std::size_t r = 0; r < runs.size(); ++r) {
    std::vector<std::int64_t> ends;
    for (const auto& e : runs[r]->episodes) ends.push_back(e.end_step);
    on_steps.push_back(stats::resample_on_steps(ends, smoothed[r], grid));
  }
  const std::vector<double> step_x(grid.begin(), grid.end());
  out.steps = stats::summarise_curves(on_steps, step_x, options.seed, options.resamples, options.confidence);

  // Evaluation axis: the union of evaluation steps.
  std::set<std::int64_t> eval_steps;
  for (const TrainCurves* run : runs)
    for (const auto& v : run->evals) eval_steps.insert(v.step);
  const std::vector<std::int64_t> eval_grid(eval_steps.begin(), eval_steps.end());
  std::vector<std::vector<double>> eval_curves;
  for (const TrainCurves* run : runs) {
    std::vector<double> curve(eval_grid.size(), kNaN);
    for (const auto& v : run->evals) {
      const auto k = static_cast<std::size_t>(std::lower_bound(eval_grid.begin(), eval_grid.end(), v.step) -
                                              eval_grid.begin());
      if (!v.returns.empty()) curve[k] = v.mean();
    }
    eval_curves.push_back(std::move(curve));
  }
  const std::vector<double> eval_x(eval_grid.begin(), eval_grid.end());
  out.eval = stats::summarise_curves(eval_curves, eval_x, options.seed, options.resamples, options.confidence);
  return out;
}

void write_summary(const h5::Group& root, const std::vector<MethodCurves>& groups, const SummaryOptions& options,
                   const GridConfig* grid) {
  std::set<std::pair<std::string, std::string>> seen;
  for (const auto& g : groups) {
    if (g.cell.empty() || g.cell.find('/') != std::string::npos || g.method.empty() ||
        g.method.find('/') != std::string::npos)
      throw std::invalid_argument("write_summary: cell '" + g.cell + "' and method '" + g.method +
                                  "' must be non-empty and contain no '/'");
    if (!seen.insert({g.cell, g.method}).second)
      throw std::invalid_argument("write_summary: cell '" + g.cell + "' method '" + g.method + "' appears twice");
    for (const TrainCurves* run : g.runs)
      if (run == nullptr) throw std::invalid_argument("write_summary: a null run in " + g.cell + "/" + g.method);
  }
  const h5::Group summary = root.exists("summary") ? root.open_group("summary") : root.create_group("summary");
  summary.set_attr_int("window", static_cast<std::int64_t>(options.window));
  summary.set_attr_string("window_kind", "centred moving average over episodes, shrinking at the ends");
  summary.set_attr_int("resamples", static_cast<std::int64_t>(options.resamples));
  summary.set_attr_double("confidence", options.confidence);
  summary.set_attr_int("bootstrap_seed", static_cast<std::int64_t>(options.seed));
  for (const auto& g : groups) {
    const h5::Group cell = summary.exists(g.cell) ? summary.open_group(g.cell) : summary.create_group(g.cell);
    if (grid != nullptr && !cell.has_attr("algo")) {
      const auto it = std::find_if(grid->cells.begin(), grid->cells.end(),
                                   [&](const CellSpec& c) { return c.name == g.cell; });
      if (it == grid->cells.end())
        throw std::invalid_argument("write_summary: cell '" + g.cell + "' is not a cell of grid " + grid->name);
      cell.set_attr_string("algo", algo_name(it->algo));
      cell.set_attr_string("source_task", it->source_task);
      cell.set_attr_string("target_task", it->target_task);
      cell.set_attr_string("preset", it->preset);
      cell.set_attr_int("source_steps", it->source_steps);
      cell.set_attr_int("target_steps", it->target_steps);
    }
    const MethodSummary s = summarise_method(g.runs, options);
    const h5::Group method = cell.create_group(g.method);
    method.set_attr_int("runs", static_cast<std::int64_t>(g.runs.size()));
    method.set_attr_int("window", static_cast<std::int64_t>(options.window));
    method.set_attr_int("resamples", static_cast<std::int64_t>(options.resamples));
    method.set_attr_double("confidence", options.confidence);
    method.set_attr_int("bootstrap_seed", static_cast<std::int64_t>(options.seed));
    write_curve_summary(method.create_group("episodes"), s.episodes);
    const h5::Group steps = method.create_group("steps");
    write_curve_summary(steps, s.steps);
    steps.set_attr_int("step_interval", s.step_interval);
    write_curve_summary(method.create_group("eval"), s.eval);
  }
}

}  // namespace qshape
