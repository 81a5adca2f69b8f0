#include "qshape/core/stats.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "qshape/core/rng.hpp"

namespace qshape::stats {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

void require_nonempty(std::span<const double> x, const char* function, const char* what = "sample") {
  if (x.empty()) throw std::invalid_argument(std::string(function) + ": empty " + what);
}

void check_bootstrap(std::size_t resamples, double confidence, const char* function) {
  if (resamples == 0) throw std::invalid_argument(std::string(function) + ": resamples must be at least 1");
  if (!(confidence > 0 && confidence < 1))
    throw std::invalid_argument(std::string(function) + ": confidence must be in (0, 1), got " +
                                std::to_string(confidence));
}

// Quantile of already sorted values (type 7).
double sorted_quantile(const std::vector<double>& s, double q) {
  const double position = q * static_cast<double>(s.size() - 1);
  const auto lower = static_cast<std::size_t>(std::floor(position));
  const std::size_t upper = std::min(lower + 1, s.size() - 1);
  const double fraction = position - static_cast<double>(lower);
  return s[lower] + fraction * (s[upper] - s[lower]);
}

// Mean of one bootstrap resample of x drawn from `stream`.
double resampled_mean(std::span<const double> x, RandomStream& stream) {
  double sum = 0;
  for (std::size_t k = 0; k < x.size(); ++k) sum += x[stream.next_below(x.size())];
  return sum / static_cast<double>(x.size());
}

Interval percentile_interval(std::vector<double>& values, double confidence) {
  std::sort(values.begin(), values.end());
  const double alpha = 1 - confidence;
  return {sorted_quantile(values, alpha / 2), sorted_quantile(values, 1 - alpha / 2)};
}

}  // namespace

std::vector<double> moving_average(std::span<const double> x, std::size_t window) {
  if (window == 0 || window % 2 == 0)
    throw std::invalid_argument("moving_average: the window must be odd and positive, got " + std::to_string(window));
  const std::size_t n = x.size();
  const std::size_t h = window / 2;
  std::vector<double> out(n);
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t begin = i >= h ? i - h : 0;
    const std::size_t end = std::min(n, i + h + 1);
    double sum = 0;
    for (std::size_t j = begin; j < end; ++j) sum += x[j];
    out[i] = sum / static_cast<double>(end - begin);
  }
  return out;
}

double mean(std::span<const double> x) {
  require_nonempty(x, "mean");
  double sum = 0;
  for (double v : x) sum += v;
  return sum / static_cast<double>(x.size());
}

double sample_std(std::span<const double> x) {
  require_nonempty(x, "sample_std");
  if (x.size() == 1) return kNaN;
  const double m = mean(x);
  double squares = 0;
  for (double v : x) squares += (v - m) * (v - m);
  return std::sqrt(squares / static_cast<double>(x.size() - 1));
}

double iqm(std::span<const double> x) {
  require_nonempty(x, "iqm");
  std::vector<double> s(x.begin(), x.end());
  std::sort(s.begin(), s.end());
  const std::size_t cut = s.size() / 4;
  return mean(std::span<const double>(s).subspan(cut, s.size() - 2 * cut));
}

double quantile(std::span<const double> x, double q) {
  require_nonempty(x, "quantile");
  if (!(q >= 0 && q <= 1)) throw std::invalid_argument("quantile: q must be in [0, 1], got " + std::to_string(q));
  std::vector<double> s(x.begin(), x.end());
  std::sort(s.begin(), s.end());
  return sorted_quantile(s, q);
}

Interval bootstrap_mean_ci(std::span<const double> x, std::uint64_t seed, std::size_t resamples, double confidence) {
  require_nonempty(x, "bootstrap_mean_ci");
  check_bootstrap(resamples, confidence, "bootstrap_mean_ci");
  std::vector<double> means(resamples);
  for (std::size_t b = 0; b < resamples; ++b) {
    RandomStream stream(stream_key(seed, b, kBootstrapDomain));
    means[b] = resampled_mean(x, stream);
  }
  return percentile_interval(means, confidence);
}

