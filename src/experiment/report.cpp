// compute_report / print_report / write_report_csv: the report of a results
// file. Definitions: include/qshape/experiment/report.hpp; columns: docs/results_layout.md.
#include "qshape/experiment/report.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <set>
#include <stdexcept>

#include "csv.hpp"
#include "qshape/experiment/experiment_config.hpp"
#include "qshape/io/hdf5_io.hpp"
#include "qshape/bench/nn_bench.hpp"
#include "qshape/experiment/results_file.hpp"

namespace qshape {

namespace {

namespace fs = std::filesystem;
constexpr double kInf = std::numeric_limits<double>::infinity();

// A run read from the file, with its curves if complete.
struct LoadedRun {
  ReportRun row;
  bool complete = false;
  TrainCurves curves;
};

// A (cell, method) group being computed: the runs and their per-run values.
struct Group {
  std::string method, task;
  std::vector<std::size_t> runs;  // indices into the loaded runs
  std::vector<double> auc, final_return;  // of the complete runs, in run order
  std::vector<std::int64_t> seeds;         // their seeds
};

std::string attr_or(const h5::Group& g, const char* name, const std::string& fallback) {
  return g.has_attr(name) ? g.attr_string(name) : fallback;
}

// The family prefix of a task name ("acrobot-restricted" -> "acrobot"), or "".
std::string family_of(const std::string& task) {
  for (const char* family : {"acrobot", "pendulum"})
    if (task.rfind(family, 0) == 0) return family;
  return "";
}

double threshold_for(const ReportOptions& options, const std::string& cell, const std::string& algo,
                     const std::string& task) {
  for (const std::string& key : {cell, algo, family_of(task)}) {
    const auto it = options.thresholds.find(key);
    if (!key.empty() && it != options.thresholds.end()) return it->second;
  }
  return default_threshold(task);
}

// Median of the steps to threshold of n runs, "never" (nullopt) counting as
// later than any step: the median is never unless at least half reach it.
std::optional<double> censored_median(std::vector<double> steps) {  // never = +inf
  if (steps.empty()) return std::nullopt;
  std::sort(steps.begin(), steps.end());
  const std::size_t n = steps.size();
  const double a = steps[(n - 1) / 2], b = steps[n / 2];
  if (!std::isfinite(a) || !std::isfinite(b)) return std::nullopt;
  return (a + b) / 2;
}

// Fills the runs' metrics and returns the group's MethodReport. `from_step`
// is the first environment step of the AUC range (the latest first episode
// of the runs of this cell and role).
MethodReport compute_group(const h5::Group& summary_cell, Group& g, std::vector<LoadedRun>& runs, double from_step,
                           std::int64_t window, double threshold, const ReportOptions& o, const std::string& file) {
  MethodReport m;
  m.method = g.method;
  m.task = g.task;
  m.runs = g.runs.size();
  std::vector<double> axis;
  for (std::size_t i : g.runs) {
    if (!runs[i].complete) continue;
    if (axis.empty()) {
      if (!summary_cell.exists(g.method + "/steps/x"))
        throw std::runtime_error(file + ": no /summary/" + runs[i].row.cell + "/" + g.method +
                                 "/steps/x (the report needs the summary's steps axis)");
      axis = summary_cell.read_1d<double>(g.method + "/steps/x");
    }
  }
  // The AUC's range: the axis points at or after from_step.
  std::vector<std::int64_t> grid;
  std::vector<double> xs;
  for (double x : axis) {
    if (!(x >= 0 && x < 0x1p63))
      throw std::runtime_error(file + ": a /summary/.../" + g.method + "/steps/x holds " + std::to_string(x) +
                               ", not a step count");
    if (x >= from_step) {
      grid.push_back(static_cast<std::int64_t>(x));
      xs.push_back(x);
    }
  }
  if (!xs.empty()) {
    m.auc_from_step = xs.front();
    m.auc_to_step = xs.back();
  }
  std::vector<double> steps;
  for (std::size_t i : g.runs) {
    LoadedRun& run = runs[i];
    if (!run.complete) continue;
    ++m.complete;
    const TrainCurves& c = run.curves;
    if (!c.evals.empty() && !c.evals.back().returns.empty()) run.row.final_return = c.evals.back().mean();
    std::vector<double> returns, ends;
    std::vector<std::int64_t> end_steps;
    for (const auto& e : c.episodes) {
      returns.push_back(e.episode_return);
      end_steps.push_back(e.end_step);
      ends.push_back(static_cast<double>(e.end_step));
    }
    const std::vector<double> smoothed = stats::moving_average(returns, static_cast<std::size_t>(window));
    if (!smoothed.empty() && !xs.empty()) {
      const std::vector<double> on_steps = stats::resample_on_steps(end_steps, smoothed, grid);
      if (std::all_of(on_steps.begin(), on_steps.end(), [](double v) { return std::isfinite(v); }))
        run.row.auc = stats::normalised_auc(xs, on_steps);
    }
    if (!smoothed.empty() && !std::isnan(threshold)) run.row.steps_to_threshold = stats::first_reach(ends, smoothed, threshold);
    steps.push_back(run.row.steps_to_threshold.value_or(kInf));
    if (run.row.steps_to_threshold) ++m.reached;
    g.auc.push_back(run.row.auc);
    g.final_return.push_back(run.row.final_return);
    g.seeds.push_back(run.row.seed);
  }
  if (!std::isnan(threshold)) m.median_steps = censored_median(steps);
  m.final_return = estimate(g.final_return, o.seed, o.resamples, o.confidence);
  m.auc = estimate(g.auc, o.seed, o.resamples, o.confidence);
  return m;
}

std::vector<double> finite(const std::vector<double>& v) {
  std::vector<double> out;
  for (double x : v)
    if (std::isfinite(x)) out.push_back(x);
  return out;
}

const std::vector<double>& values_of(const Group& g, const std::string& metric) {
  return metric == "auc" ? g.auc : g.final_return;
}

// The finite values of a group by seed; false if a seed appears twice.
bool by_seed(const Group& g, const std::string& metric, std::map<std::int64_t, double>& out) {
  const std::vector<double>& v = values_of(g, metric);
  for (std::size_t i = 0; i < v.size(); ++i)
    if (std::isfinite(v[i]) && !out.emplace(g.seeds[i], v[i]).second) return false;
  return true;
}

// Method a's and baseline b's finite values, paired by seed (in seed order)
// when both have exactly the same seeds, each once; else unpaired, in run order.
stats::CellPair pair_runs(const std::string& metric, const Group& a, const Group& b) {
  std::map<std::int64_t, double> x, y;
  stats::CellPair pair;
  const bool unique = by_seed(a, metric, x) && by_seed(b, metric, y);
  if (unique && !x.empty() && x.size() == y.size() &&
      std::equal(x.begin(), x.end(), y.begin(), [](const auto& p, const auto& q) { return p.first == q.first; })) {
    pair.paired = true;
    for (const auto& [seed, v] : x) pair.x.push_back(v);
    for (const auto& [seed, v] : y) pair.y.push_back(v);
  } else {
    pair.x = finite(values_of(a, metric));
    pair.y = finite(values_of(b, metric));
  }
  return pair;
}

Comparison compare(const std::string& metric, const Group& a, const Group& b, const ReportOptions& o) {
  const stats::CellPair pair = pair_runs(metric, a, b);
  const std::vector<double>& x = pair.x;
  const std::vector<double>& y = pair.y;
  Comparison c;
  c.metric = metric;
  c.method = a.method;
  c.baseline = b.method;
  c.n_method = x.size();
  c.n_baseline = y.size();
  c.paired = pair.paired;
  if (x.empty() || y.empty()) return c;
  c.mean_method = stats::mean(x);
  c.mean_baseline = stats::mean(y);
  c.difference = c.mean_method - c.mean_baseline;
  c.ci = pair.paired ? stats::bootstrap_paired_difference_ci(x, y, o.seed, o.resamples, o.confidence)
                     : stats::bootstrap_mean_difference_ci(x, y, o.seed, o.resamples, o.confidence);
  c.probability_of_improvement = stats::cell_probability_of_improvement(pair);
  return c;
}

// The aggregates being collected over the cells, for one metric.
struct AggregateWork {
  std::vector<std::string> methods;                             // first-seen order
  std::map<std::string, std::vector<std::vector<double>>> scores;  // method -> per cell
  std::vector<std::pair<std::string, std::string>> pairs;       // first-seen order
  std::map<std::pair<std::string, std::string>, std::vector<stats::CellPair>> cells;
};

// Adds one cell's groups to `work`: normalised scores and the compared pairs.
void collect_aggregates(AggregateWork& work, const std::string& metric, const std::string& cell,
                        const std::vector<Group>& targets, const std::vector<std::pair<std::string, std::string>>& pairs,
                        std::vector<std::string>& left_out) {
  double low = kInf, high = -kInf;
  for (const Group& g : targets)
    for (double v : values_of(g, metric))
      if (std::isfinite(v)) {
        low = std::min(low, v);
        high = std::max(high, v);
      }
  if (low < high) {
    for (const Group& g : targets) {
      std::vector<double> scores;
      for (double v : values_of(g, metric))
        if (std::isfinite(v)) scores.push_back((v - low) / (high - low));
      if (scores.empty()) continue;
      if (!work.scores.count(g.method)) work.methods.push_back(g.method);
      work.scores[g.method].push_back(std::move(scores));
    }
  } else if (low == high) {
    left_out.push_back(metric + ": " + cell);
  }
  const auto find = [&](const std::string& name) {
    return std::find_if(targets.begin(), targets.end(), [&](const Group& g) { return g.method == name; });
  };
  for (const auto& key : pairs) {
    stats::CellPair pair = pair_runs(metric, *find(key.first), *find(key.second));
    if (pair.x.empty() || pair.y.empty()) continue;
    if (!work.cells.count(key)) work.pairs.push_back(key);
    work.cells[key].push_back(std::move(pair));
  }
}

void finish_aggregates(Aggregates& out, const std::string& metric, const AggregateWork& work,
                       const ReportOptions& o) {
  for (const std::string& method : work.methods) {
    const std::vector<std::vector<double>>& cells = work.scores.at(method);
    AggregateMethod m;
    m.metric = metric;
    m.method = method;
    m.cells = cells.size();
    for (const auto& c : cells) m.runs += c.size();
    m.iqm = stats::aggregate_iqm(cells);
    m.ci = stats::stratified_bootstrap_iqm_ci(cells, o.seed, o.resamples, o.confidence);
    m.profile = stats::performance_profile(cells, out.taus);
    const stats::Band band = stats::stratified_bootstrap_profile_band(cells, out.taus, o.seed, o.resamples, o.confidence);
    m.profile_low = band.low;
    m.profile_high = band.high;
    out.methods.push_back(std::move(m));
  }
  for (const auto& key : work.pairs) {
    const std::vector<stats::CellPair>& cells = work.cells.at(key);
    AggregateComparison c;
    c.metric = metric;
    c.method = key.first;
    c.baseline = key.second;
    c.cells = cells.size();
    for (const auto& cell : cells) c.paired_cells += cell.paired;
    c.probability_of_improvement = stats::aggregate_probability_of_improvement(cells);
    c.ci = stats::stratified_bootstrap_improvement_ci(cells, o.seed, o.resamples, o.confidence);
    out.comparisons.push_back(std::move(c));
  }
}

// ---- text -------------------------------------------------------------------

std::string num(double v, const char* format = "%.1f") {
  if (std::isnan(v)) return "n/a";
  char text[64];
  std::snprintf(text, sizeof text, format, v);
  return text;
}

std::string with_ci(const Estimate& e, const char* format = "%.1f") {
  if (e.n == 0) return "n/a";
  return num(e.mean, format) + " [" + num(e.ci.low, format) + ", " + num(e.ci.high, format) + "]";
}

std::string steps_text(const std::optional<double>& s) { return s ? num(*s, "%.0f") : "never"; }

std::string csv_optional(const std::optional<double>& v) { return v ? csv::number(*v) : ""; }

void summary_row(csv::File& csv, const CellReport& cell, const MethodReport& m) {
  csv.row({cell.name, m.method, m.task, std::to_string(m.runs), std::to_string(m.complete),
           std::to_string(m.final_return.n), csv::number(m.final_return.mean), csv::number(m.final_return.ci.low),
           csv::number(m.final_return.ci.high), csv::number(m.final_return.std), std::to_string(m.auc.n),
           csv::number(m.auc.mean), csv::number(m.auc.ci.low), csv::number(m.auc.ci.high), csv::number(m.auc.std),
           csv::number(m.auc_from_step), csv::number(m.auc_to_step), csv::number(cell.threshold),
           std::to_string(m.reached), csv_optional(m.median_steps)});
}

std::string count(std::size_t n, const std::string& noun) {
  return std::to_string(n) + " " + noun + (n == 1 ? "" : "s");
}

// The aggregates across cells.
void print_aggregates(std::ostream& out, const Report& report, int mw, int pw, const std::string& level) {
  const Aggregates& a = report.aggregates;
  if (a.methods.empty() && a.comparisons.empty()) return;
  out << "\nacross cells (rliable): IQM of the runs' scores, each run min-max normalised within its cell over all\n"
      << "  its target runs (0 = the cell's worst run, 1 its best), with a " << level
      << " stratified bootstrap CI (runs resampled\n"
      << "  within cells); P(improvement) = the cells' probabilities of improvement averaged over cells\n";
  for (const std::string& cell : a.left_out) out << "  left out (all runs equal, no scale): " << cell << "\n";
  const auto cell_text = [](const AggregateMethod* m) {
    if (m == nullptr) return std::string("n/a");
    return num(m->iqm, "%.2f") + " [" + num(m->ci.low, "%.2f") + ", " + num(m->ci.high, "%.2f") + "] (" +
           count(m->cells, "cell") + ", " + count(m->runs, "run") + ")";
  };
  std::vector<std::string> methods;
  for (const AggregateMethod& m : a.methods)
    if (std::find(methods.begin(), methods.end(), m.method) == methods.end()) methods.push_back(m.method);
  char line[1024];
  std::snprintf(line, sizeof line, "  %-*s  %-38s  %s\n", mw, "method", "IQM AUC score", "IQM final score");
  out << line;
  for (const std::string& method : methods) {
    const AggregateMethod *auc = nullptr, *final_return = nullptr;
    for (const AggregateMethod& m : a.methods)
      if (m.method == method) (m.metric == "auc" ? auc : final_return) = &m;
    std::snprintf(line, sizeof line, "  %-*s  %-38s  %s\n", mw, method.c_str(), cell_text(auc).c_str(),
                  cell_text(final_return).c_str());
    out << line;
  }
  for (const AggregateComparison& c : a.comparisons) {
    const std::string name = c.method + " vs " + c.baseline;
    std::snprintf(line, sizeof line, "  %-*s %-6s P(improvement) %.2f [%.2f, %.2f] over %s (%zu paired by seed)\n",
                  pw, name.c_str(), c.metric == "auc" ? "AUC" : "final", c.probability_of_improvement, c.ci.low,
                  c.ci.high, count(c.cells, "cell").c_str(), c.paired_cells);
    out << line;
  }
}

}  // namespace

double default_threshold(const std::string& task) {
  const std::string family = family_of(task);
  if (family == "acrobot") return -100;
  if (family == "pendulum") return -200;
  return kReportNaN;
}

Estimate estimate(const std::vector<double>& values, std::uint64_t seed, std::size_t resamples, double confidence) {
  const std::vector<double> x = finite(values);
  Estimate e;
  e.n = x.size();
  if (x.empty()) return e;
  e.mean = stats::mean(x);
  e.std = stats::sample_std(x);
  e.ci = stats::bootstrap_mean_ci(x, seed, resamples, confidence);
  return e;
}

const std::vector<std::pair<std::string, std::string>>& report_comparison_pairs() {
  static const std::vector<std::pair<std::string, std::string>> pairs{
      {"shaping", "scratch"}, {"shaping", "direct"}, {"direct+shaping", "scratch"}};
  return pairs;
}

std::string method_base(const std::string& label) { return label.substr(0, label.find(':')); }

std::vector<std::pair<std::string, std::string>> comparison_pairs(const std::vector<std::string>& methods) {
  const std::set<std::string> present(methods.begin(), methods.end());
  std::vector<std::pair<std::string, std::string>> pairs;
  for (const auto& [method, baseline] : report_comparison_pairs())
    if (present.count(method) && present.count(baseline)) pairs.emplace_back(method, baseline);
  for (const std::string& variant : methods) {
    const std::string base = method_base(variant);
    if (base == variant) continue;
    if (present.count(base)) pairs.emplace_back(variant, base);
    for (const auto& [method, baseline] : report_comparison_pairs())
      if (method == base && present.count(baseline)) pairs.emplace_back(variant, baseline);
  }
  return pairs;
}

Report compute_report(const std::string& path, const ReportOptions& options) {
  Report report;
  report.path = path;
  report.resamples = options.resamples;
  report.confidence = options.confidence;
  const h5::File file = h5::File::open(path);  // names the path if missing or not HDF5
  const h5::Group root = file.root();
  try {
    h5::check_format(root, kResultsFormat, kResultsFormatVersion, kResultsFormatVersion);
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": not a qshape results file (" + e.what() + ")");
  }
  try {
    report.grid_name = attr_or(root, "grid_name", "");
    if (!root.is_group("runs")) throw std::runtime_error("no /runs group");
    if (!root.is_group("summary")) throw std::runtime_error("no /summary group");
    const h5::Group summary = root.open_group("summary");
    report.window = summary.has_attr("window") ? summary.attr_int("window")
                                               : static_cast<std::int64_t>(stats::kPaperWindow);

    // Every run, in index order.
    const h5::Group runs_group = root.open_group("runs");
    const std::size_t count = runs_group.children().size();
    std::vector<LoadedRun> runs(count);
    for (std::size_t i = 0; i < count; ++i) {
      const std::string name = std::to_string(i);
      if (!runs_group.is_group(name)) throw std::runtime_error("/runs has " + std::to_string(count) +
                                                               " members but no group /runs/" + name);
      const h5::Group g = runs_group.open_group(name);
      ReportRun& r = runs[i].row;
      r.index = i;
      r.cell = g.attr_string("cell");
      r.method = g.attr_string("method");
      r.role = attr_or(g, "role", r.method == "source" ? "source" : "target");
      r.run_id = attr_or(g, "run_id", r.cell + "/" + r.method + "/run" + name);
      r.task = attr_or(g, "task", "");
      r.status = attr_or(g, "status", "complete");
      r.seed = g.has_attr("seed") ? g.attr_int("seed") : 0;
      runs[i].complete = r.status == "complete";
      if (runs[i].complete) runs[i].curves = read_run_curves(g);
    }

    // Cells and their groups, in order of first appearance.
    struct CellWork {
      CellReport report;
      std::optional<Group> source;
      std::vector<Group> targets;
    };
    std::vector<CellWork> cells;
    for (const LoadedRun& run : runs) {
      const ReportRun& r = run.row;
      auto it = std::find_if(cells.begin(), cells.end(), [&](const CellWork& c) { return c.report.name == r.cell; });
      if (it == cells.end()) {
        cells.push_back({});
        it = cells.end() - 1;
        it->report.name = r.cell;
      }
      const h5::Group g = runs_group.open_group(std::to_string(r.index));
      if (it->report.algo.empty()) it->report.algo = attr_or(g, "algo", "");
      if (r.role == "source") {
        if (it->report.source_task.empty()) it->report.source_task = r.task;
        if (!it->source) it->source = Group{"source", r.task, {}, {}, {}, {}};
        it->source->runs.push_back(r.index);
      } else {
        if (it->report.target_task.empty()) it->report.target_task = r.task;
        if (it->report.source_task.empty()) it->report.source_task = attr_or(g, "source_task", "");
        auto m = std::find_if(it->targets.begin(), it->targets.end(), [&](const Group& t) { return t.method == r.method; });
        if (m == it->targets.end()) {
          it->targets.push_back(Group{r.method, r.task, {}, {}, {}, {}});
          m = it->targets.end() - 1;
        }
        m->runs.push_back(r.index);
      }
    }

    // The first step of the AUC range of a set of groups: the latest first
    // episode end of their complete runs.
    const auto first_common_step = [&](const std::vector<const Group*>& groups) {
      double step = 0;
      for (const Group* g : groups)
        for (std::size_t i : g->runs)
          if (runs[i].complete && !runs[i].curves.episodes.empty())
            step = std::max(step, static_cast<double>(runs[i].curves.episodes.front().end_step));
      return step;
    };

    AggregateWork aggregate_auc, aggregate_final;
    for (int k = 0; k <= 50; ++k) report.aggregates.taus.push_back(k / 50.0);
    for (CellWork& c : cells) {
      CellReport& cell = c.report;
      const std::string task = cell.target_task.empty() ? cell.source_task : cell.target_task;
      cell.threshold = threshold_for(options, cell.name, cell.algo, task);
      if (!summary.is_group(cell.name)) throw std::runtime_error("no /summary/" + cell.name + " group");
      const h5::Group summary_cell = summary.open_group(cell.name);
      if (c.source) {
        const double from = first_common_step({&*c.source});
        cell.source = compute_group(summary_cell, *c.source, runs, from, report.window, cell.threshold, options, path);
      }
      std::vector<const Group*> targets;
      for (const Group& g : c.targets) targets.push_back(&g);
      const double from = first_common_step(targets);
      for (Group& g : c.targets)
        cell.methods.push_back(compute_group(summary_cell, g, runs, from, report.window, cell.threshold, options, path));
      std::vector<std::string> names;
      for (const Group& g : c.targets) names.push_back(g.method);
      const auto pairs = comparison_pairs(names);
      const auto find = [&](const std::string& name) {
        return std::find_if(c.targets.begin(), c.targets.end(), [&](const Group& g) { return g.method == name; });
      };
      for (const auto& [method, baseline] : pairs)
        for (const char* metric : {"auc", "final_return"}) {
          Comparison cmp = compare(metric, *find(method), *find(baseline), options);
          if (cmp.n_method > 0 && cmp.n_baseline > 0) cell.comparisons.push_back(std::move(cmp));
        }
      collect_aggregates(aggregate_auc, "auc", cell.name, c.targets, pairs, report.aggregates.left_out);
      collect_aggregates(aggregate_final, "final_return", cell.name, c.targets, pairs, report.aggregates.left_out);
      report.cells.push_back(std::move(cell));
    }
    finish_aggregates(report.aggregates, "auc", aggregate_auc, options);
    finish_aggregates(report.aggregates, "final_return", aggregate_final, options);
    for (LoadedRun& run : runs) report.runs.push_back(std::move(run.row));
  } catch (const std::exception& e) {
    const std::string message = e.what();
    if (message.find(path) != std::string::npos) throw std::runtime_error(message);
    throw std::runtime_error(path + ": " + message);
  }
  return report;
}

