#include "qshape/results_file.hpp"

#include <algorithm>
#include <limits>
#include <set>
#include <stdexcept>

#include "qshape/experiment_config.hpp"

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

void write_run_curves(const h5::Group& run, const TrainCurves& curves) {
  const auto train = run.create_group("curves/train");
  const std::size_t e = curves.episodes.size();
  std::vector<double> returns(e), wall(e);
  std::vector<std::int64_t> lengths(e), end_steps(e);
  for (std::size_t i = 0; i < e; ++i) {
    returns[i] = curves.episodes[i].episode_return;
    lengths[i] = curves.episodes[i].length;
    end_steps[i] = curves.episodes[i].end_step;
    wall[i] = curves.episodes[i].wall_time;
  }
  train.write<double>("episode_return", returns);
  train.write<std::int64_t>("episode_length", lengths);
  train.write<std::int64_t>("end_step", end_steps);
  train.write<double>("wall_time", wall);

  const auto eval = run.create_group("curves/eval");
  const std::size_t k = curves.evals.empty() ? 0 : curves.evals.front().returns.size();
  std::vector<std::int64_t> steps;
  std::vector<double> means, all;
  for (const auto& r : curves.evals) {
    if (r.returns.size() != k)
      throw std::invalid_argument("write_run_curves: evaluations have different episode counts (" +
                                  std::to_string(r.returns.size()) + " and " + std::to_string(k) + ")");
    steps.push_back(r.step);
    means.push_back(r.returns.empty() ? kNaN : r.mean());
    all.insert(all.end(), r.returns.begin(), r.returns.end());
  }
  eval.write<std::int64_t>("step", steps);
  eval.write<double>("mean_return", means);
  eval.write<double>("returns", all, curves.evals.size(), k);

  run.set_attr_int("total_steps", curves.steps);
  run.set_attr_int("updates", curves.updates);
  run.set_attr_double("wall_time", curves.wall_time);
}

TrainCurves read_run_curves(const h5::Group& run) {
  TrainCurves curves;
  const auto returns = run.read_1d<double>("curves/train/episode_return");
  const auto lengths = run.read_1d<std::int64_t>("curves/train/episode_length");
  const auto end_steps = run.read_1d<std::int64_t>("curves/train/end_step");
  const auto wall = run.read_1d<double>("curves/train/wall_time");
  const std::size_t e = returns.size();
  if (lengths.size() != e || end_steps.size() != e || wall.size() != e)
    throw std::runtime_error(run.describe() + ": curves/train datasets differ in length");
  for (std::size_t i = 0; i < e; ++i) curves.episodes.push_back({returns[i], lengths[i], end_steps[i], wall[i]});
  const auto steps = run.read_1d<std::int64_t>("curves/eval/step");
  const auto all = run.read_2d<double>("curves/eval/returns");
  if (all.rows != steps.size())
    throw std::runtime_error(run.describe() + ": curves/eval/returns has " + std::to_string(all.rows) +
                             " rows but step has " + std::to_string(steps.size()));
  for (std::size_t v = 0; v < steps.size(); ++v)
    curves.evals.push_back({steps[v], std::vector<double>(all.values.begin() + static_cast<std::ptrdiff_t>(v * all.cols),
                                                          all.values.begin() + static_cast<std::ptrdiff_t>((v + 1) * all.cols))});
  curves.steps = run.attr_int("total_steps");
  curves.updates = run.attr_int("updates");
  curves.wall_time = run.attr_double("wall_time");
  return curves;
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
      cell.set_attr_string("algo", it->algo);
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
