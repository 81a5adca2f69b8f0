// The report of an experiment grid, read from a results file: per cell each method's final return, AUC and steps
// to a threshold with bootstrap CIs, the method comparisons and the aggregates across cells. Definitions:
// docs/results_layout.md, "Report"; docs/statistics.md.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <map>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "qshape/core/stats.hpp"

namespace qshape {

// How the report is computed.
struct ReportOptions {
  // Thresholds of "steps to threshold". Key: a cell name, an algorithm
  // ("dqn", "td3", "ddpg") or a task family ("acrobot", "pendulum"); for a
  // cell the first found in that order wins, else default_threshold().
  std::map<std::string, double> thresholds;
  std::size_t resamples = 10000;  // bootstrap resamples of every CI
  double confidence = 0.95;       // level of every CI
  std::uint64_t seed = 0;         // bootstrap seed (the same for every CI)
};

// The default threshold of a task's family: acrobot -100 (Gymnasium's
// Acrobot-v1 reward threshold), pendulum -200 (a swing-up held upright for
// most of the episode); NaN (no threshold) for any other task. The family is
// the name's prefix ("acrobot-restricted" is acrobot).
double default_threshold(const std::string& task);

inline constexpr double kReportNaN = std::numeric_limits<double>::quiet_NaN();

// Mean, spread and CI of one quantity over runs; n = 0: every value NaN.
struct Estimate {
  std::size_t n = 0;
  double mean = kReportNaN;
  double std = kReportNaN;  // sample std; NaN for n < 2
  stats::Interval ci{kReportNaN, kReportNaN};
};

// Estimate of the finite values of `values` (NaNs are dropped).
Estimate estimate(const std::vector<double>& values, std::uint64_t seed, std::size_t resamples, double confidence);

// One run of the file, as the report sees it.
struct ReportRun {
  std::size_t index = 0;  // i of /runs/<i>
  std::string run_id, cell, method, role, task, status;
  std::int64_t seed = 0;
  double final_return = kReportNaN;         // NaN if not complete or no evaluation
  double auc = kReportNaN;                  // NaN if not complete or no episode
  std::optional<double> steps_to_threshold; // nullopt: never, or not complete
};

// The statistics of one (cell, method).
struct MethodReport {
  std::string method;
  std::string task;
  std::size_t runs = 0;      // runs in the file
  std::size_t complete = 0;  // of them complete
  Estimate final_return;
  Estimate auc;
  std::size_t reached = 0;                   // complete runs that reach the threshold
  std::optional<double> median_steps;        // nullopt: "never" (or no threshold)
  double auc_from_step = 0, auc_to_step = 0; // the AUC's range of environment steps
};

// "method vs baseline" on one metric ("auc" or "final_return").
struct Comparison {
  std::string metric, method, baseline;
  std::size_t n_method = 0, n_baseline = 0;
  double mean_method = kReportNaN, mean_baseline = kReportNaN;
  double difference = kReportNaN;                  // mean_method - mean_baseline (paired: the mean difference)
  stats::Interval ci{kReportNaN, kReportNaN};      // bootstrap CI of the difference
  double probability_of_improvement = kReportNaN;  // paired: share of seeds method > baseline, ties 1/2;
                                                   // unpaired: P(method run > baseline run) + P(=)/2
  bool paired = false;  // paired by seed (n_method = n_baseline = the seeds)
};

// The fixed pairs of the paper's methods: shaping vs scratch, shaping vs
// direct, direct+shaping vs scratch.
const std::vector<std::pair<std::string, std::string>>& report_comparison_pairs();

// The base of a method label: a variant "M:opts" (a method with non-default
// options, e.g. "shaping:shuffled", "direct:carry") has base M; a plain
// label is its own base.
std::string method_base(const std::string& label);

// The (method, baseline) pairs compared in a cell whose target methods are
// `methods` (in the grid's order): the fixed pairs present, in their order;
// then, per variant "M:opts" in order, "M:opts" vs M if M is present,
// followed by "M:opts" vs every baseline B of a fixed pair (M, B) present.
std::vector<std::pair<std::string, std::string>> comparison_pairs(const std::vector<std::string>& methods);

// Aggregates across cells, for one metric ("auc" or "final_return").
// Scores: a run's value min-max normalised within its cell, over the finite
// values of every complete target run of the cell (all methods):
// (v - min) / (max - min), so 0 is the cell's worst run and 1 its best. A
// cell whose runs all have the same value has no scale and is left out.
struct AggregateMethod {
  std::string metric, method;
  std::size_t cells = 0, runs = 0;  // cells with a scored run of the method, and runs
  double iqm = kReportNaN;          // stats::aggregate_iqm of the scores
  stats::Interval ci{kReportNaN, kReportNaN};  // stratified bootstrap CI
  std::vector<double> profile, profile_low, profile_high;  // at Aggregates::taus, with the band
};
// The probability of improvement of a pair averaged over the cells that
// have both (raw values: it does not depend on the normalisation).
struct AggregateComparison {
  std::string metric, method, baseline;
  std::size_t cells = 0, paired_cells = 0;  // cells counted, and of them paired by seed
  double probability_of_improvement = kReportNaN;
  stats::Interval ci{kReportNaN, kReportNaN};  // stratified bootstrap CI
};
struct Aggregates {
  std::vector<double> taus;  // the profiles' thresholds: 0, 0.02, ..., 1
  std::vector<AggregateMethod> methods;          // per metric (auc, final_return), methods in first-seen order
  std::vector<AggregateComparison> comparisons;  // per metric, pairs in first-seen order
  std::vector<std::string> left_out;             // "<metric>: <cell>" of cells without a scale
};

struct CellReport {
  std::string name, algo, source_task, target_task;
  double threshold = kReportNaN;  // NaN: none
  std::optional<MethodReport> source;  // the cell's source runs (on source_task)
  std::vector<MethodReport> methods;   // target methods, in the grid's order
  std::vector<Comparison> comparisons;
};

struct Report {
  std::string path, grid_name;
  std::int64_t window = 0;  // the /summary smoothing window
  std::size_t resamples = 0;
  double confidence = 0;
  std::vector<CellReport> cells;  // in the order of the runs
  std::vector<ReportRun> runs;    // every /runs/<i>, in order
  Aggregates aggregates;          // across the cells
};

// Reads a results file and computes the report. Throws std::runtime_error
// naming the file if it is missing, not a results file (qshape_format
// "qshape-results" version 1) or malformed.
Report compute_report(const std::string& path, const ReportOptions& options = {});

// Prints the report as text (one block per cell).
void print_report(std::ostream& out, const Report& report);

// The files write_report_csv writes, in its order.
const std::vector<std::string>& report_csv_files();

// Writes dir/run_stats.csv, dir/summary.csv, dir/comparisons.csv and the
// aggregates dir/aggregates.csv, dir/aggregate_comparisons.csv and
// dir/profiles.csv (creating dir if missing); throws naming the path on
// failure. Columns: docs/results_layout.md, "Report", and docs/statistics.md.
void write_report_csv(const std::filesystem::path& dir, const Report& report);

// The grid's compute next to the machine's limit: the FLOPs of every
// gradient step the complete runs took (counted as nn_bench.hpp counts them,
// from each run's resolved settings and `updates`) over the GEMM rate,
// against the grid's wall time.
struct ComputeReport {
  std::int64_t updates = 0;   // gradient steps of the complete runs
  double update_flops = 0;    // their counted FLOPs
  double gemm_gflops = 0;     // single-thread GEMM rate the limit is computed with
  double gemm_gflops_now = 0;    // the rate measured by the caller now (shown beside a stored one)
  bool gemm_from_grid = false;   // gemm_gflops is the rate the grid measured as it ran (root gemm_gflops)
  // How many samples that rate is the time average of, and their range
  // (/gemm_samples/gflops; 0 in files written before it was sampled
  // through the grid).
  std::int64_t gemm_samples = 0;
  double gemm_gflops_min = 0, gemm_gflops_max = 0;
  std::int64_t jobs = 1;      // --jobs the grid ran with (root attribute jobs)
  double wall_time = 0;       // seconds the grid took (root attribute grid_wall_time)
  std::int64_t resumed_runs = 0;  // runs loaded from checkpoints, not timed in wall_time
  // Wall seconds of all the runs, summed (run attribute wall_time; failed
  // runs count, they kept a worker busy): next to jobs * wall_time, how busy
  // the scheduler kept its workers.
  double run_time = 0;
  // What the machine gave the grid (root attributes grid_cpu_time,
  // host_steal_time and cpus; < 0 or 0 where the file does not record them).
  double cpu_time = -1;    // CPU seconds the process got
  double steal_time = -1;  // seconds the host took from the machine's CPUs meanwhile
  std::int64_t cpus = 0;
  // The FLOP limit: update_flops / (gemm_gflops * jobs), in seconds.
  double limit_seconds() const { return update_flops / (gemm_gflops * 1e9 * static_cast<double>(jobs)); }
};
// Reads the runs' updates and the grid text (re-parsed for the resolved
// settings) from a results file. The limit uses the GEMM rate the grid
// measured while it ran (root attribute gemm_gflops) if the file has one,
// else `gemm_gflops_now`.
ComputeReport compute_flop_limit(const std::string& path, double gemm_gflops_now);
// One paragraph: FLOPs, the limit, the wall time and their ratio.
void print_compute_report(std::ostream& out, const ComputeReport& compute);

}  // namespace qshape