void print_report(std::ostream& out, const Report& report) {
  std::size_t complete = 0;
  for (const ReportRun& r : report.runs) complete += r.status == "complete";
  const std::string level = num(100 * report.confidence, "%.0f") + "%";
  out << report.path << ": grid '" << report.grid_name << "', " << report.cells.size() << " cells, "
      << report.runs.size() << " runs (" << complete << " complete; only complete runs count)\n"
      << "  final  = mean return of a run's last greedy evaluation\n"
      << "  AUC    = mean of a run's W=" << report.window
      << " smoothed training return over environment steps (normalised AUC)\n"
      << "  reach  = runs whose smoothed training return reaches the threshold; median step (never = later than "
         "any)\n"
      << "  [a, b] = " << level << " bootstrap CI of the mean (" << report.resamples
      << " resamples); std = sample std over runs\n"
      << "  vs     = paired by seed where both methods have the same seeds (CI of the mean per-seed difference;\n"
      << "           P = share of seeds where the method is better, ties 1/2), else unpaired (said so)\n";
  // Columns as wide as the longest method label (variants such as shaping:random-embedding).
  std::size_t method_width = 16, pair_width = 26;
  for (const CellReport& cell : report.cells) {
    for (const MethodReport& m : cell.methods) method_width = std::max(method_width, m.method.size());
    for (const Comparison& c : cell.comparisons)
      pair_width = std::max(pair_width, c.method.size() + 4 + c.baseline.size());
  }
  const int mw = static_cast<int>(method_width), pw = static_cast<int>(pair_width);
  char line[1024];
  for (const CellReport& cell : report.cells) {
    out << "\n" << cell.name << "  (" << (cell.algo.empty() ? "?" : cell.algo) << ": " << cell.source_task << " -> "
        << cell.target_task << ", threshold " << num(cell.threshold, "%g");
    if (!cell.methods.empty())
      out << ", AUC over steps " << num(cell.methods.front().auc_from_step, "%.0f") << ".."
          << num(cell.methods.front().auc_to_step, "%.0f");
    out << ")\n";
    if (cell.source) {
      const MethodReport& s = *cell.source;
      out << "  source on " << s.task << ": final " << with_ci(s.final_return) << ", std "
          << num(s.final_return.std) << ", n " << s.final_return.n << "/" << s.runs << "\n";
    }
    if (!cell.methods.empty()) {
      std::snprintf(line, sizeof line, "  %-*s %5s  %-28s %7s  %-28s %7s  %7s %12s\n", mw, "method", "n",
                    ("final [" + level + " CI]").c_str(), "std", ("AUC [" + level + " CI]").c_str(), "std", "reach",
                    "median step");
      out << line;
    }
    for (const MethodReport& m : cell.methods) {
      const std::string n = std::to_string(m.complete) + "/" + std::to_string(m.runs);
      const std::string reach = std::isnan(cell.threshold) ? "n/a" : std::to_string(m.reached) + "/" + std::to_string(m.complete);
      std::snprintf(line, sizeof line, "  %-*s %5s  %-28s %7s  %-28s %7s  %7s %12s\n", mw, m.method.c_str(), n.c_str(),
                    with_ci(m.final_return).c_str(), num(m.final_return.std).c_str(), with_ci(m.auc).c_str(),
                    num(m.auc.std).c_str(), reach.c_str(),
                    std::isnan(cell.threshold) || m.complete == 0 ? "n/a" : steps_text(m.median_steps).c_str());
      out << line;
    }
    for (const Comparison& c : cell.comparisons) {
      const std::string name = c.method + " vs " + c.baseline;
      const std::string pairing = c.paired ? "paired by seed, n = " + std::to_string(c.n_method)
                                           : "unpaired: seeds differ, n " + std::to_string(c.n_method) + " vs " +
                                                 std::to_string(c.n_baseline);
      std::snprintf(line, sizeof line, "  %-*s %-6s difference %s [%s, %s], P(improvement) %.2f  (%s)\n", pw,
                    name.c_str(), c.metric == "auc" ? "AUC" : "final", num(c.difference, "%+.1f").c_str(),
                    num(c.ci.low, "%+.1f").c_str(), num(c.ci.high, "%+.1f").c_str(), c.probability_of_improvement,
                    pairing.c_str());
      out << line;
    }
  }
  print_aggregates(out, report, mw, pw, level);
}