Interval bootstrap_mean_difference_ci(std::span<const double> x, std::span<const double> y, std::uint64_t seed,
                                      std::size_t resamples, double confidence) {
  require_nonempty(x, "bootstrap_mean_difference_ci", "first sample");
  require_nonempty(y, "bootstrap_mean_difference_ci", "second sample");
  check_bootstrap(resamples, confidence, "bootstrap_mean_difference_ci");
  std::vector<double> differences(resamples);
  for (std::size_t b = 0; b < resamples; ++b) {
    RandomStream sx(stream_key(seed, b, kBootstrapDomain));
    RandomStream sy(stream_key(seed, b, kBootstrapDomain + 1));
    const double mx = resampled_mean(x, sx);
    differences[b] = mx - resampled_mean(y, sy);
  }
  return percentile_interval(differences, confidence);
}

namespace {

void check_pairs(std::span<const double> x, std::span<const double> y, const char* function) {
  require_nonempty(x, function, "first sample");
  require_nonempty(y, function, "second sample");
  if (x.size() != y.size())
    throw std::invalid_argument(std::string(function) + ": paired samples of different sizes (" +
                                std::to_string(x.size()) + " and " + std::to_string(y.size()) + ")");
}

// [x > y] + 0.5 [x = y]; NaN refused.
double win(double a, double b, const char* function) {
  if (std::isnan(a) || std::isnan(b)) throw std::invalid_argument(std::string(function) + ": NaN in a sample");
  return a > b ? 1.0 : (a == b ? 0.5 : 0.0);
}

std::size_t pooled_size(std::span<const std::vector<double>> cells, const char* function) {
  std::size_t n = 0;
  for (const auto& c : cells) n += c.size();
  if (n == 0) throw std::invalid_argument(std::string(function) + ": no runs in any cell");
  return n;
}

// One stratified resample of the pooled runs: n_c draws from each cell c, in order.
void stratified_resample(std::span<const std::vector<double>> cells, RandomStream& stream, std::vector<double>& out) {
  out.clear();
  for (const auto& c : cells)
    for (std::size_t k = 0; k < c.size(); ++k) out.push_back(c[stream.next_below(c.size())]);
}

std::vector<double> pooled(std::span<const std::vector<double>> cells) {
  std::vector<double> out;
  for (const auto& c : cells) out.insert(out.end(), c.begin(), c.end());
  return out;
}

void check_cell_pairs(std::span<const CellPair> cells, const char* function) {
  if (cells.empty()) throw std::invalid_argument(std::string(function) + ": no cells");
  for (const CellPair& c : cells) {
    if (c.paired) check_pairs(c.x, c.y, function);
    require_nonempty(c.x, function, "first sample of a cell");
    require_nonempty(c.y, function, "second sample of a cell");
  }
}

}  // namespace

Interval bootstrap_paired_difference_ci(std::span<const double> x, std::span<const double> y, std::uint64_t seed,
                                        std::size_t resamples, double confidence) {
  check_pairs(x, y, "bootstrap_paired_difference_ci");
  check_bootstrap(resamples, confidence, "bootstrap_paired_difference_ci");
  std::vector<double> d(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) d[i] = x[i] - y[i];
  std::vector<double> means(resamples);
  for (std::size_t b = 0; b < resamples; ++b) {
    RandomStream stream(stream_key(seed, b, kPairedBootstrapDomain));
    means[b] = resampled_mean(d, stream);
  }
  return percentile_interval(means, confidence);
}

double paired_probability_of_improvement(std::span<const double> x, std::span<const double> y) {
  check_pairs(x, y, "paired_probability_of_improvement");
  double score = 0;
  for (std::size_t i = 0; i < x.size(); ++i) score += win(x[i], y[i], "paired_probability_of_improvement");
  return score / static_cast<double>(x.size());
}

double aggregate_iqm(std::span<const std::vector<double>> cells) {
  pooled_size(cells, "aggregate_iqm");
  return iqm(pooled(cells));
}

Interval stratified_bootstrap_iqm_ci(std::span<const std::vector<double>> cells, std::uint64_t seed,
                                     std::size_t resamples, double confidence) {
  pooled_size(cells, "stratified_bootstrap_iqm_ci");
  check_bootstrap(resamples, confidence, "stratified_bootstrap_iqm_ci");
  std::vector<double> values(resamples), sample;
  for (std::size_t b = 0; b < resamples; ++b) {
    RandomStream stream(stream_key(seed, b, kStratifiedBootstrapDomain));
    stratified_resample(cells, stream, sample);
    values[b] = iqm(sample);
  }
  return percentile_interval(values, confidence);
}

