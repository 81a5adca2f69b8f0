// qshape report results.h5 [--png FIGURE.png] [--csv DIR [--force]] [--threshold-<algo|family> X] [--threshold KEY=X]
//               [--json FILE]
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <optional>

#include "commands.hpp"
#include "conventions.hpp"
#include "json.hpp"
#include "qshape/core/data_dir.hpp"
#include "qshape/io/hdf5_io.hpp"
#include "qshape/bench/nn_bench.hpp"
#include "qshape/experiment/report.hpp"
#include "qshape/experiment/tidy_results.hpp"
#include "qshape/io/output_guard.hpp"
#include "qshape/envs/task.hpp"

namespace qshape::cli {

namespace {

struct ReportCommandOptions {
  std::string results;
  std::string png;
  std::string csv;
  bool force = false;  // replace existing CSV files
  std::map<std::string, double> shortcuts;  // --threshold-<key>
  std::vector<std::string> thresholds;      // --threshold KEY=X
  std::size_t resamples = 10000;
  std::uint64_t seed = 0;
  bool compute = false;
  std::string json;  // --json FILE ("-": stdout)
};

// The task families ("acrobot", "pendulum"), from the built-in tasks.
std::vector<std::string> family_names() {
  std::vector<std::string> families;
  for (const auto& name : task_names()) {
    const std::string family = task_by_name(name).family_name();
    if (std::find(families.begin(), families.end(), family) == families.end()) families.push_back(family);
  }
  return families;
}

// What a --threshold KEY may name: an algorithm, a task family, or a cell of
// the results file (its /summary groups; none if the file cannot be read,
// which compute_report then reports).
std::vector<std::string> threshold_keys(const std::string& results) {
  std::vector<std::string> keys = algo_names();
  for (const auto& family : family_names()) keys.push_back(family);
  try {
    const auto root = h5::File::open(results).root();
    if (root.is_group("summary"))
      for (const auto& cell : root.open_group("summary").children()) keys.push_back(cell);
  } catch (const std::exception&) {
  }
  return keys;
}

std::string quote(const std::string& text) {
  std::string quoted = "'";
  for (char c : text) quoted += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return quoted + "'";
}

// Exit status of a /bin/sh command (-1 if it did not exit normally).
int shell(const std::string& command) {
  const int status = std::system(command.c_str());
  return status != -1 && WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// The interpreter of the figure: $QSHAPE_PYTHON, else /usr/bin/python3.
std::string plotting_python() {
  const char* chosen = std::getenv("QSHAPE_PYTHON");
  return chosen != nullptr && *chosen ? chosen : "/usr/bin/python3";
}

std::string plotting_script() { return (tools_dir() / "plot_results.py").string(); }

// The tidy tables --csv writes next to the report's files (the tables of qshape.read_results).
const std::vector<std::string> kTidyFiles{"runs.csv", "curves.csv"};

// Everything --png and --csv need, checked before the report is computed: the
// figure's directory and format, the plotting tools, the CSV directory and
// that none of its files exists unless --force.
void check_outputs(const std::string& png, const std::string& csv, bool force) {
  namespace fs = std::filesystem;
  if (!png.empty()) {
    const fs::path path(png);
    const fs::path dir = path.has_parent_path() ? path.parent_path() : fs::path(".");
    if (!fs::is_directory(dir)) throw std::runtime_error("--png " + png + ": no directory " + dir.string());
    const std::string ext = path.extension().string();
    if (ext != ".png" && ext != ".pdf" && ext != ".svg")
      throw UsageError("--png " + png + ": the extension must be one of .png, .pdf, .svg");
    const std::string python = plotting_python();
    if (!fs::exists(plotting_script())) throw std::runtime_error("--png: no plotting script " + plotting_script());
    if (!fs::exists(python))
      throw std::runtime_error("--png needs " + python +
                               " (with h5py and matplotlib: apt-get install python3-h5py python3-matplotlib)");
    if (shell(quote(python) + " -c 'import h5py, matplotlib, numpy' >/dev/null 2>&1") != 0)
      throw std::runtime_error("--png: " + python +
                               " cannot import h5py, matplotlib and numpy (apt-get install python3-h5py "
                               "python3-matplotlib)");
  }
  if (!csv.empty()) {
    const fs::path dir(csv);
    if (fs::exists(dir) && !fs::is_directory(dir))
      throw std::runtime_error("--csv " + csv + ": exists and is not a directory");
    const fs::path parent = dir.has_parent_path() ? dir.parent_path() : fs::path(".");
    if (!fs::is_directory(parent)) throw std::runtime_error("--csv " + csv + ": no directory " + parent.string());
    std::vector<std::string> files = report_csv_files();
    files.insert(files.end(), kTidyFiles.begin(), kTidyFiles.end());
    for (const std::string& file : files) check_not_existing("--csv", dir / file, force);
  }
}

// Draws the figure with tools/plot_results.py, with the aggregate panels from
// the report's CSV files in `stats` (check_outputs ran first).
void draw_figure(const std::string& results, const std::string& png, const std::string& stats) {
  const std::string python = plotting_python();
  const std::string script = plotting_script();
  const int code = shell(quote(python) + " " + quote(script) + " " + quote(results) + " --out " + quote(png) +
                         " --stats " + quote(stats) + " >&2");
  if (code != 0)
    throw std::runtime_error("--png: " + script + " failed (exit " + std::to_string(code) + ") drawing " + png);
}

void write_estimate(JsonWriter& j, const std::string& name, const Estimate& e) {
  j.key(name).begin_object().field("n", e.n).field("mean", e.mean).field("std", e.std);
  j.key("ci").begin_array().value(e.ci.low).value(e.ci.high).end_array().end_object();
}

void write_method(JsonWriter& j, const MethodReport& m) {
  j.begin_object().field("method", m.method).field("task", m.task).field("runs", m.runs).field("complete", m.complete);
  write_estimate(j, "final_return", m.final_return);
  write_estimate(j, "auc", m.auc);
  j.field("reached", m.reached)
      .field("median_steps_to_threshold", m.median_steps)
      .field("auc_from_step", m.auc_from_step)
      .field("auc_to_step", m.auc_to_step)
      .end_object();
}

// The report as JSON (schema: docs/cli.md, "report --json"); NaN is null.
void write_json(std::ostream& out, const Report& report, const ComputeReport* compute) {
  JsonWriter j(out);
  j.begin_object()
      .field("command", "report")
      .field("results", report.path)
      .field("grid_name", report.grid_name)
      .field("window", report.window)
      .field("resamples", report.resamples)
      .field("confidence", report.confidence);
  j.key("cells").begin_array();
  for (const CellReport& cell : report.cells) {
    j.begin_object()
        .field("name", cell.name)
        .field("algo", cell.algo)
        .field("source_task", cell.source_task)
        .field("target_task", cell.target_task)
        .field("threshold", cell.threshold);
    j.key("source");
    if (cell.source)
      write_method(j, *cell.source);
    else
      j.null();
    j.key("methods").begin_array();
    for (const MethodReport& m : cell.methods) write_method(j, m);
    j.end_array();
    j.key("comparisons").begin_array();
    for (const Comparison& c : cell.comparisons) {
      j.begin_object()
          .field("metric", c.metric)
          .field("method", c.method)
          .field("baseline", c.baseline)
          .field("n_method", c.n_method)
          .field("n_baseline", c.n_baseline)
          .field("mean_method", c.mean_method)
          .field("mean_baseline", c.mean_baseline)
          .field("difference", c.difference);
      j.key("ci").begin_array().value(c.ci.low).value(c.ci.high).end_array();
      j.field("probability_of_improvement", c.probability_of_improvement).end_object();
    }
    j.end_array().end_object();
  }
  j.end_array();
  j.key("runs").begin_array();
  for (const ReportRun& r : report.runs)
    j.begin_object()
        .field("index", r.index)
        .field("run_id", r.run_id)
        .field("cell", r.cell)
        .field("method", r.method)
        .field("role", r.role)
        .field("task", r.task)
        .field("status", r.status)
        .field("seed", r.seed)
        .field("final_return", r.final_return)
        .field("auc", r.auc)
        .field("steps_to_threshold", r.steps_to_threshold)
        .end_object();
  j.end_array();
  if (compute) {
    j.key("compute")
        .begin_object()
        .field("updates", compute->updates)
        .field("update_flops", compute->update_flops)
        .field("gemm_gflops", compute->gemm_gflops)
        .field("jobs", compute->jobs)
        .field("wall_time", compute->wall_time)
        .field("limit_seconds", compute->limit_seconds())
        .end_object();
  }
  j.end_object().finish();
}

void run(const ReportCommandOptions& o) {
  ReportOptions options;
  options.resamples = o.resamples;
  options.seed = o.seed;
  for (const auto& [key, value] : o.shortcuts) {
    if (!std::isfinite(value)) throw UsageError("--threshold-" + key + ": must be a finite number");
    options.thresholds[key] = value;
  }
  for (const std::string& entry : o.thresholds) {
    const auto eq = entry.find('=');
    if (eq == std::string::npos || eq == 0)
      throw UsageError("--threshold '" + entry + "': expected KEY=VALUE (KEY a cell, algo or family)");
    try {
      std::size_t used = 0;
      const double value = std::stod(entry.substr(eq + 1), &used);
      if (used != entry.size() - eq - 1) throw std::invalid_argument("trailing text");
      options.thresholds[entry.substr(0, eq)] = value;
    } catch (const std::exception&) {
      throw UsageError("--threshold '" + entry + "': '" + entry.substr(eq + 1) + "' is not a number");
    }
    if (!std::isfinite(options.thresholds[entry.substr(0, eq)]))
      throw UsageError("--threshold '" + entry + "': must be a finite number");
  }
  if (!o.thresholds.empty()) {
    const auto keys = threshold_keys(o.results);
    for (const auto& [key, value] : options.thresholds)
      if (std::find(keys.begin(), keys.end(), key) == keys.end())
        throw UsageError("--threshold " + key + "=...: " + unknown_name("key", key, keys) + "; a key is a cell, an "
                         "algorithm or a task family");
  }
  check_outputs(o.png, o.csv, o.force);
  JsonOutput json(o.json);
  const Report report = compute_report(o.results, options);
  // Read before any output is written, so that a file it refuses leaves no CSV behind.
  const TidyResults tidy = o.csv.empty() ? TidyResults{} : read_tidy_results(o.results);
  std::optional<ComputeReport> compute;
  if (o.compute) compute = compute_flop_limit(o.results, gemm_gflops_now());
  if (!json.to_stdout()) {
    print_report(std::cout, report);
    if (compute) print_compute_report(std::cout, *compute);
    std::cout.flush();
  }
  if (json.active()) write_json(json.stream(), report, compute ? &*compute : nullptr);
  if (!o.csv.empty()) {
    write_report_csv(o.csv, report);
    write_tidy_csv(std::filesystem::path(o.csv) / kTidyFiles[0], tidy.runs);
    write_tidy_csv(std::filesystem::path(o.csv) / kTidyFiles[1], tidy.curves);
    std::cerr << "wrote " << o.csv
              << "/{runs,curves,run_stats,summary,comparisons,aggregates,aggregate_comparisons,profiles}.csv\n";
  }
  if (!o.png.empty()) {
    if (!o.csv.empty()) return draw_figure(o.results, o.png, o.csv);
    // The aggregate panels read the report's CSV files: write them to a temporary directory.
    std::string dir = (std::filesystem::temp_directory_path() / "qshape_report_XXXXXX").string();
    if (mkdtemp(dir.data()) == nullptr) throw std::runtime_error("--png: cannot create a temporary directory");
    try {
      write_report_csv(dir, report);
      draw_figure(o.results, o.png, dir);
    } catch (...) {
      std::filesystem::remove_all(dir);
      throw;
    }
    std::filesystem::remove_all(dir);
  }
}

}  // namespace

void add_report_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("report", "Statistics and comparisons of a results file (final return, AUC, "
                                           "steps to threshold, with bootstrap CIs); optional CSV and figure");
  auto o = std::make_shared<ReportCommandOptions>();
  cmd->add_option("results", o->results, "results file written by qshape experiment")->required();
  cmd->add_option("--png", o->png, "also draw the figure (tools/plot_results.py, needs python3-h5py, matplotlib)");
  cmd->add_option("--csv", o->csv, "also write DIR/runs.csv and DIR/curves.csv (the runs and learning curves as tidy "
                                   "tables, as qshape.read_results), DIR/run_stats.csv, DIR/summary.csv, "
                                   "DIR/comparisons.csv and the aggregates");
  cmd->add_flag("--force", o->force, "replace existing files in the --csv directory");
  const auto algos = algo_names();
  std::vector<std::string> shortcut_keys = algos;
  for (const auto& family : family_names()) shortcut_keys.push_back(family);
  for (const std::string& name : shortcut_keys) {
    const bool algo = std::find(algos.begin(), algos.end(), name) != algos.end();
    cmd->add_option_function<double>(
        "--threshold-" + name, [o, name](double value) { o->shortcuts[name] = value; },
        std::string("threshold of the cells ") + (algo ? "of algorithm " : "whose target is ") + name +
            " (default: acrobot -100, pendulum -200)");
  }
  cmd->add_option("--threshold", o->thresholds, "KEY=X: threshold of a cell (by name), an algorithm (" + joined(algos) +
                  ") or a task family (" + joined(family_names()) + "); repeatable")
      ->allow_extra_args(false);
  cmd->add_option("--resamples", o->resamples, "bootstrap resamples per CI")
      ->transform(integer_in(1, 10'000'000))
      ->capture_default_str();
  cmd->add_option("--seed", o->seed, "bootstrap seed")->transform(integer_in(0, kUint64Max))->capture_default_str();
  cmd->add_option("--json", o->json, "also write the report as JSON to FILE ('-': stdout, in place of the text; "
                                     "schema: docs/cli.md)");
  cmd->add_flag("--compute", o->compute,
                "also measure a GEMM now and compare the grid's wall time with its FLOP limit (about 1 s)");
  cmd->callback([o] { run(*o); });
}

}  // namespace qshape::cli