const std::vector<std::string>& report_csv_files() {
  static const std::vector<std::string> files{"run_stats.csv",  "summary.csv", "comparisons.csv", "aggregates.csv",
                                              "aggregate_comparisons.csv", "profiles.csv"};
  return files;
}

void write_report_csv(const fs::path& dir, const Report& report) {
  std::error_code error;
  if (fs::exists(dir, error) && !fs::is_directory(dir, error))
    throw std::runtime_error("CSV directory " + dir.string() + " exists and is not a directory");
  fs::create_directories(dir, error);
  if (error) throw std::runtime_error("cannot create directory " + dir.string() + ": " + error.message());

  csv::File runs(dir / "run_stats.csv");
  runs.row({"run_id", "cell", "method", "seed", "status", "final_return", "auc", "steps_to_threshold"});
  for (const ReportRun& r : report.runs)
    runs.row({r.run_id, r.cell, r.method, std::to_string(r.seed), r.status, csv::number(r.final_return),
              csv::number(r.auc), csv_optional(r.steps_to_threshold)});
  runs.close();

  csv::File summary(dir / "summary.csv");
  summary.row({"cell", "method", "task", "runs", "complete", "final_n", "final_mean", "final_ci_low", "final_ci_high",
               "final_std", "auc_n", "auc_mean", "auc_ci_low", "auc_ci_high", "auc_std", "auc_from_step",
               "auc_to_step", "threshold", "reached", "median_steps_to_threshold"});
  for (const CellReport& cell : report.cells) {
    if (cell.source) summary_row(summary, cell, *cell.source);
    for (const MethodReport& m : cell.methods) summary_row(summary, cell, m);
  }
  summary.close();

  csv::File comparisons(dir / "comparisons.csv");
  comparisons.row({"cell", "metric", "method", "baseline", "n_method", "n_baseline", "mean_method", "mean_baseline",
                   "difference", "ci_low", "ci_high", "probability_of_improvement", "paired"});
  for (const CellReport& cell : report.cells)
    for (const Comparison& c : cell.comparisons)
      comparisons.row({cell.name, c.metric, c.method, c.baseline, std::to_string(c.n_method),
                       std::to_string(c.n_baseline), csv::number(c.mean_method), csv::number(c.mean_baseline),
                       csv::number(c.difference), csv::number(c.ci.low), csv::number(c.ci.high),
                       csv::number(c.probability_of_improvement), c.paired ? "1" : "0"});
  comparisons.close();

  const Aggregates& a = report.aggregates;
  csv::File aggregates(dir / "aggregates.csv");
  aggregates.row({"metric", "method", "cells", "runs", "iqm", "ci_low", "ci_high"});
  for (const AggregateMethod& m : a.methods)
    aggregates.row({m.metric, m.method, std::to_string(m.cells), std::to_string(m.runs), csv::number(m.iqm),
                    csv::number(m.ci.low), csv::number(m.ci.high)});
  aggregates.close();

  csv::File aggregate_comparisons(dir / "aggregate_comparisons.csv");
  aggregate_comparisons.row(
      {"metric", "method", "baseline", "cells", "paired_cells", "probability_of_improvement", "ci_low", "ci_high"});
  for (const AggregateComparison& c : a.comparisons)
    aggregate_comparisons.row({c.metric, c.method, c.baseline, std::to_string(c.cells), std::to_string(c.paired_cells),
                               csv::number(c.probability_of_improvement), csv::number(c.ci.low), csv::number(c.ci.high)});
  aggregate_comparisons.close();

  csv::File profiles(dir / "profiles.csv");
  profiles.row({"metric", "method", "tau", "fraction", "fraction_low", "fraction_high"});
  for (const AggregateMethod& m : a.methods)
    for (std::size_t t = 0; t < a.taus.size(); ++t)
      profiles.row({m.metric, m.method, csv::number(a.taus[t]), csv::number(m.profile[t]), csv::number(m.profile_low[t]),
                    csv::number(m.profile_high[t])});
  profiles.close();
}