double cell_probability_of_improvement(const CellPair& cell) {
  return cell.paired ? paired_probability_of_improvement(cell.x, cell.y) : probability_of_improvement(cell.x, cell.y);
}

double aggregate_probability_of_improvement(std::span<const CellPair> cells) {
  check_cell_pairs(cells, "aggregate_probability_of_improvement");
  double sum = 0;
  for (const CellPair& c : cells) sum += cell_probability_of_improvement(c);
  return sum / static_cast<double>(cells.size());
}

Interval stratified_bootstrap_improvement_ci(std::span<const CellPair> cells, std::uint64_t seed,
                                             std::size_t resamples, double confidence) {
  check_cell_pairs(cells, "stratified_bootstrap_improvement_ci");
  check_bootstrap(resamples, confidence, "stratified_bootstrap_improvement_ci");
  std::vector<double> values(resamples);
  CellPair r;
  for (std::size_t b = 0; b < resamples; ++b) {
    RandomStream stream(stream_key(seed, b, kStratifiedBootstrapDomain + 1));
    double sum = 0;
    for (const CellPair& c : cells) {
      r.paired = c.paired;
      r.x.clear();
      r.y.clear();
      if (c.paired) {
        for (std::size_t k = 0; k < c.x.size(); ++k) {
          const std::size_t i = stream.next_below(c.x.size());
          r.x.push_back(c.x[i]);
          r.y.push_back(c.y[i]);
        }
      } else {
        for (std::size_t k = 0; k < c.x.size(); ++k) r.x.push_back(c.x[stream.next_below(c.x.size())]);
        for (std::size_t k = 0; k < c.y.size(); ++k) r.y.push_back(c.y[stream.next_below(c.y.size())]);
      }
      sum += cell_probability_of_improvement(r);
    }
    values[b] = sum / static_cast<double>(cells.size());
  }
  return percentile_interval(values, confidence);
}

namespace {

std::vector<double> profile_of(std::span<const double> runs, std::span<const double> taus) {
  std::vector<double> out(taus.size());
  for (std::size_t t = 0; t < taus.size(); ++t) {
    std::size_t above = 0;
    for (double v : runs) above += v > taus[t];
    out[t] = static_cast<double>(above) / static_cast<double>(runs.size());
  }
  return out;
}

}  // namespace

std::vector<double> performance_profile(std::span<const std::vector<double>> cells, std::span<const double> taus) {
  pooled_size(cells, "performance_profile");
  return profile_of(pooled(cells), taus);
}

Band stratified_bootstrap_profile_band(std::span<const std::vector<double>> cells, std::span<const double> taus,
                                       std::uint64_t seed, std::size_t resamples, double confidence) {
  pooled_size(cells, "stratified_bootstrap_profile_band");
  check_bootstrap(resamples, confidence, "stratified_bootstrap_profile_band");
  std::vector<std::vector<double>> per_tau(taus.size(), std::vector<double>(resamples));
  std::vector<double> sample;
  for (std::size_t b = 0; b < resamples; ++b) {
    RandomStream stream(stream_key(seed, b, kStratifiedBootstrapDomain + 2));
    stratified_resample(cells, stream, sample);
    const std::vector<double> p = profile_of(sample, taus);
    for (std::size_t t = 0; t < taus.size(); ++t) per_tau[t][b] = p[t];
  }
  Band band;
  for (auto& values : per_tau) {
    const Interval i = percentile_interval(values, confidence);
    band.low.push_back(i.low);
    band.high.push_back(i.high);
  }
  return band;
}

double area_under_curve(std::span<const double> x, std::span<const double> y) {
  require_nonempty(x, "area_under_curve", "curve");
  if (x.size() != y.size())
    throw std::invalid_argument("area_under_curve: x has " + std::to_string(x.size()) + " points but y has " +
                                std::to_string(y.size()));
  double area = 0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    if (!std::isfinite(y[i]))
      throw std::invalid_argument("area_under_curve: y[" + std::to_string(i) + "] is not finite");
    if (i == 0) continue;
    if (!(x[i] > x[i - 1]))
      throw std::invalid_argument("area_under_curve: x must be strictly increasing (x[" + std::to_string(i) +
                                  "] = " + std::to_string(x[i]) + " after " + std::to_string(x[i - 1]) + ")");
    area += (x[i] - x[i - 1]) * (y[i] + y[i - 1]) / 2;
  }
  return area;
}

