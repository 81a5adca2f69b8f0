// Statistics of learning curves (include/qshape/core/stats.hpp) against values
// computed by hand; each hand computation is written next to its check.
#include "qshape/core/stats.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "qshape/core/rng.hpp"
#include "test_support.hpp"

namespace qshape::stats {
namespace {

using qshape::testing::expect_error;
using V = std::vector<double>;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

void expect_all_eq(const V& got, const V& want) {
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < got.size(); ++i) {
    if (std::isnan(want[i])) EXPECT_TRUE(std::isnan(got[i])) << "index " << i;
    else EXPECT_DOUBLE_EQ(got[i], want[i]) << "index " << i;
  }
}

TEST(MovingAverage, CentredWindowShrinksAtTheEnds) {
  // W = 3 (h = 1) on 1..8: out0 = (1+2)/2 = 1.5, interior out_i = x_i, out7 = (7+8)/2 = 7.5.
  expect_all_eq(moving_average(V{1, 2, 3, 4, 5, 6, 7, 8}, 3), {1.5, 2, 3, 4, 5, 6, 7, 7.5});
  // W = 7 (h = 3) on 1..8:
  //   out0 = mean(1..4) = 10/4 = 2.5     out1 = mean(1..5) = 15/5 = 3
  //   out2 = mean(1..6) = 21/6 = 3.5     out3 = mean(1..7) = 28/7 = 4
  //   out4 = mean(2..8) = 35/7 = 5       out5 = mean(3..8) = 33/6 = 5.5
  //   out6 = mean(4..8) = 30/5 = 6       out7 = mean(5..8) = 26/4 = 6.5
  expect_all_eq(moving_average(V{1, 2, 3, 4, 5, 6, 7, 8}), {2.5, 3, 3.5, 4, 5, 5.5, 6, 6.5});
  // A curve shorter than the window: every point averages all of it: (0 + 10)/2 = 5.
  expect_all_eq(moving_average(V{0, 10}, 7), {5, 5});
  // W = 1 is the identity; one point is itself.
  expect_all_eq(moving_average(V{3, -1, 4}, 1), {3, -1, 4});
  expect_all_eq(moving_average(V{-42}, 7), {-42});
}

TEST(MovingAverage, EmptyCurveAndBadWindows) {
  EXPECT_TRUE(moving_average(V{}, 7).empty());
  expect_error<std::invalid_argument>([] { moving_average(V{1, 2}, 4); }, {"moving_average", "odd", "4"});
  expect_error<std::invalid_argument>([] { moving_average(V{1, 2}, 0); }, {"moving_average", "odd"});
}

TEST(Location, MeanAndSampleStd) {
  // mean(1, 2, 3, 4) = 10/4 = 2.5.
  EXPECT_DOUBLE_EQ(mean(V{1, 2, 3, 4}), 2.5);
  // (2, 4, 4, 4, 5, 5, 7, 9): mean 40/8 = 5; squared deviations 9+1+1+1+0+0+4+16 = 32;
  // sample std = sqrt(32 / 7) = 2.1380899352993952.
  EXPECT_DOUBLE_EQ(sample_std(V{2, 4, 4, 4, 5, 5, 7, 9}), std::sqrt(32.0 / 7.0));
  // (1, 3): mean 2, squares 1 + 1 = 2, / (2 - 1) -> sqrt(2).
  EXPECT_DOUBLE_EQ(sample_std(V{1, 3}), std::sqrt(2.0));
  // n = 1: the mean is the value, the sample std is undefined (NaN).
  EXPECT_DOUBLE_EQ(mean(V{7}), 7);
  EXPECT_TRUE(std::isnan(sample_std(V{7})));
  // Ties: all equal -> std 0.
  EXPECT_DOUBLE_EQ(sample_std(V{3, 3, 3}), 0);
}

TEST(Location, InterquartileMeanIsScipyTrimMean) {
  // n = 8: g = floor(8/4) = 2 dropped each end of sorted 1..8 -> mean(3, 4, 5, 6) = 4.5.
  EXPECT_DOUBLE_EQ(iqm(V{8, 1, 7, 2, 6, 3, 5, 4}), 4.5);
  // n = 5: sorted (1, 2, 3, 10, 100), g = floor(5/4) = 1 -> mean(2, 3, 10) = 15/3 = 5,
  // as scipy.stats.trim_mean([10, 1, 3, 2, 100], 0.25) = 5.0. (The fractional-weight
  // rule would cut 1.25 points per end: (0.75*2 + 3 + 0.75*10) / 2.5 = 4.8; not ours.)
  EXPECT_DOUBLE_EQ(iqm(V{10, 1, 3, 2, 100}), 5);
  // n = 3: g = 0, the plain mean (1 + 2 + 30)/3 = 11.
  EXPECT_DOUBLE_EQ(iqm(V{1, 2, 30}), 11);
  // n = 4 with ties: sorted (2, 2, 2, 9), g = 1 -> mean(2, 2) = 2.
  EXPECT_DOUBLE_EQ(iqm(V{2, 9, 2, 2}), 2);
  // n = 1.
  EXPECT_DOUBLE_EQ(iqm(V{-5}), -5);
}

TEST(Location, QuantileIsNumpyLinear) {
  // (1, 2, 3, 4), q = 0.25: position 0.25 * 3 = 0.75 -> 1 + 0.75 (2 - 1) = 1.75 (numpy.percentile 25).
  EXPECT_DOUBLE_EQ(quantile(V{4, 3, 2, 1}, 0.25), 1.75);
  EXPECT_DOUBLE_EQ(quantile(V{4, 3, 2, 1}, 0), 1);
  EXPECT_DOUBLE_EQ(quantile(V{4, 3, 2, 1}, 1), 4);
  EXPECT_DOUBLE_EQ(quantile(V{4, 3, 2, 1}, 0.5), 2.5);
  expect_error<std::invalid_argument>([] { quantile(V{1}, 1.5); }, {"quantile", "[0, 1]"});
}

TEST(Empty, SummaryStatisticsOfNothingThrow) {
  const V none;
  expect_error<std::invalid_argument>([&] { mean(none); }, {"mean", "empty"});
  expect_error<std::invalid_argument>([&] { sample_std(none); }, {"sample_std", "empty"});
  expect_error<std::invalid_argument>([&] { iqm(none); }, {"iqm", "empty"});
  expect_error<std::invalid_argument>([&] { quantile(none, 0.5); }, {"quantile", "empty"});
  expect_error<std::invalid_argument>([&] { bootstrap_mean_ci(none, 1); }, {"bootstrap_mean_ci", "empty"});
  expect_error<std::invalid_argument>([&] { bootstrap_mean_difference_ci(V{1}, none, 1); },
                                      {"bootstrap_mean_difference_ci", "second sample"});
  expect_error<std::invalid_argument>([&] { area_under_curve(none, none); }, {"area_under_curve", "empty"});
  expect_error<std::invalid_argument>([&] { first_reach(none, none, 0); }, {"first_reach", "empty"});
  expect_error<std::invalid_argument>([&] { probability_of_improvement(none, V{1}); },
                                      {"probability_of_improvement", "first sample"});
}

TEST(Bootstrap, DegenerateSamplesGiveDegenerateIntervals) {
  // n = 1: every resample is (x0), every bootstrap mean is x0.
  const Interval one = bootstrap_mean_ci(V{-120.5}, 3, 500);
  EXPECT_DOUBLE_EQ(one.low, -120.5);
  EXPECT_DOUBLE_EQ(one.high, -120.5);
  // Ties: all values 3 -> [3, 3].
  const Interval ties = bootstrap_mean_ci(V{3, 3, 3}, 3, 500);
  EXPECT_DOUBLE_EQ(ties.low, 3);
  EXPECT_DOUBLE_EQ(ties.high, 3);
  // Difference of two single runs: [5 - 2, 5 - 2].
  const Interval d = bootstrap_mean_difference_ci(V{5}, V{2}, 9, 100);
  EXPECT_DOUBLE_EQ(d.low, 3);
  EXPECT_DOUBLE_EQ(d.high, 3);
}

TEST(Bootstrap, TwoPointSampleCoversItsRange) {
  // x = (0, 1): a resample mean is 0 (p = 1/4), 0.5 (1/2) or 1 (1/4). Of 10000 sorted
  // bootstrap means about 2500 are 0 and 2500 are 1, so the 2.5% quantile (position
  // 0.025 * 9999 = 249.975, between sorted entries 249 and 250, both 0) is 0 and the
  // 97.5% quantile (position 9749.025, both neighbours 1) is 1.
  const Interval ci = bootstrap_mean_ci(V{0, 1}, 11, 10000);
  EXPECT_DOUBLE_EQ(ci.low, 0);
  EXPECT_DOUBLE_EQ(ci.high, 1);
  // x = (0, 1) minus y = (0): the same distribution, [0, 1].
  const Interval d = bootstrap_mean_difference_ci(V{0, 1}, V{0}, 11, 10000);
  EXPECT_DOUBLE_EQ(d.low, 0);
  EXPECT_DOUBLE_EQ(d.high, 1);
}

TEST(Bootstrap, OneResampleFollowsTheDocumentedStream) {
  // resamples = 1: the interval is [m, m] with m the mean of the n values drawn with
  // RandomStream(stream_key(seed, 0, kBootstrapDomain)).next_below(n), in order.
  const V x{10, 20, 30, 40, 50};
  RandomStream stream(stream_key(77, 0, kBootstrapDomain));
  double sum = 0;
  for (int k = 0; k < 5; ++k) sum += x[stream.next_below(5)];
  const Interval ci = bootstrap_mean_ci(x, 77, 1);
  EXPECT_DOUBLE_EQ(ci.low, sum / 5);
  EXPECT_DOUBLE_EQ(ci.high, sum / 5);
}

TEST(Bootstrap, DeterministicAndSensible) {
  const V x{-200, -150, -180, -90, -120, -160, -140};
  const Interval a = bootstrap_mean_ci(x, 5, 2000);
  const Interval b = bootstrap_mean_ci(x, 5, 2000);
  EXPECT_EQ(a.low, b.low);
  EXPECT_EQ(a.high, b.high);
  // The interval lies inside [min, max] and contains the mean (-1040 / 7 = -148.57).
  EXPECT_GE(a.low, -200);
  EXPECT_LE(a.high, -90);
  EXPECT_LT(a.low, mean(x));
  EXPECT_GT(a.high, mean(x));
  // A 50% interval is inside the 95% one (same resamples, inner quantiles).
  const Interval half = bootstrap_mean_ci(x, 5, 2000, 0.5);
  EXPECT_GE(half.low, a.low);
  EXPECT_LE(half.high, a.high);
  expect_error<std::invalid_argument>([&] { bootstrap_mean_ci(x, 5, 0); }, {"resamples"});
  expect_error<std::invalid_argument>([&] { bootstrap_mean_ci(x, 5, 10, 1.0); }, {"confidence"});
}

TEST(Area, TrapezoidAndNormalisation) {
  // x = (0, 1, 3), y = (0, 2, 2): 1 * (0 + 2)/2 + 2 * (2 + 2)/2 = 1 + 4 = 5; normalised 5 / 3.
  EXPECT_DOUBLE_EQ(area_under_curve(V{0, 1, 3}, V{0, 2, 2}), 5);
  EXPECT_DOUBLE_EQ(normalised_auc(V{0, 1, 3}, V{0, 2, 2}), 5.0 / 3.0);
  // A constant curve -100 over episodes 1..10: area 9 * -100 = -900, normalised -100.
  V episodes, flat;
  for (int e = 1; e <= 10; ++e) episodes.push_back(e), flat.push_back(-100);
  EXPECT_DOUBLE_EQ(area_under_curve(episodes, flat), -900);
  EXPECT_DOUBLE_EQ(normalised_auc(episodes, flat), -100);
  // One point: area 0, normalised value the point.
  EXPECT_DOUBLE_EQ(area_under_curve(V{4}, V{7}), 0);
  EXPECT_DOUBLE_EQ(normalised_auc(V{4}, V{7}), 7);
  expect_error<std::invalid_argument>([] { area_under_curve(V{0, 1}, V{1}); }, {"area_under_curve", "2 points", "1"});
  expect_error<std::invalid_argument>([] { area_under_curve(V{0, 1, 1}, V{1, 2, 3}); }, {"strictly increasing", "x[2]"});
  expect_error<std::invalid_argument>([] { area_under_curve(V{0, 1}, V{kNaN, 2}); }, {"y[0]", "not finite"});
}

TEST(Threshold, FirstReachOfTheSmoothedCurve) {
  const V x{10, 20, 30, 40};
  const V y{-5, -3, -1, 0};
  // -2 is first reached at y = -1, x = 30; reaching means >=, so -3 is reached at x = 20.
  EXPECT_EQ(first_reach(x, y, -2), 30.0);
  EXPECT_EQ(first_reach(x, y, -3), 20.0);
  EXPECT_EQ(first_reach(x, y, -100), 10.0);
  // Never reached.
  EXPECT_FALSE(first_reach(x, y, 1).has_value());
  // NaN never reaches (a steps curve before its first episode).
  EXPECT_EQ(first_reach(x, V{kNaN, kNaN, 5, 5}, 0), 30.0);
  // On a moving average: returns (-10, 0, -10, 0, 0) with W = 3 are
  // (-5, -6.667, -3.333, -3.333, 0); -4 is first reached at index 2.
  const V smooth = moving_average(V{-10, 0, -10, 0, 0}, 3);
  EXPECT_EQ(first_reach(V{1, 2, 3, 4, 5}, smooth, -4), 3.0);
  expect_error<std::invalid_argument>([&] { first_reach(x, V{1}, 0); }, {"first_reach", "4 points"});
}

TEST(Improvement, MannWhitneyFormWithTies) {
  // x = (1, 2, 3), y = (2, 2): pairs 1v2: 0, 0; 2v2: 0.5, 0.5; 3v2: 1, 1 -> 3 / 6 = 0.5.
  EXPECT_DOUBLE_EQ(probability_of_improvement(V{1, 2, 3}, V{2, 2}), 0.5);
  // x = (3, 4), y = (1, 2, 3): 3 -> 1 + 1 + 0.5 = 2.5; 4 -> 3; total 5.5 / 6.
  EXPECT_DOUBLE_EQ(probability_of_improvement(V{3, 4}, V{1, 2, 3}), 5.5 / 6);
  // Complement: P(Y > X) + 0.5 P(Y = X) = 1 - 5.5/6 = 0.5/6.
  EXPECT_DOUBLE_EQ(probability_of_improvement(V{1, 2, 3}, V{3, 4}), 0.5 / 6);
  // n = m = 1.
  EXPECT_DOUBLE_EQ(probability_of_improvement(V{1}, V{0}), 1);
  EXPECT_DOUBLE_EQ(probability_of_improvement(V{0}, V{0}), 0.5);
  expect_error<std::invalid_argument>([] { probability_of_improvement(V{kNaN}, V{0}); }, {"NaN"});
}

TEST(Paired, BootstrapOfThePerSeedDifferences) {
  // x - y = (190, 190, 190) for every seed: every resampled mean difference is 190,
  // so the paired CI is [190, 190]; the unpaired one (the seeds' spread of +-10 in
  // each method) is wider.
  const V shaping{-120, -110, -100}, scratch{-310, -300, -290};
  const Interval paired = bootstrap_paired_difference_ci(shaping, scratch, 4, 2000);
  EXPECT_DOUBLE_EQ(paired.low, 190);
  EXPECT_DOUBLE_EQ(paired.high, 190);
  const Interval unpaired = bootstrap_mean_difference_ci(shaping, scratch, 4, 2000);
  EXPECT_LT(unpaired.low, 190);
  EXPECT_GT(unpaired.high, 190);
  // d = (0, 1): as for bootstrap_mean_ci of (0, 1), about 2500 of the 10000 sorted means
  // are 0 and 2500 are 1, so the 95% interval is [0, 1].
  const Interval two = bootstrap_paired_difference_ci(V{3, 8}, V{3, 7}, 11, 10000);
  EXPECT_DOUBLE_EQ(two.low, 0);
  EXPECT_DOUBLE_EQ(two.high, 1);
  // One resample: the mean of the d's at the indices drawn from
  // RandomStream(stream_key(seed, 0, kPairedBootstrapDomain)).next_below(n), in order.
  const V x{10, 25, 30, 47}, y{9, 20, 33, 40};  // d = 1, 5, -3, 7
  const V d{1, 5, -3, 7};
  RandomStream stream(stream_key(77, 0, kPairedBootstrapDomain));
  double sum = 0;
  for (int k = 0; k < 4; ++k) sum += d[stream.next_below(4)];
  const Interval one = bootstrap_paired_difference_ci(x, y, 77, 1);
  EXPECT_DOUBLE_EQ(one.low, sum / 4);
  EXPECT_DOUBLE_EQ(one.high, sum / 4);
  // One pair: [d0, d0].
  const Interval single = bootstrap_paired_difference_ci(V{5}, V{2}, 0, 50);
  EXPECT_DOUBLE_EQ(single.low, 3);
  EXPECT_DOUBLE_EQ(single.high, 3);
  expect_error<std::invalid_argument>([] { bootstrap_paired_difference_ci(V{1, 2}, V{1}, 0, 10); },
                                      {"bootstrap_paired_difference_ci", "different sizes", "2 and 1"});
  expect_error<std::invalid_argument>([] { bootstrap_paired_difference_ci(V{}, V{}, 0, 10); }, {"empty"});
}

TEST(Paired, ProbabilityOfImprovementCountsSeeds) {
  // Pairs (1, 0) win, (2, 2) tie, (3, 5) lose, (4, 1) win: (1 + 0.5 + 0 + 1) / 4 = 0.625.
  EXPECT_DOUBLE_EQ(paired_probability_of_improvement(V{1, 2, 3, 4}, V{0, 2, 5, 1}), 0.625);
  // The same runs unpaired (Mann-Whitney over all 16 couples): x = 1 beats 0, ties 1 -> 1.5;
  // x = 2 beats 0 and 1, ties 2 -> 2.5; x = 3 and x = 4 beat 0, 2, 1 -> 3 each; 10 / 16.
  EXPECT_DOUBLE_EQ(probability_of_improvement(V{1, 2, 3, 4}, V{0, 2, 5, 1}), 10.0 / 16);
  EXPECT_DOUBLE_EQ(paired_probability_of_improvement(V{0}, V{0}), 0.5);
  expect_error<std::invalid_argument>([] { paired_probability_of_improvement(V{kNaN}, V{0}); }, {"NaN"});
  expect_error<std::invalid_argument>([] { paired_probability_of_improvement(V{1}, V{1, 2}); }, {"different sizes"});
}

TEST(Aggregate, IqmPoolsTheRunsOfAllCells) {
  // Pooled 1, 2, 3, 4, 10, 20, 30, 40 (n = 8): drop floor(8/4) = 2 per end -> 3, 4, 10, 20
  // -> 37 / 4 = 9.25 (not the mean of the cells' IQMs, (2.5 + 25) / 2 = 13.75).
  const std::vector<V> cells{{4, 1, 3, 2}, {10, 40, 20, 30}};
  EXPECT_DOUBLE_EQ(aggregate_iqm(cells), 9.25);
  // A cell with no run is skipped: {7} alone.
  EXPECT_DOUBLE_EQ(aggregate_iqm(std::vector<V>{{}, {7}}), 7);
  expect_error<std::invalid_argument>([] { aggregate_iqm(std::vector<V>{{}, {}}); }, {"aggregate_iqm", "no runs"});
}

TEST(Aggregate, StratifiedBootstrapResamplesWithinCells) {
  // Cells {5, 5, 5} and {1, 1}: a stratified resample always holds three 5s and two 1s,
  // so every resample's IQM is that of 1, 1, 5, 5, 5 (drop 1 per end: 1, 5, 5 -> 11/3)
  // and the interval is [11/3, 11/3]. (Pooled resampling would vary.)
  const std::vector<V> constant{{5, 5, 5}, {1, 1}};
  const Interval c = stratified_bootstrap_iqm_ci(constant, 3, 1000);
  EXPECT_DOUBLE_EQ(c.low, 11.0 / 3);
  EXPECT_DOUBLE_EQ(c.high, 11.0 / 3);
  // One resample follows the documented stream: cell by cell, n_c draws from cell c.
  const std::vector<V> cells{{0.1, 0.4, 0.9}, {0.2, 0.7}};
  RandomStream stream(stream_key(9, 0, kStratifiedBootstrapDomain));
  V sample;
  for (const V& cell : cells)
    for (std::size_t k = 0; k < cell.size(); ++k) sample.push_back(cell[stream.next_below(cell.size())]);
  const Interval one = stratified_bootstrap_iqm_ci(cells, 9, 1);
  EXPECT_DOUBLE_EQ(one.low, iqm(sample));
  EXPECT_DOUBLE_EQ(one.high, iqm(sample));
  // Many resamples: inside the range of the runs, around the point estimate
  // (pooled 0.1 0.2 0.4 0.7 0.9, drop 1 per end -> (0.2 + 0.4 + 0.7) / 3).
  const Interval ci = stratified_bootstrap_iqm_ci(cells, 9, 4000);
  EXPECT_DOUBLE_EQ(aggregate_iqm(cells), (0.2 + 0.4 + 0.7) / 3);
  EXPECT_GE(ci.low, 0.1);
  EXPECT_LE(ci.high, 0.9);
  EXPECT_LE(ci.low, aggregate_iqm(cells));
  EXPECT_GE(ci.high, aggregate_iqm(cells));
  expect_error<std::invalid_argument>([&] { stratified_bootstrap_iqm_ci(cells, 9, 0); }, {"resamples"});
}

TEST(Aggregate, ProbabilityOfImprovementIsTheMeanOverCells) {
  // Cell A paired: (1, 0) win, (2, 2) tie, (3, 4) lose -> 1.5 / 3 = 0.5.
  // Cell B unpaired: x = (5, 6) vs y = (4): both win -> 1.  Mean over cells: 0.75.
  const std::vector<CellPair> cells{{{1, 2, 3}, {0, 2, 4}, true}, {{5, 6}, {4}, false}};
  EXPECT_DOUBLE_EQ(cell_probability_of_improvement(cells[0]), 0.5);
  EXPECT_DOUBLE_EQ(cell_probability_of_improvement(cells[1]), 1);
  EXPECT_DOUBLE_EQ(aggregate_probability_of_improvement(cells), 0.75);
  // Every pair and every unpaired couple a win: every resample gives 1 -> [1, 1].
  const std::vector<CellPair> wins{{{3, 4}, {1, 2}, true}, {{9, 8, 7}, {1}, false}};
  const Interval w = stratified_bootstrap_improvement_ci(wins, 0, 500);
  EXPECT_DOUBLE_EQ(w.low, 1);
  EXPECT_DOUBLE_EQ(w.high, 1);
  // One resample follows the documented stream: paired cell draws pair indices,
  // the unpaired one draws x's then y's.
  RandomStream stream(stream_key(5, 0, kStratifiedBootstrapDomain + 1));
  CellPair a{{}, {}, true}, b{{}, {}, false};
  for (int k = 0; k < 3; ++k) {
    const std::size_t i = stream.next_below(3);
    a.x.push_back(cells[0].x[i]);
    a.y.push_back(cells[0].y[i]);
  }
  for (int k = 0; k < 2; ++k) b.x.push_back(cells[1].x[stream.next_below(2)]);
  b.y.push_back(cells[1].y[stream.next_below(1)]);
  const double want = (cell_probability_of_improvement(a) + cell_probability_of_improvement(b)) / 2;
  const Interval one = stratified_bootstrap_improvement_ci(cells, 5, 1);
  EXPECT_DOUBLE_EQ(one.low, want);
  EXPECT_DOUBLE_EQ(one.high, want);
  expect_error<std::invalid_argument>([] { aggregate_probability_of_improvement(std::vector<CellPair>{}); },
                                      {"no cells"});
  expect_error<std::invalid_argument>(
      [] { aggregate_probability_of_improvement(std::vector<CellPair>{{{1, 2}, {1}, true}}); }, {"different sizes"});
}

TEST(Aggregate, PerformanceProfileCountsRunsAboveTau) {
  // Pooled 0.1, 0.5, 0.9, 0.5, 0.3: > 0 all 5 -> 1; > 0.3: 0.5, 0.9, 0.5 -> 3/5;
  // > 0.5: 0.9 -> 1/5 (strictly above); > 0.95: none -> 0.
  const std::vector<V> cells{{0.1, 0.5}, {0.9, 0.5, 0.3}};
  const V taus{0, 0.3, 0.5, 0.95};
  expect_all_eq(performance_profile(cells, taus), {1, 0.6, 0.2, 0});
  // Constant cells: every stratified resample is the same runs, so the band is the profile.
  const std::vector<V> constant{{0.2, 0.2}, {0.8}};
  const Band band = stratified_bootstrap_profile_band(constant, taus, 1, 300);
  expect_all_eq(band.low, {1, 1.0 / 3, 1.0 / 3, 0});
  expect_all_eq(band.high, {1, 1.0 / 3, 1.0 / 3, 0});
  // Otherwise the band holds the profile and is within [0, 1].
  const Band b = stratified_bootstrap_profile_band(cells, taus, 1, 2000);
  const V p = performance_profile(cells, taus);
  for (std::size_t t = 0; t < taus.size(); ++t) {
    EXPECT_LE(b.low[t], p[t]);
    EXPECT_GE(b.high[t], p[t]);
    EXPECT_GE(b.low[t], 0);
    EXPECT_LE(b.high[t], 1);
  }
  expect_error<std::invalid_argument>([&] { performance_profile(std::vector<V>{}, taus); }, {"no runs"});
}

TEST(Resample, LastEpisodeFinishedAtOrBeforeEachStep) {
  // Episodes end at steps 200, 500, 500, 900 with values 1, 2, 3, 4.
  // step 0, 199: none finished -> NaN; 200, 499: episode 0 -> 1; 500, 899: episodes 1 and 2
  // both ended at 500, the later (index 2) wins -> 3; 900 and beyond: 4.
  const std::vector<std::int64_t> ends{200, 500, 500, 900};
  const std::vector<std::int64_t> grid{0, 199, 200, 499, 500, 899, 900, 10000};
  expect_all_eq(resample_on_steps(ends, V{1, 2, 3, 4}, grid), {kNaN, kNaN, 1, 1, 3, 3, 4, 4});
  // No episodes at all: NaN everywhere; an empty grid: empty.
  expect_all_eq(resample_on_steps({}, V{}, grid), V(grid.size(), kNaN));
  EXPECT_TRUE(resample_on_steps(ends, V{1, 2, 3, 4}, {}).empty());
  expect_error<std::invalid_argument>([&] { resample_on_steps(ends, V{1, 2}, grid); }, {"4 end steps", "2 values"});
  const std::vector<std::int64_t> unordered{5, 3};
  expect_error<std::invalid_argument>([&] { resample_on_steps(unordered, V{1, 2}, grid); },
                                      {"non-decreasing", "end_steps[1] = 3"});
}

TEST(Summary, PointwiseOverRunsWithMissingValues) {
  // Three runs on x = (1, 2, 3): a = (1, 2, 3), b = (3, 6) (ends early), c = (NaN, 4, 5).
  // x=1: {1, 3}: mean 2, std sqrt(((1-2)^2 + (3-2)^2)/1) = sqrt 2, IQM 2, n 2.
  // x=2: {2, 6, 4}: mean 4, std sqrt((4 + 4 + 0)/2) = 2, IQM 4 (n = 3, nothing cut), n 3.
  // x=3: {3, 5}: mean 4, std sqrt 2, IQM 4, n 2.
  const std::vector<V> curves{{1, 2, 3}, {3, 6}, {kNaN, 4, 5}};
  const CurveSummary s = summarise_curves(curves, V{1, 2, 3}, 1, 500);
  expect_all_eq(s.x, {1, 2, 3});
  expect_all_eq(s.mean, {2, 4, 4});
  expect_all_eq(s.std, {std::sqrt(2.0), 2, std::sqrt(2.0)});
  expect_all_eq(s.iqm, {2, 4, 4});
  EXPECT_EQ(s.n_runs, (std::vector<std::int64_t>{2, 3, 2}));
  for (std::size_t k = 0; k < 3; ++k) {
    const Interval ci = bootstrap_mean_ci(k == 0 ? V{1, 3} : k == 1 ? V{2, 6, 4} : V{3, 5}, 1, 500);
    EXPECT_EQ(s.ci_low[k], ci.low);
    EXPECT_EQ(s.ci_high[k], ci.high);
  }
  // A point with no run at all is NaN with n_runs 0; one run has std NaN and a degenerate CI.
  const CurveSummary t = summarise_curves(std::vector<V>{{kNaN, 7}}, V{0, 1}, 1, 100);
  EXPECT_EQ(t.n_runs, (std::vector<std::int64_t>{0, 1}));
  EXPECT_TRUE(std::isnan(t.mean[0]) && std::isnan(t.ci_low[0]) && std::isnan(t.iqm[0]));
  EXPECT_DOUBLE_EQ(t.mean[1], 7);
  EXPECT_TRUE(std::isnan(t.std[1]));
  EXPECT_DOUBLE_EQ(t.ci_low[1], 7);
  EXPECT_DOUBLE_EQ(t.ci_high[1], 7);
  expect_error<std::invalid_argument>([] { summarise_curves(std::vector<V>{{1, 2, 3}}, V{1, 2}, 1); },
                                      {"curve 0", "3 points"});
}

}  // namespace
}  // namespace qshape::stats