namespace {

std::vector<Eigen::Index> net_sizes(Eigen::Index in, const std::vector<std::int64_t>& hidden, Eigen::Index out) {
  std::vector<Eigen::Index> sizes{in};
  sizes.insert(sizes.end(), hidden.begin(), hidden.end());
  sizes.push_back(out);
  return sizes;
}

// Counted FLOPs of one gradient step of a run with `config` on `task`.
double flops_per_update(const AlgoConfig& config, const Task& task) {
  const auto obs = static_cast<Eigen::Index>(task.obs_dim());
  if (const auto* dqn = std::get_if<DqnConfig>(&config))
    return dqn_update_flops(net_sizes(obs, dqn->net_arch, static_cast<Eigen::Index>(task.action_space.num_actions())),
                            dqn->batch_size);
  const auto& ac = std::get<ActorCriticConfig>(config);
  return actor_critic_update_flops(net_sizes(obs, ac.net_arch_actor, 1), net_sizes(obs + 1, ac.net_arch_critic, 1),
                                   ac.num_critics(), ac.policy_delay, ac.batch_size);
}

}  // namespace

ComputeReport compute_flop_limit(const std::string& path, double gemm_gflops_now) {
  const auto file = h5::File::open(path);
  const auto root = file.root();
  h5::check_format(root, kResultsFormat, 1, kResultsFormatVersion);
  const GridConfig grid = parse_grid_config(root.attr_string("grid_config"), path + ":grid_config");
  ComputeReport compute;
  compute.gemm_gflops_now = gemm_gflops_now;
  compute.gemm_from_grid = root.has_attr("gemm_gflops");
  compute.gemm_gflops = compute.gemm_from_grid ? root.attr_double("gemm_gflops") : gemm_gflops_now;
  if (compute.gemm_from_grid && root.exists("gemm_samples/gflops")) {
    const auto rates = root.read_1d<double>("gemm_samples/gflops");
    compute.gemm_samples = static_cast<std::int64_t>(rates.size());
    if (!rates.empty()) {
      const auto [low, high] = std::minmax_element(rates.begin(), rates.end());
      compute.gemm_gflops_min = *low;
      compute.gemm_gflops_max = *high;
    }
  }
  if (root.has_attr("jobs")) compute.jobs = root.attr_int("jobs");
  if (root.has_attr("grid_wall_time")) compute.wall_time = root.attr_double("grid_wall_time");
  if (root.has_attr("resumed_runs")) compute.resumed_runs = root.attr_int("resumed_runs");
  if (root.has_attr("grid_cpu_time")) compute.cpu_time = root.attr_double("grid_cpu_time");
  if (root.has_attr("host_steal_time") && root.has_attr("cpus")) {
    compute.steal_time = root.attr_double("host_steal_time");
    compute.cpus = root.attr_int("cpus");
  }
  const auto runs = root.open_group("runs");
  for (std::size_t i = 0; i < grid.runs.size(); ++i) {
    const auto run = runs.open_group(std::to_string(i));
    compute.run_time += run.attr_double("wall_time");  // failed runs kept a worker busy too
    if (run.attr_string("status") != "complete") continue;
    const RunSpec& spec = grid.runs[i];
    const CellSpec& cell = grid.cells[spec.cell];
    const std::int64_t updates = run.attr_int("updates");
    compute.updates += updates;
    compute.update_flops += static_cast<double>(updates) *
                            flops_per_update(spec.role == RunRole::Source ? cell.source_config : cell.target_config,
                                             find_task(spec.task, grid.user_tasks));
  }
  return compute;
}

