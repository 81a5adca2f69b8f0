// Statistics of learning curves across runs (docs/statistics.md): smoothing, spread, bootstrap CIs, areas,
// thresholds, comparisons unpaired and paired by seed, rliable aggregates, curves on a common step axis. Sums in
// index order; summaries of an empty sample throw std::invalid_argument; bootstraps draw from rng.hpp streams.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <vector>

namespace qshape::stats {

// The paper's moving-average window (centred, 7 episodes).
inline constexpr std::size_t kPaperWindow = 7;

// Centred moving average with an odd window W = 2h + 1:
//   out[i] = mean of x[j] for j in [i - h, i + h] intersected with [0, n).
// Edge rule: near the ends the window shrinks to the points that exist (it is
// NOT re-centred and NOT padded), so out[0] = mean(x[0..h]). W = 1 is the
// identity. Throws for an even or zero window. NaN entries propagate.
std::vector<double> moving_average(std::span<const double> x, std::size_t window = kPaperWindow);

// Arithmetic mean; throws if x is empty.
double mean(std::span<const double> x);

// Sample standard deviation sqrt(sum (x - mean)^2 / (n - 1)); NaN for n = 1
// (one run has no spread estimate); throws if x is empty.
double sample_std(std::span<const double> x);

// Interquartile mean with the rule of scipy.stats.trim_mean(x, 0.25), which
// rliable's IQM calls: sort x, drop g = floor(n / 4) values from each end and
// take the plain mean of the n - 2g values left. This is NOT the
// fractional-weight (interpolated 25%-75%) rule: with n = 5, g = 1 and the
// middle three count fully. For n < 4 nothing is dropped (IQM = mean).
// Throws if x is empty.
double iqm(std::span<const double> x);

// Quantile q in [0, 1] of x by linear interpolation between order statistics
// (numpy's default "linear" method, Hyndman-Fan type 7): with s sorted,
// position p = q (n - 1), value s[floor p] + (p - floor p)(s[floor p + 1] - s[floor p]).
// Throws if x is empty or q is outside [0, 1].
double quantile(std::span<const double> x, double q);

// A closed interval [low, high].
struct Interval {
  double low;
  double high;
};

// Percentile bootstrap confidence interval of the mean of x at level
// `confidence` (0.95: the 2.5% and 97.5% quantiles, rule of quantile()) of
// `resamples` bootstrap means. Resample b draws n indices uniformly with
// replacement from RandomStream(stream_key(seed, b, kBootstrapDomain)) with
// next_below(n), in order. n = 1 gives the degenerate [x0, x0]. Throws if x
// is empty, resamples = 0 or confidence is outside (0, 1).
Interval bootstrap_mean_ci(std::span<const double> x, std::uint64_t seed, std::size_t resamples = 10000,
                           double confidence = 0.95);

// Percentile bootstrap confidence interval of mean(x) - mean(y), x and y
// resampled independently (x from stream_key(seed, b, kBootstrapDomain),
// y from stream_key(seed, b, kBootstrapDomain + 1)). With n_x = n_y = 1 the
// interval is the degenerate [x0 - y0, x0 - y0]. Throws as bootstrap_mean_ci
// if either sample is empty.
Interval bootstrap_mean_difference_ci(std::span<const double> x, std::span<const double> y, std::uint64_t seed,
                                      std::size_t resamples = 10000, double confidence = 0.95);

// Domain (see rng.hpp stream_key) of the bootstrap streams.
inline constexpr std::uint64_t kBootstrapDomain = 0xB0075;

// ---- Paired comparisons ------------------------------------------------------
// x[i] and y[i] are the runs of two methods with the same seed (they share
// the source and the random streams), so the question is about the
// per-seed differences d[i] = x[i] - y[i].

// Percentile bootstrap CI of mean(d): resample b draws n pair indices
// uniformly with replacement from RandomStream(stream_key(seed, b,
// kPairedBootstrapDomain)) with next_below(n), in order, and takes the mean
// of those d's. n = 1 gives [d0, d0]. Throws if x and y differ in size or
// are empty, or as bootstrap_mean_ci for resamples and confidence.
Interval bootstrap_paired_difference_ci(std::span<const double> x, std::span<const double> y, std::uint64_t seed,
                                        std::size_t resamples = 10000, double confidence = 0.95);

// Paired probability of improvement: the share of pairs with x[i] > y[i],
// ties counting 1/2: (1 / n) sum_i [x_i > y_i] + 0.5 [x_i = y_i]. Throws if
// the sizes differ, a sample is empty or holds a NaN.
double paired_probability_of_improvement(std::span<const double> x, std::span<const double> y);

inline constexpr std::uint64_t kPairedBootstrapDomain = 0xB0077;

// ---- Aggregates across cells (rliable) -----------------------------------------
// cells[c] holds the (normalised) scores of one method's runs in cell c; a
// cell with no run is skipped. Stratified bootstrap: every resample draws,
// cell by cell in order, n_c runs with replacement from cell c's own runs
// (so every resample has every cell's share of runs), all from one stream
// per resample, RandomStream(stream_key(seed, b, kStratifiedBootstrapDomain + k)),
// k = 0 for the IQM, 1 for the probability of improvement, 2 for profiles.

// IQM of the runs of all cells pooled (rliable's aggregate IQM, rule of iqm()).
// Throws if no cell has a run.
double aggregate_iqm(std::span<const std::vector<double>> cells);

// Stratified percentile bootstrap CI of aggregate_iqm.
Interval stratified_bootstrap_iqm_ci(std::span<const std::vector<double>> cells, std::uint64_t seed,
                                     std::size_t resamples = 10000, double confidence = 0.95);

// One cell's runs of a method (x) and a baseline (y). paired: x[i] and y[i]
// share a seed (sizes equal); otherwise the runs are not matched.
struct CellPair {
  std::vector<double> x, y;
  bool paired = false;
};

// The cell's probability of improvement: paired_probability_of_improvement
// if paired, else probability_of_improvement (Mann-Whitney).
double cell_probability_of_improvement(const CellPair& cell);

// Probability of improvement across cells: the mean over cells of
// cell_probability_of_improvement (rliable: each task weighs the same).
// Throws if cells is empty or a cell has an empty sample.
double aggregate_probability_of_improvement(std::span<const CellPair> cells);

// Stratified bootstrap CI of aggregate_probability_of_improvement: per
// resample and cell in order, a paired cell draws n pair indices, an
// unpaired one n_x indices of x and then n_y of y.
Interval stratified_bootstrap_improvement_ci(std::span<const CellPair> cells, std::uint64_t seed,
                                             std::size_t resamples = 10000, double confidence = 0.95);

// Performance profile: for each tau, the fraction of the pooled runs of all
// cells whose score is > tau (rliable's run-score distribution). Throws if
// no cell has a run.
std::vector<double> performance_profile(std::span<const std::vector<double>> cells, std::span<const double> taus);

// Pointwise stratified percentile bootstrap band of performance_profile.
struct Band {
  std::vector<double> low, high;
};
Band stratified_bootstrap_profile_band(std::span<const std::vector<double>> cells, std::span<const double> taus,
                                       std::uint64_t seed, std::size_t resamples = 2000, double confidence = 0.95);

inline constexpr std::uint64_t kStratifiedBootstrapDomain = 0xB0078;  // and + 1, + 2

// Area under the curve (x, y) by the trapezoid rule, sum over i of
// (x[i+1] - x[i]) (y[i] + y[i+1]) / 2, in units of x times units of y
// (return x episodes, or return x steps). x must be strictly increasing,
// x and y of the same size >= 1 (one point: area 0), every y finite (cut the
// curve to where it is defined first); otherwise throws naming the problem.
double area_under_curve(std::span<const double> x, std::span<const double> y);

// Normalised AUC: area_under_curve / (x.back() - x.front()), the mean height
// of the curve over its x range, in return units, so that curves with
// different budgets compare. One point: y[0].
double normalised_auc(std::span<const double> x, std::span<const double> y);

// The first x[i] at which y[i] >= threshold (y is meant to be the smoothed
// curve, e.g. moving_average of the returns, or its resampled version), or
// std::nullopt if the curve never reaches it ("never"). NaN entries never
// reach. Throws if x and y differ in size or are empty.
std::optional<double> first_reach(std::span<const double> x, std::span<const double> y, double threshold);

// Probability of improvement of X over Y in the Mann-Whitney form,
//   P(X > Y) + 0.5 P(X = Y) = (1 / (n m)) sum_i sum_j [x_i > y_j] + 0.5 [x_i = y_j],
// over all n m pairs of runs. 0.5 means no difference. Throws if either is
// empty or holds a NaN.
double probability_of_improvement(std::span<const double> x, std::span<const double> y);

// A per-episode curve placed on a common axis of environment steps: out[k] is
// the value of the LAST episode that finished at or before grid[k]
// (end_steps[i] <= grid[k]; episodes that end on the same step: the later
// index wins), NaN before the first episode ended. end_steps must be
// non-decreasing and of the size of values (throws otherwise); grid may be
// in any order. Pass the smoothed curve as values to get the smoothed curve
// on steps (smoothing is over episodes, then resampling).
std::vector<double> resample_on_steps(std::span<const std::int64_t> end_steps, std::span<const double> values,
                                      std::span<const std::int64_t> grid);

// Per-point statistics across runs of curves on one x axis.
struct CurveSummary {
  std::vector<double> x;                // [P] the axis
  std::vector<double> mean;             // [P] mean over runs with a value at x (NaN if none)
  std::vector<double> std;              // [P] sample std over those runs (NaN if fewer than 2)
  std::vector<double> ci_low, ci_high;  // [P] bootstrap CI of the mean (bootstrap_mean_ci)
  std::vector<double> iqm;              // [P] IQM over those runs
  std::vector<std::int64_t> n_runs;     // [P] runs with a finite value at x
};

// Summarises runs point by point: curves[r][k] is run r at x[k]; a curve may
// be shorter than x (it has no value beyond its end) and NaN marks a missing
// value; each statistic at x[k] uses the runs with a finite value there.
// Every point's CI uses the same `seed`, so the bootstrap resamples the same
// run indices wherever all runs are present. Throws if a curve is longer
// than x, or if resamples or confidence are invalid.
CurveSummary summarise_curves(std::span<const std::vector<double>> curves, std::span<const double> x,
                              std::uint64_t seed, std::size_t resamples = 2000, double confidence = 0.95);

}  // namespace qshape::stats
