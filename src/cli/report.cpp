// qshape report results.h5 [--png FIGURE.png] [--csv DIR] [--threshold-<algo|family> X] [--threshold KEY=X]
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <iostream>

#include "commands.hpp"
#include "qshape/nn_bench.hpp"
#include "qshape/report.hpp"

#ifndef QSHAPE_TOOLS_DIR
#error "QSHAPE_TOOLS_DIR (the tools/ directory holding plot_results.py) must be defined"
#endif

namespace qshape::cli {

namespace {

struct ReportCommandOptions {
  std::string results;
  std::string png;
  std::string csv;
  std::map<std::string, double> shortcuts;  // --threshold-<key>
  std::vector<std::string> thresholds;      // --threshold KEY=X
  std::size_t resamples = 10000;
  std::uint64_t seed = 0;
  bool compute = false;
};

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

// Draws the figure with tools/plot_results.py, with the aggregate panels from
// the report's CSV files in `stats`; $QSHAPE_PYTHON overrides /usr/bin/python3.
void draw_figure(const std::string& results, const std::string& png, const std::string& stats) {
  const char* chosen = std::getenv("QSHAPE_PYTHON");
  const std::string python = chosen != nullptr && *chosen ? chosen : "/usr/bin/python3";
  const std::string script = std::string(QSHAPE_TOOLS_DIR) + "/plot_results.py";
  if (!std::filesystem::exists(python))
    throw std::runtime_error("--png needs " + python +
                             " (with h5py and matplotlib: apt-get install python3-h5py python3-matplotlib)");
  if (!std::filesystem::exists(script)) throw std::runtime_error("--png: no plotting script " + script);
  if (shell(quote(python) + " -c 'import h5py, matplotlib, numpy' >/dev/null 2>&1") != 0)
    throw std::runtime_error("--png: " + python +
                             " cannot import h5py, matplotlib and numpy (apt-get install python3-h5py "
                             "python3-matplotlib)");
  const int code = shell(quote(python) + " " + quote(script) + " " + quote(results) + " --out " + quote(png) +
                         " --stats " + quote(stats) + " >&2");
  if (code != 0)
    throw std::runtime_error("--png: " + script + " failed (exit " + std::to_string(code) + ") drawing " + png);
}

void run(const ReportCommandOptions& o) {
  ReportOptions options;
  options.resamples = o.resamples;
  options.seed = o.seed;
  for (const auto& [key, value] : o.shortcuts) options.thresholds[key] = value;
  for (const std::string& entry : o.thresholds) {
    const auto eq = entry.find('=');
    if (eq == std::string::npos || eq == 0)
      throw std::invalid_argument("--threshold '" + entry + "': expected KEY=VALUE (KEY a cell, algo or family)");
    try {
      std::size_t used = 0;
      const double value = std::stod(entry.substr(eq + 1), &used);
      if (used != entry.size() - eq - 1) throw std::invalid_argument("trailing text");
      options.thresholds[entry.substr(0, eq)] = value;
    } catch (const std::exception&) {
      throw std::invalid_argument("--threshold '" + entry + "': '" + entry.substr(eq + 1) + "' is not a number");
    }
  }
  const Report report = compute_report(o.results, options);
  print_report(std::cout, report);
  if (o.compute) print_compute_report(std::cout, compute_flop_limit(o.results, gemm_gflops_now()));
  std::cout.flush();
  if (!o.csv.empty()) {
    write_report_csv(o.csv, report);
    std::cerr << "wrote " << o.csv
              << "/{runs,summary,comparisons,aggregates,aggregate_comparisons,profiles}.csv\n";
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
  cmd->add_option("--csv", o->csv, "also write DIR/runs.csv, DIR/summary.csv, DIR/comparisons.csv");
  for (const char* key : {"dqn", "td3", "ddpg", "acrobot", "pendulum"}) {
    const std::string name = key;
    const bool algo = name == "dqn" || name == "td3" || name == "ddpg";
    cmd->add_option_function<double>(
        "--threshold-" + name, [o, name](double value) { o->shortcuts[name] = value; },
        std::string("threshold of the cells ") + (algo ? "of algorithm " : "whose target is ") + name +
            " (default: acrobot -100, pendulum -200)");
  }
  cmd->add_option("--threshold", o->thresholds, "KEY=X: threshold of a cell (by name), algo or family; repeatable")
      ->allow_extra_args(false);
  cmd->add_option("--resamples", o->resamples, "bootstrap resamples per CI")->check(CLI::Range(1, 10000000))
      ->capture_default_str();
  cmd->add_option("--seed", o->seed, "bootstrap seed")->capture_default_str();
  cmd->add_flag("--compute", o->compute,
                "also measure a GEMM now and compare the grid's wall time with its FLOP limit (about 1 s)");
  cmd->callback([o] { run(*o); });
}

}  // namespace qshape::cli