void print_compute_report(std::ostream& out, const ComputeReport& c) {
  char line[512];
  if (c.wall_time <= 0) {
    std::snprintf(line, sizeof line,
                  "\ncompute: %lld gradient steps, %.1f TFLOP of updates; single-thread GEMM now %.1f GFLOP/s; FLOP "
                  "limit with %lld jobs %.1f s (the file does not record the grid's wall time)\n",
                  static_cast<long long>(c.updates), c.update_flops * 1e-12, c.gemm_gflops,
                  static_cast<long long>(c.jobs), c.limit_seconds());
    out << line;
    return;
  }
  char rate[200];
  if (c.gemm_from_grid && c.gemm_samples > 0)
    std::snprintf(rate, sizeof rate,
                  "single-thread GEMM %.1f GFLOP/s per job while the grid ran (time average of %lld samples, %.1f "
                  "to %.1f; %.1f now)",
                  c.gemm_gflops, static_cast<long long>(c.gemm_samples), c.gemm_gflops_min, c.gemm_gflops_max,
                  c.gemm_gflops_now);
  else if (c.gemm_from_grid)
    std::snprintf(rate, sizeof rate, "single-thread GEMM %.1f GFLOP/s per job while the grid ran (%.1f now)",
                  c.gemm_gflops, c.gemm_gflops_now);
  else
    std::snprintf(rate, sizeof rate, "single-thread GEMM now %.1f GFLOP/s", c.gemm_gflops);
  std::snprintf(line, sizeof line,
                "\ncompute: %lld gradient steps, %.1f TFLOP of updates; %s\n"
                "  FLOP limit with %lld jobs: %.1f s; the grid took %.1f s = %.2f x the limit\n",
                static_cast<long long>(c.updates), c.update_flops * 1e-12, rate, static_cast<long long>(c.jobs),
                c.limit_seconds(), c.wall_time, c.limit_seconds() > 0 ? c.wall_time / c.limit_seconds() : 0.0);
  out << line;
  // The share of the workers' time spent in runs; the rest is the grid's
  // serial start and end and the workers left without a run at the tail.
  // (Loaded runs carry their first wall times, so it would mean nothing.)
  if (c.resumed_runs == 0) {
    const double worker_time = c.wall_time * static_cast<double>(c.jobs);
    std::snprintf(line, sizeof line, "  workers busy with runs %.1f%% of the time (%.1f s of %lld x %.1f s)\n",
                  100.0 * c.run_time / worker_time, c.run_time, static_cast<long long>(c.jobs), c.wall_time);
    out << line;
  }
  // On a shared machine the wall time includes time the runs were ready but
  // the host ran someone else: the CPU time says how much they really got.
  if (c.cpu_time >= 0) {
    const double per_job = c.cpu_time / static_cast<double>(c.jobs);
    std::snprintf(line, sizeof line, "  CPU time: %.1f s, %.1f s per job = %.2f x the limit", c.cpu_time, per_job,
                  c.limit_seconds() > 0 ? per_job / c.limit_seconds() : 0.0);
    out << line;
    if (c.steal_time >= 0) {
      std::snprintf(line, sizeof line, "; the host took %.1f s of the %lld CPUs' %.1f s (steal, %.1f%%)",
                    c.steal_time, static_cast<long long>(c.cpus), c.wall_time * static_cast<double>(c.cpus),
                    100.0 * c.steal_time / (c.wall_time * static_cast<double>(c.cpus)));
      out << line;
    }
    out << '\n';
  }
  if (c.resumed_runs > 0)
    out << "  (" << c.resumed_runs
        << " runs were loaded from checkpoints, so the wall time covers only the others: the ratio understates "
           "the grid's cost)\n";
}

}  // namespace qshape