double normalised_auc(std::span<const double> x, std::span<const double> y) {
  const double area = area_under_curve(x, y);
  if (x.size() == 1) return y[0];
  return area / (x.back() - x.front());
}

std::optional<double> first_reach(std::span<const double> x, std::span<const double> y, double threshold) {
  require_nonempty(x, "first_reach", "curve");
  if (x.size() != y.size())
    throw std::invalid_argument("first_reach: x has " + std::to_string(x.size()) + " points but y has " +
                                std::to_string(y.size()));
  for (std::size_t i = 0; i < y.size(); ++i)
    if (y[i] >= threshold) return x[i];
  return std::nullopt;
}

double probability_of_improvement(std::span<const double> x, std::span<const double> y) {
  require_nonempty(x, "probability_of_improvement", "first sample");
  require_nonempty(y, "probability_of_improvement", "second sample");
  double score = 0;
  for (double a : x)
    for (double b : y) {
      if (std::isnan(a) || std::isnan(b)) throw std::invalid_argument("probability_of_improvement: NaN in a sample");
      score += a > b ? 1.0 : (a == b ? 0.5 : 0.0);
    }
  return score / (static_cast<double>(x.size()) * static_cast<double>(y.size()));
}

std::vector<double> resample_on_steps(std::span<const std::int64_t> end_steps, std::span<const double> values,
                                      std::span<const std::int64_t> grid) {
  if (end_steps.size() != values.size())
    throw std::invalid_argument("resample_on_steps: " + std::to_string(end_steps.size()) + " end steps but " +
                                std::to_string(values.size()) + " values");
  for (std::size_t i = 1; i < end_steps.size(); ++i)
    if (end_steps[i] < end_steps[i - 1])
      throw std::invalid_argument("resample_on_steps: end steps must be non-decreasing (end_steps[" +
                                  std::to_string(i) + "] = " + std::to_string(end_steps[i]) + " after " +
                                  std::to_string(end_steps[i - 1]) + ")");
  std::vector<double> out(grid.size(), kNaN);
  for (std::size_t k = 0; k < grid.size(); ++k) {
    // Episodes [0, count) ended at or before grid[k].
    const auto count = static_cast<std::size_t>(
        std::upper_bound(end_steps.begin(), end_steps.end(), grid[k]) - end_steps.begin());
    if (count > 0) out[k] = values[count - 1];
  }
  return out;
}

CurveSummary summarise_curves(std::span<const std::vector<double>> curves, std::span<const double> x,
                              std::uint64_t seed, std::size_t resamples, double confidence) {
  check_bootstrap(resamples, confidence, "summarise_curves");
  for (std::size_t r = 0; r < curves.size(); ++r)
    if (curves[r].size() > x.size())
      throw std::invalid_argument("summarise_curves: curve " + std::to_string(r) + " has " +
                                  std::to_string(curves[r].size()) + " points, more than the " +
                                  std::to_string(x.size()) + " of the axis");
  const std::size_t p = x.size();
  CurveSummary s;
  s.x.assign(x.begin(), x.end());
  s.mean.assign(p, kNaN);
  s.std.assign(p, kNaN);
  s.ci_low.assign(p, kNaN);
  s.ci_high.assign(p, kNaN);
  s.iqm.assign(p, kNaN);
  s.n_runs.assign(p, 0);
  std::vector<double> column;
  for (std::size_t k = 0; k < p; ++k) {
    column.clear();
    for (const auto& curve : curves)
      if (k < curve.size() && std::isfinite(curve[k])) column.push_back(curve[k]);
    s.n_runs[k] = static_cast<std::int64_t>(column.size());
    if (column.empty()) continue;
    s.mean[k] = mean(column);
    s.std[k] = sample_std(column);
    s.iqm[k] = iqm(column);
    const Interval ci = bootstrap_mean_ci(column, seed, resamples, confidence);
    s.ci_low[k] = ci.low;
    s.ci_high[k] = ci.high;
  }
  return s;
}

}  // namespace qshape::stats
