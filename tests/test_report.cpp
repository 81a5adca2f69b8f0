// The report of a results file (include/qshape/experiment/report.hpp) and `qshape
// report`: numbers on constructed runs against hand computation, CSV files,
// comparisons where shaping is clearly better, bad input.
#include "qshape/experiment/report.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "qshape/io/hdf5_io.hpp"
#include "qshape/experiment/results_file.hpp"
#include "test_support.hpp"

namespace qshape {
namespace {

namespace fs = std::filesystem;
using testing::expect_error;
using testing::run_command;
using testing::shell_quote;

const std::string kDqn = "dqn:acrobot->acrobot-restricted";
const std::string kTd3 = "td3:pendulum->pendulum-restricted";

// A run of 10 episodes of 100 steps (end steps 100, 200, ..., 1000, budget
// 1000) with returns a + b i (i = 0..9), and two evaluations (steps 500 and
// 1000), the last one with returns {f - 1, f + 1} (mean f).
//
// Hand computation, W = 7 (h = 3) centred moving average of a + b i with the
// window shrinking at the ends: s_i = a + c_i b with
//   c = [1.5, 2, 2.5, 3, 4, 5, 6, 6.5, 7, 7.5]
// (s_0 = mean of i = 0..3, s_1 = mean of 0..4, s_2 = mean of 0..5, s_3..s_6
// full windows, s_7 = mean of 4..9, s_8 = 5..9, s_9 = 6..9).
// On the steps axis x = 100, 200, ..., 1000 (step_interval 100) the run's
// value at x = 100 (k + 1) is s_k (episode k ended at x). Every run's first
// episode ends at 100, so the AUC range is [100, 1000] and
//   AUC = trapezoid / 900 = 100 (s_0 / 2 + s_1 + ... + s_8 + s_9 / 2) / 900
//       = (9 a + 40.5 b) / 9 = a + 4.5 b.
TrainCurves linear_run(double a, double b, double f, int episodes = 10, std::int64_t length = 100) {
  TrainCurves c;
  for (int i = 0; i < episodes; ++i)
    c.episodes.push_back({a + b * i, length, length * (i + 1), 0.01 * i});
  c.steps = length * episodes;
  c.evals.push_back({c.steps / 2, {f - 100, f - 100}});
  c.evals.push_back({c.steps, {f - 1, f + 1}});
  c.updates = c.steps;
  c.wall_time = 1;
  return c;
}

struct ConstructedRun {
  std::string cell, method, task, source_task, algo;
  std::int64_t seed;
  std::string status;
  TrainCurves curves;
};

// The constructed grid, in the runner's order (sources, then targets seed by
// seed, method by method). Per run: AUC = a + 4.5 b, final return f.
//   dqn cell, target acrobot-restricted:
//     source   seed k = 0, 1: constant -90 + 10 k (b = 0), f = -85 + 10 k
//     scratch  seed k = 0..2: a = -400 + 10 k, b = 20 -> AUC -310, -300, -290; f = AUC + 50
//     direct   seed k = 0..2: a = -350 + 10 k, b = 20 -> AUC -260, -250, -240; f = AUC + 50
//     shaping  seed k = 0..2: a = -300 + 10 k, b = 40 -> AUC -120, -110, -100; f = AUC + 50
//     direct+shaping seed 0: constant -100 (AUC -100, f -50); seed 1: constant -300 (AUC -300,
//                    f -250); seed 2: failed (no curves)
//   td3 cell, target pendulum-restricted: one scratch run, 5 episodes of 200 steps, constant -150.
std::vector<ConstructedRun> constructed_runs() {
  std::vector<ConstructedRun> runs;
  const auto add = [&](const std::string& cell, const std::string& method, std::int64_t seed, TrainCurves c,
                       const std::string& status = "complete") {
    const bool dqn = cell == kDqn;
    const std::string source_task = dqn ? "acrobot" : "pendulum";
    const std::string task = method == "source" ? source_task : dqn ? "acrobot-restricted" : "pendulum-restricted";
    runs.push_back({cell, method, task, source_task, dqn ? "dqn" : "td3", seed, status, std::move(c)});
  };
  for (int k = 0; k < 2; ++k) add(kDqn, "source", k, linear_run(-90 + 10 * k, 0, -85 + 10 * k));
  add(kTd3, "source", 0, linear_run(-500, 0, -450, 5, 200));
  for (int k = 0; k < 3; ++k) {
    add(kDqn, "scratch", k, linear_run(-400 + 10 * k, 20, -310 + 10 * k + 50));
    add(kDqn, "direct", k, linear_run(-350 + 10 * k, 20, -260 + 10 * k + 50));
    add(kDqn, "shaping", k, linear_run(-300 + 10 * k, 40, -120 + 10 * k + 50));
    if (k < 2) add(kDqn, "direct+shaping", k, k == 0 ? linear_run(-100, 0, -50) : linear_run(-300, 0, -250));
    else add(kDqn, "direct+shaping", k, TrainCurves{}, "failed");
  }
  add(kTd3, "scratch", 0, linear_run(-150, 0, -140, 5, 200));
  return runs;
}

// Writes the runs as write_experiment_results does (attributes of
// docs/results_layout.md, curves by write_run_curves, /summary of the
// complete runs by write_summary with a steps axis every 100 steps).
void write_results(const fs::path& path, const std::vector<ConstructedRun>& runs) {
  h5::AtomicFileWriter writer(path);
  const h5::Group root = writer.root();
  write_results_header(root, "constructed", "[grid]\nseeds = 3\n");
  std::map<std::pair<std::string, std::string>, MethodCurves> groups;
  for (std::size_t i = 0; i < runs.size(); ++i) {
    const ConstructedRun& r = runs[i];
    const h5::Group g = root.create_group("runs/" + std::to_string(i));
    g.set_attr_string("run_id", r.cell + "/" + r.method + "/seed" + std::to_string(r.seed));
    g.set_attr_string("cell", r.cell);
    g.set_attr_string("role", r.method == "source" ? "source" : "target");
    g.set_attr_string("algo", r.algo);
    g.set_attr_string("method", r.method);
    g.set_attr_int("seed", r.seed);
    g.set_attr_string("task", r.task);
    g.set_attr_string("source_task", r.source_task);
    g.set_attr_int("source_run", 0);
    g.set_attr_string("status", r.status);
    g.set_attr_string("message", r.status == "complete" ? "" : "it broke");
    g.set_attr_string("model_hash", "");
    g.set_attr_string("config", "");
    write_run_curves(g, r.curves);
    auto& group = groups[{r.cell, r.method}];
    group.cell = r.cell;
    group.method = r.method;
    if (r.status == "complete") group.runs.push_back(&r.curves);
  }
  std::vector<MethodCurves> list;
  for (auto& [key, g] : groups) list.push_back(g);
  SummaryOptions options;
  options.step_interval = 100;
  options.resamples = 200;
  write_summary(root, list, options);
  writer.commit();
}

class ReportTest : public testing::TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    runs_ = constructed_runs();
    write_results(file("results.h5"), runs_);
  }
  std::string path() const { return file("results.h5").string(); }
  // Runs `qshape ARGS` in dir(), with `env` (VAR=value ...) before it.
  testing::CommandResult cli(const std::string& args, const std::string& env = "") const {
    return run_command("cd " + shell_quote(dir().string()) + " && " + env + " " + shell_quote(QSHAPE_CLI_PATH) + " " +
                       args);
  }
  std::vector<ConstructedRun> runs_;
};

const MethodReport& method_of(const CellReport& cell, const std::string& name) {
  for (const MethodReport& m : cell.methods)
    if (m.method == name) return m;
  throw std::runtime_error("no method " + name);
}

const Comparison& comparison_of(const CellReport& cell, const std::string& metric, const std::string& method,
                                const std::string& baseline) {
  for (const Comparison& c : cell.comparisons)
    if (c.metric == metric && c.method == method && c.baseline == baseline) return c;
  throw std::runtime_error("no comparison " + method + " vs " + baseline);
}

std::string read_text(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

TEST(ReportDefaults, ThresholdsPerFamily) {
  EXPECT_EQ(default_threshold("acrobot"), -100);
  EXPECT_EQ(default_threshold("acrobot-restricted"), -100);
  EXPECT_EQ(default_threshold("pendulum-disjoint"), -200);
  EXPECT_TRUE(std::isnan(default_threshold("cartpole")));
  const auto& pairs = report_comparison_pairs();
  ASSERT_EQ(pairs.size(), 3u);
  EXPECT_EQ(pairs[0], (std::pair<std::string, std::string>{"shaping", "scratch"}));
}

TEST(ReportDefaults, EstimateDropsNaNs) {
  // {1, 2, NaN, 6}: n = 3, mean 3, sample std sqrt(((1-3)^2 + (2-3)^2 + (6-3)^2) / 2) = sqrt(7).
  const Estimate e = estimate({1, 2, std::nan(""), 6}, 3, 500, 0.9);
  EXPECT_EQ(e.n, 3u);
  EXPECT_DOUBLE_EQ(e.mean, 3);
  EXPECT_DOUBLE_EQ(e.std, std::sqrt(7.0));
  const std::vector<double> x{1, 2, 6};
  const stats::Interval ci = stats::bootstrap_mean_ci(x, 3, 500, 0.9);
  EXPECT_EQ(e.ci.low, ci.low);
  EXPECT_EQ(e.ci.high, ci.high);
  const Estimate none = estimate({std::nan("")}, 0, 10, 0.95);
  EXPECT_EQ(none.n, 0u);
  EXPECT_TRUE(std::isnan(none.mean) && std::isnan(none.ci.low));
}

TEST_F(ReportTest, NumbersMatchTheHandComputation) {
  ReportOptions options;
  options.thresholds["dqn"] = -250;
  options.resamples = 2000;
  options.seed = 11;
  const Report report = compute_report(path(), options);
  EXPECT_EQ(report.grid_name, "constructed");
  EXPECT_EQ(report.window, 7);
  ASSERT_EQ(report.runs.size(), runs_.size());
  ASSERT_EQ(report.cells.size(), 2u);
  const CellReport& dqn = report.cells[0];
  EXPECT_EQ(dqn.name, kDqn);
  EXPECT_EQ(dqn.algo, "dqn");
  EXPECT_EQ(dqn.source_task, "acrobot");
  EXPECT_EQ(dqn.target_task, "acrobot-restricted");
  EXPECT_EQ(dqn.threshold, -250);
  ASSERT_EQ(dqn.methods.size(), 4u);
  EXPECT_EQ(dqn.methods[0].method, "scratch");  // the runs' order
  EXPECT_EQ(dqn.methods[3].method, "direct+shaping");

  // Source: final returns -85, -75 -> mean -80, std sqrt(50); n 2.
  ASSERT_TRUE(dqn.source.has_value());
  EXPECT_EQ(dqn.source->final_return.n, 2u);
  EXPECT_DOUBLE_EQ(dqn.source->final_return.mean, -80);
  EXPECT_DOUBLE_EQ(dqn.source->final_return.std, std::sqrt(50.0));
  EXPECT_DOUBLE_EQ(dqn.source->auc.mean, -85);  // constant curves -90, -80

  // scratch: AUC -310, -300, -290 (mean -300, std 10); final -260, -250, -240.
  const MethodReport& scratch = method_of(dqn, "scratch");
  EXPECT_EQ(scratch.runs, 3u);
  EXPECT_EQ(scratch.complete, 3u);
  EXPECT_DOUBLE_EQ(scratch.auc.mean, -300);
  EXPECT_DOUBLE_EQ(scratch.auc.std, 10);
  EXPECT_DOUBLE_EQ(scratch.final_return.mean, -250);
  EXPECT_DOUBLE_EQ(scratch.final_return.std, 10);
  EXPECT_EQ(scratch.auc_from_step, 100);
  EXPECT_EQ(scratch.auc_to_step, 1000);
  const std::vector<double> scratch_auc{-310, -300, -290};
  const stats::Interval ci = stats::bootstrap_mean_ci(scratch_auc, 11, 2000, 0.95);
  EXPECT_EQ(scratch.auc.ci.low, ci.low);
  EXPECT_EQ(scratch.auc.ci.high, ci.high);
  EXPECT_LE(ci.low, -300);
  EXPECT_GE(ci.high, -300);
  // Threshold -250 for s_i = a + 20 c_i: seed k reaches it when 20 c_i >= 150 - 10 k,
  // i.e. c_i >= 7.5, 7, 6.5 -> episodes 9, 8, 7 -> steps 1000, 900, 800; median 900.
  EXPECT_EQ(scratch.reached, 3u);
  ASSERT_TRUE(scratch.median_steps.has_value());
  EXPECT_EQ(*scratch.median_steps, 900);
  // direct: AUC -260, -250, -240; c_i >= 5, 4.5, 4 -> episodes 5, 5, 4 -> 600, 600, 500; median 600.
  const MethodReport& direct = method_of(dqn, "direct");
  EXPECT_DOUBLE_EQ(direct.auc.mean, -250);
  EXPECT_EQ(direct.reached, 3u);
  EXPECT_EQ(direct.median_steps.value_or(-1), 600);
  // shaping: AUC -120, -110, -100; s_0 = a + 60 = -240, -230, -220 >= -250 -> all at step 100.
  const MethodReport& shaping = method_of(dqn, "shaping");
  EXPECT_DOUBLE_EQ(shaping.auc.mean, -110);
  EXPECT_DOUBLE_EQ(shaping.final_return.mean, -60);
  EXPECT_EQ(shaping.median_steps.value_or(-1), 100);
  // direct+shaping: 3 runs, 2 complete; AUC -100, -300 (mean -200, std sqrt(2 * 100^2) = 141.42);
  // steps: 100 and never -> 1 of 2 reach, median never (fewer than half... exactly half is not enough:
  // the upper middle value is never).
  const MethodReport& both = method_of(dqn, "direct+shaping");
  EXPECT_EQ(both.runs, 3u);
  EXPECT_EQ(both.complete, 2u);
  EXPECT_EQ(both.auc.n, 2u);
  EXPECT_DOUBLE_EQ(both.auc.mean, -200);
  EXPECT_DOUBLE_EQ(both.auc.std, 100 * std::sqrt(2.0));
  EXPECT_EQ(both.reached, 1u);
  EXPECT_FALSE(both.median_steps.has_value());

  // Per run.
  for (const ReportRun& r : report.runs) {
    if (r.cell == kDqn && r.method == "shaping" && r.seed == 2) {
      EXPECT_EQ(r.run_id, kDqn + "/shaping/seed2");
      EXPECT_EQ(r.auc, -100);
      EXPECT_EQ(r.final_return, -50);
      EXPECT_EQ(r.steps_to_threshold.value_or(-1), 100);
    }
    if (r.status == "failed") {
      EXPECT_TRUE(std::isnan(r.auc) && std::isnan(r.final_return) && !r.steps_to_threshold) << r.run_id;
    }
  }

  // td3: default threshold -200 (the dqn override does not apply); n = 1: std NaN, CI [v, v].
  const CellReport& td3 = report.cells[1];
  EXPECT_EQ(td3.threshold, -200);
  ASSERT_EQ(td3.methods.size(), 1u);
  EXPECT_EQ(td3.methods[0].auc.mean, -150);
  EXPECT_TRUE(std::isnan(td3.methods[0].auc.std));
  EXPECT_EQ(td3.methods[0].auc.ci.low, -150);
  EXPECT_EQ(td3.methods[0].auc.ci.high, -150);
  EXPECT_EQ(td3.methods[0].auc_from_step, 200);
  EXPECT_EQ(td3.methods[0].median_steps.value_or(-1), 200);  // first episode ends at 200
  EXPECT_TRUE(td3.comparisons.empty());
  ASSERT_TRUE(td3.source.has_value());
  EXPECT_EQ(td3.source->final_return.mean, -450);
}

TEST_F(ReportTest, ShapingIsClearlyBetter) {
  ReportOptions options;
  options.resamples = 3000;
  const Report report = compute_report(path(), options);
  const CellReport& dqn = report.cells[0];
  ASSERT_EQ(dqn.comparisons.size(), 6u);  // 3 pairs x {auc, final_return}
  // shaping vs scratch, AUC: -110 - (-300) = +190; both have seeds 0, 1, 2, so the
  // comparison pairs by seed: the differences are 190 for every seed, so every
  // resampled mean difference is 190 and the CI is [190, 190]; every seed wins: P = 1.
  const Comparison& ss = comparison_of(dqn, "auc", "shaping", "scratch");
  EXPECT_TRUE(ss.paired);
  EXPECT_DOUBLE_EQ(ss.difference, 190);
  EXPECT_DOUBLE_EQ(ss.mean_method, -110);
  EXPECT_DOUBLE_EQ(ss.mean_baseline, -300);
  EXPECT_EQ(ss.probability_of_improvement, 1);
  const std::vector<double> shaping{-120, -110, -100}, scratch{-310, -300, -290};
  const stats::Interval ci = stats::bootstrap_paired_difference_ci(shaping, scratch, 0, 3000, 0.95);
  EXPECT_EQ(ss.ci.low, ci.low);
  EXPECT_EQ(ss.ci.high, ci.high);
  EXPECT_DOUBLE_EQ(ss.ci.low, 190);
  EXPECT_DOUBLE_EQ(ss.ci.high, 190);
  // Unpaired the same runs would give a wider interval (within [170, 210]).
  const stats::Interval unpaired = stats::bootstrap_mean_difference_ci(shaping, scratch, 0, 3000, 0.95);
  EXPECT_LT(unpaired.low, 190);
  EXPECT_GE(unpaired.low, 170);
  // Final return: -60 - (-250) = +190 too.
  EXPECT_DOUBLE_EQ(comparison_of(dqn, "final_return", "shaping", "scratch").difference, 190);
  // shaping vs direct: -110 - (-250) = +140, P = 1.
  const Comparison& sd = comparison_of(dqn, "auc", "shaping", "direct");
  EXPECT_DOUBLE_EQ(sd.difference, 140);
  EXPECT_EQ(sd.probability_of_improvement, 1);
  EXPECT_GT(sd.ci.low, 0);
  // direct+shaping {-100, -300} (seeds 0, 1; seed 2 failed) vs scratch {-310, -300, -290}
  // (seeds 0, 1, 2): the seeds differ, so unpaired: difference -200 - (-300) = +100;
  // pairs: -100 beats all 3; -300 beats -310, ties -300 (1/2), loses to -290 -> 4.5 / 6 = 0.75.
  const Comparison& ds = comparison_of(dqn, "auc", "direct+shaping", "scratch");
  EXPECT_FALSE(ds.paired);
  const std::vector<double> both{-100, -300};
  const stats::Interval ds_ci = stats::bootstrap_mean_difference_ci(both, scratch, 0, 3000, 0.95);
  EXPECT_EQ(ds.ci.low, ds_ci.low);
  EXPECT_EQ(ds.ci.high, ds_ci.high);
  EXPECT_EQ(ds.n_method, 2u);
  EXPECT_EQ(ds.n_baseline, 3u);
  EXPECT_DOUBLE_EQ(ds.difference, 100);
  EXPECT_DOUBLE_EQ(ds.probability_of_improvement, 0.75);
  // The reverse question has the opposite sign: scratch is worse than shaping.
  EXPECT_LT(ss.mean_baseline, ss.mean_method);
}

// Method variants ("M:opts", the controls) on a tiny hand-built table. Every run is
// constant (b = 0), so its AUC is its a, and its final return a + 50. Seeds 0, 1, 2.
//   cell A (dqn, acrobot-restricted; all A's runs span -300..-150, range 150):
//     scratch                  -300, -290, -280
//     shaping                  -200, -190, -180
//     shaping:constant         -210, -180, -180
//     shaping:random-embedding -260, -150 (seeds 0, 1; seed 2 failed)
//     direct                   -250, -240, -230
//     direct:carry             -240, -230, -220
//   cell B (td3, pendulum-restricted; span -1000..-200, range 800):
//     scratch -1000, -900, -800;  shaping -400, -300, -200
class VariantReportTest : public testing::TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    std::vector<ConstructedRun> runs;
    const auto add = [&](const std::string& cell, const std::string& method, std::int64_t seed, double a) {
      const bool dqn = cell == kDqn;
      const std::string task = dqn ? "acrobot-restricted" : "pendulum-restricted";
      if (std::isnan(a)) runs.push_back({cell, method, task, dqn ? "acrobot" : "pendulum", dqn ? "dqn" : "td3", seed,
                                         "failed", TrainCurves{}});
      else runs.push_back({cell, method, task, dqn ? "acrobot" : "pendulum", dqn ? "dqn" : "td3", seed, "complete",
                           linear_run(a, 0, a + 50)});
    };
    const double failed = std::nan("");
    const std::vector<std::pair<std::string, std::vector<double>>> a_cell{
        {"scratch", {-300, -290, -280}},       {"shaping", {-200, -190, -180}},
        {"shaping:constant", {-210, -180, -180}}, {"shaping:random-embedding", {-260, -150, failed}},
        {"direct", {-250, -240, -230}},        {"direct:carry", {-240, -230, -220}}};
    for (int k = 0; k < 3; ++k)
      for (const auto& [method, values] : a_cell) add(kDqn, method, k, values[static_cast<std::size_t>(k)]);
    for (int k = 0; k < 3; ++k) {
      add(kTd3, "scratch", k, -1000 + 100 * k);
      add(kTd3, "shaping", k, -400 + 100 * k);
    }
    write_results(file("variants.h5"), runs);
  }
  std::string path() const { return file("variants.h5").string(); }
};

TEST(ReportPairs, VariantsAreComparedWithTheirBase) {
  using P = std::vector<std::pair<std::string, std::string>>;
  EXPECT_EQ(method_base("shaping:random-embedding"), "shaping");
  EXPECT_EQ(method_base("direct:carry"), "direct");
  EXPECT_EQ(method_base("direct+shaping"), "direct+shaping");
  EXPECT_EQ(comparison_pairs({"scratch", "direct", "shaping", "direct+shaping"}),
            (P{{"shaping", "scratch"}, {"shaping", "direct"}, {"direct+shaping", "scratch"}}));
  EXPECT_EQ(comparison_pairs({"scratch", "shaping:keep", "shaping", "direct:carry"}),
            (P{{"shaping", "scratch"}, {"shaping:keep", "shaping"}, {"shaping:keep", "scratch"}}));
  // Without plain shaping a variant still meets scratch; direct:carry meets direct.
  EXPECT_EQ(comparison_pairs({"scratch", "shaping:constant", "direct", "direct:carry"}),
            (P{{"shaping:constant", "scratch"}, {"shaping:constant", "direct"}, {"direct:carry", "direct"}}));
}

TEST_F(VariantReportTest, VariantsAgainstTheirBaseAndAggregates) {
  // The labels are HDF5 group names of the summary.
  {
    const auto f = h5::File::open(path());
    EXPECT_TRUE(f.root().is_group("summary/" + kDqn + "/shaping:random-embedding"));
    EXPECT_TRUE(f.root().is_group("summary/" + kDqn + "/direct:carry"));
  }
  ReportOptions options;
  options.resamples = 2000;
  options.seed = 3;
  const Report report = compute_report(path(), options);
  const CellReport& a = report.cells[0];
  // Pairs: shaping vs scratch, shaping vs direct; shaping:constant vs shaping, scratch,
  // direct; shaping:random-embedding vs the same three; direct:carry vs direct -> 9 x 2.
  EXPECT_EQ(a.comparisons.size(), 18u);
  // shaping:constant vs shaping, paired: d = -10, +10, 0 -> mean 0, P = (0 + 1 + 0.5) / 3 = 0.5
  // (unpaired it would be 5/9: -210 beats none, each -180 beats -200, -190 and ties -180).
  const Comparison& cs = comparison_of(a, "auc", "shaping:constant", "shaping");
  EXPECT_TRUE(cs.paired);
  EXPECT_DOUBLE_EQ(cs.difference, 0);
  EXPECT_DOUBLE_EQ(cs.probability_of_improvement, 0.5);
  const std::vector<double> constant{-210, -180, -180}, shaping{-200, -190, -180};
  const stats::Interval ci = stats::bootstrap_paired_difference_ci(constant, shaping, 3, 2000, 0.95);
  EXPECT_EQ(cs.ci.low, ci.low);
  EXPECT_EQ(cs.ci.high, ci.high);
  EXPECT_GE(cs.ci.low, -10);
  EXPECT_LE(cs.ci.high, 10);
  // shaping:random-embedding has seeds 0, 1 only: unpaired against shaping's 0, 1, 2;
  // {-260, -150} vs {-200, -190, -180}: -260 loses all, -150 wins all -> 3 / 6.
  const Comparison& rs = comparison_of(a, "auc", "shaping:random-embedding", "shaping");
  EXPECT_FALSE(rs.paired);
  EXPECT_EQ(rs.n_method, 2u);
  EXPECT_DOUBLE_EQ(rs.probability_of_improvement, 0.5);
  EXPECT_DOUBLE_EQ(rs.difference, -205 - (-190));
  // direct:carry vs direct: +10 for every seed -> [10, 10], P = 1; final return too.
  const Comparison& dc = comparison_of(a, "final_return", "direct:carry", "direct");
  EXPECT_TRUE(dc.paired);
  EXPECT_DOUBLE_EQ(dc.ci.low, 10);
  EXPECT_DOUBLE_EQ(dc.ci.high, 10);
  EXPECT_EQ(dc.probability_of_improvement, 1);
  EXPECT_THROW(comparison_of(a, "auc", "direct:carry", "scratch"), std::runtime_error);

  // Aggregate IQM of shaping's AUC scores, by hand:
  //   A: (v + 300) / 150 for -200, -190, -180 -> 100/150, 110/150, 120/150
  //   B: (v + 1000) / 800 for -400, -300, -200 -> 600/800, 700/800, 800/800
  // Pooled and sorted: 0.667, 0.733, 0.75, 0.8, 0.875, 1; drop floor(6/4) = 1 per end:
  //   (110/150 + 600/800 + 120/150 + 700/800) / 4 = 0.7895833...
  // scratch: A 0, 10/150, 20/150; B 0, 100/800, 200/800 -> drop 0 and 0.25:
  //   (0 + 10/150 + 100/800 + 20/150) / 4 = 0.08125.
  const Aggregates& g = report.aggregates;
  EXPECT_TRUE(g.left_out.empty());
  const auto aggregate = [&](const std::string& metric, const std::string& method) -> const AggregateMethod& {
    for (const AggregateMethod& m : g.methods)
      if (m.metric == metric && m.method == method) return m;
    throw std::runtime_error("no aggregate " + method);
  };
  const AggregateMethod& sh = aggregate("auc", "shaping");
  EXPECT_EQ(sh.cells, 2u);
  EXPECT_EQ(sh.runs, 6u);
  EXPECT_DOUBLE_EQ(sh.iqm, (110.0 / 150 + 600.0 / 800 + 120.0 / 150 + 700.0 / 800) / 4);
  EXPECT_DOUBLE_EQ(aggregate("auc", "scratch").iqm, (0 + 10.0 / 150 + 100.0 / 800 + 20.0 / 150) / 4);
  // Its CI is the stratified bootstrap of those two cells' scores.
  const std::vector<std::vector<double>> cells{{100.0 / 150, 110.0 / 150, 120.0 / 150},
                                               {600.0 / 800, 700.0 / 800, 800.0 / 800}};
  const stats::Interval sci = stats::stratified_bootstrap_iqm_ci(cells, 3, 2000, 0.95);
  EXPECT_EQ(sh.ci.low, sci.low);
  EXPECT_EQ(sh.ci.high, sci.high);
  // Final returns are AUC + 50: the same scores.
  EXPECT_DOUBLE_EQ(aggregate("final_return", "shaping").iqm, sh.iqm);
  // Profile at tau = 37/50 = 0.74: scores above it 0.75, 0.8, 0.875, 1 -> 4/6; at tau = 1: none.
  ASSERT_EQ(g.taus.size(), 51u);
  EXPECT_DOUBLE_EQ(sh.profile[37], 4.0 / 6);
  EXPECT_DOUBLE_EQ(sh.profile[50], 0);
  EXPECT_DOUBLE_EQ(sh.profile[0], 1);  // every shaping score is > 0
  EXPECT_DOUBLE_EQ(aggregate("auc", "scratch").profile[0], 4.0 / 6);  // the two 0s are not > 0
  // Variants appear only in the cell that has them.
  EXPECT_EQ(aggregate("auc", "shaping:constant").cells, 1u);
  EXPECT_EQ(aggregate("auc", "shaping:random-embedding").runs, 2u);
  // Probability of improvement across cells: shaping beats scratch on every seed of both cells.
  bool found = false;
  for (const AggregateComparison& c : g.comparisons)
    if (c.metric == "auc" && c.method == "shaping" && c.baseline == "scratch") {
      found = true;
      EXPECT_EQ(c.cells, 2u);
      EXPECT_EQ(c.paired_cells, 2u);
      EXPECT_DOUBLE_EQ(c.probability_of_improvement, 1);
      EXPECT_DOUBLE_EQ(c.ci.low, 1);
    }
  EXPECT_TRUE(found);

  // The text: full labels, columns wide enough, the pairing said.
  std::ostringstream out;
  print_report(out, report);
  const std::string text = out.str();
  for (const std::string& part :
       {std::string("\n  shaping:random-embedding   2/3  "), std::string("\n  direct:carry               3/3  "),
        std::string("\n  shaping:random-embedding vs shaping AUC    difference -15.0"),
        std::string("(unpaired: seeds differ, n 2 vs 3)"),
        std::string("\n  shaping:constant vs shaping         AUC    difference +0.0"),
        std::string("P(improvement) 0.50  (paired by seed, n = 3)"),
        std::string("\n  shaping                   0.79 ["),
        std::string("P(improvement) 1.00 [1.00, 1.00] over 2 cells (2 paired by seed)")})
    EXPECT_NE(text.find(part), std::string::npos) << "missing: " << part << "\n" << text;
  write_report_csv(dir() / "csv", report);
  const std::string csv = read_text(dir() / "csv" / "comparisons.csv");
  EXPECT_NE(csv.find("\n" + kDqn + ",auc,shaping:constant,shaping,3,3,"), std::string::npos) << csv;
}

TEST_F(ReportTest, PrintsEveryCellMethodAndComparison) {
  ReportOptions options;
  options.resamples = 500;
  const Report report = compute_report(path(), options);
  std::ostringstream out;
  print_report(out, report);
  const std::string text = out.str();
  for (const std::string& part :
       {std::string("grid 'constructed', 2 cells, 16 runs (15 complete;"), "\n" + kDqn + "  (dqn: acrobot -> acrobot-restricted, threshold -100, AUC over steps 100..1000)",
        "\n" + kTd3 + "  (td3: pendulum -> pendulum-restricted, threshold -200", std::string("source on acrobot: final -80.0"),
        std::string("\n  scratch            3/3  -250.0 ["), std::string("\n  direct+shaping     2/3"),
        std::string("shaping vs scratch         AUC    difference +190.0 ["), std::string("P(improvement) 1.00  (paired by seed, n = 3)"),
        std::string("direct+shaping vs scratch  AUC    difference +100.0"), std::string("P(improvement) 0.75  (unpaired: seeds differ, n 2 vs 3)"),
        std::string("\nacross cells (rliable)"), std::string("left out (all runs equal, no scale): auc: " + kTd3)})
    EXPECT_NE(text.find(part), std::string::npos) << "missing: " << part << "\n" << text;
}

TEST_F(ReportTest, CsvFilesHoldEveryRunAndStatistic) {
  ReportOptions options;
  options.thresholds[kDqn] = -250;  // by cell name
  options.resamples = 500;
  const Report report = compute_report(path(), options);
  const fs::path out = dir() / "new" / "csv";  // created with its parent
  write_report_csv(out, report);
  const std::string runs = read_text(out / "run_stats.csv");
  EXPECT_EQ(runs.substr(0, runs.find('\n')), "run_id,cell,method,seed,status,final_return,auc,steps_to_threshold");
  EXPECT_EQ(std::count(runs.begin(), runs.end(), '\n'), static_cast<std::ptrdiff_t>(1 + runs_.size()));
  // scratch seed 1: f = -250, AUC = -300, reaches at 900; the failed run has empty fields.
  EXPECT_NE(runs.find("\n" + kDqn + "/scratch/seed1," + kDqn + ",scratch,1,complete,-250,-300,900\n"), std::string::npos)
      << runs;
  EXPECT_NE(runs.find("\n" + kDqn + "/direct+shaping/seed2," + kDqn + ",direct+shaping,2,failed,,,\n"), std::string::npos)
      << runs;
  EXPECT_NE(runs.find("\n" + kDqn + "/direct+shaping/seed1," + kDqn + ",direct+shaping,1,complete,-250,-300,\n"),
            std::string::npos) << runs;  // never reaches: empty

  const std::string summary = read_text(out / "summary.csv");
  EXPECT_EQ(summary.substr(0, summary.find('\n')),
            "cell,method,task,runs,complete,final_n,final_mean,final_ci_low,final_ci_high,final_std,auc_n,auc_mean,"
            "auc_ci_low,auc_ci_high,auc_std,auc_from_step,auc_to_step,threshold,reached,median_steps_to_threshold");
  // 2 + 4 + 2 rows (dqn source + 4 methods, td3 source + scratch) and the header.
  EXPECT_EQ(std::count(summary.begin(), summary.end(), '\n'), 8);
  const MethodReport& scratch = method_of(report.cells[0], "scratch");
  std::ostringstream want;
  want << "\n" << kDqn << ",scratch,acrobot-restricted,3,3,3,-250,";
  EXPECT_NE(summary.find(want.str()), std::string::npos) << summary;
  EXPECT_NE(summary.find(",3,-300,"), std::string::npos) << summary;
  EXPECT_NE(summary.find(",100,1000,-250,3,900\n"), std::string::npos) << summary;  // scratch's tail
  EXPECT_NE(summary.find(",direct+shaping,acrobot-restricted,3,2,2,-150,"), std::string::npos) << summary;
  EXPECT_NE(summary.find(",100,1000,-250,1,\n"), std::string::npos) << summary;  // median never: empty
  EXPECT_GT(scratch.auc.ci.high, scratch.auc.ci.low);

  const std::string comparisons = read_text(out / "comparisons.csv");
  EXPECT_EQ(comparisons.substr(0, comparisons.find('\n')),
            "cell,metric,method,baseline,n_method,n_baseline,mean_method,mean_baseline,difference,ci_low,ci_high,"
            "probability_of_improvement,paired");
  EXPECT_EQ(std::count(comparisons.begin(), comparisons.end(), '\n'), 7);
  EXPECT_NE(comparisons.find("\n" + kDqn + ",auc,shaping,scratch,3,3,-110,-300,190,"), std::string::npos) << comparisons;
  EXPECT_NE(comparisons.find("\n" + kDqn + ",auc,direct+shaping,scratch,2,3,-200,-300,100,"), std::string::npos)
      << comparisons;
  EXPECT_NE(comparisons.find(",0.75,0\n"), std::string::npos) << comparisons;  // unpaired
  EXPECT_NE(comparisons.find(",190,190,1,1\n"), std::string::npos) << comparisons;  // paired: CI [190, 190]

  // Aggregates: one cell with a scale (the td3 cell's single run has none), 4 methods x 2 metrics.
  const std::string aggregates = read_text(out / "aggregates.csv");
  EXPECT_EQ(aggregates.substr(0, aggregates.find('\n')), "metric,method,cells,runs,iqm,ci_low,ci_high");
  EXPECT_EQ(std::count(aggregates.begin(), aggregates.end(), '\n'), 9);
  const std::string profiles = read_text(out / "profiles.csv");
  EXPECT_EQ(profiles.substr(0, profiles.find('\n')), "metric,method,tau,fraction,fraction_low,fraction_high");
  EXPECT_EQ(std::count(profiles.begin(), profiles.end(), '\n'), 1 + 8 * 51);
  const std::string pairs = read_text(out / "aggregate_comparisons.csv");
  EXPECT_NE(pairs.find("\nauc,shaping,scratch,1,1,1,1,1\n"), std::string::npos) << pairs;
}

TEST_F(ReportTest, BadInputIsAClearError) {
  // Missing file.
  expect_error<std::runtime_error>([&] { compute_report(file("missing.h5").string()); },
                                   {"missing.h5", "No such file"});
  // Not HDF5.
  std::ofstream(file("text.h5")) << "hello\n";
  expect_error<std::runtime_error>([&] { compute_report(file("text.h5").string()); }, {"text.h5", "not an HDF5 file"});
  // Another qshape format (a run file), and no format at all.
  {
    h5::AtomicFileWriter writer(file("run.h5"));
    h5::write_format(writer.root(), "qshape-run", 1);
    writer.commit();
  }
  expect_error<std::runtime_error>([&] { compute_report(file("run.h5").string()); },
                                   {file("run.h5").string() + ": not a qshape results file", "qshape-run"});
  {
    h5::AtomicFileWriter writer(file("plain.h5"));
    writer.root().create_group("runs");
    writer.commit();
  }
  expect_error<std::runtime_error>([&] { compute_report(file("plain.h5").string()); },
                                   {"plain.h5: not a qshape results file", "no qshape_format"});
  // A newer version.
  {
    h5::AtomicFileWriter writer(file("v2.h5"));
    h5::write_format(writer.root(), "qshape-results", 2);
    writer.commit();
  }
  expect_error<std::runtime_error>([&] { compute_report(file("v2.h5").string()); },
                                   {"v2.h5: not a qshape results file", "version 2"});
  // A results file without /summary.
  {
    h5::AtomicFileWriter writer(file("nosummary.h5"));
    write_results_header(writer.root(), "x", "");
    writer.root().create_group("runs");
    writer.commit();
  }
  expect_error<std::runtime_error>([&] { compute_report(file("nosummary.h5").string()); },
                                   {"nosummary.h5", "no /summary group"});

  // CSV directories that cannot be made: under a regular file, or a file itself.
  const Report report = compute_report(path(), ReportOptions{{}, 100, 0.95, 0});
  std::ofstream(file("plain.txt")) << "x";
  expect_error<std::runtime_error>([&] { write_report_csv(file("plain.txt") / "csv", report); },
                                   {"cannot create directory", "plain.txt/csv"});
  expect_error<std::runtime_error>([&] { write_report_csv(file("plain.txt"), report); },
                                   {"plain.txt", "is not a directory"});
}

TEST_F(ReportTest, CommandPrintsWritesCsvAndRefusesBadInput) {
  const auto r = cli("report results.h5 --csv out --threshold-dqn=-250 --resamples 300");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find(kDqn + "  (dqn: acrobot -> acrobot-restricted, threshold -250"), std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find(kTd3 + "  (td3: pendulum -> pendulum-restricted, threshold -200"), std::string::npos)
      << r.output;
  EXPECT_TRUE(fs::exists(file("out/run_stats.csv")) && fs::exists(file("out/summary.csv")) &&
              fs::exists(file("out/comparisons.csv")));
  // Space-separated negative value, family and KEY=X forms.
  const auto family = cli("report results.h5 --threshold-acrobot -150 --threshold " + shell_quote(kTd3 + "=-175"));
  ASSERT_EQ(family.exit_code, 0) << family.output;
  EXPECT_NE(family.output.find("threshold -150,"), std::string::npos) << family.output;
  EXPECT_NE(family.output.find("threshold -175,"), std::string::npos) << family.output;

  const auto bad_threshold = cli("report results.h5 --threshold dqn=abc");
  EXPECT_NE(bad_threshold.exit_code, 0);
  EXPECT_NE(bad_threshold.output.find("'abc' is not a number"), std::string::npos) << bad_threshold.output;
  const auto missing = cli("report nothing.h5");
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(missing.output.find("nothing.h5"), std::string::npos) << missing.output;
  {
    h5::AtomicFileWriter writer(file("run.h5"));
    h5::write_format(writer.root(), "qshape-run", 1);
    writer.commit();
  }
  const auto foreign = cli("report run.h5");
  EXPECT_NE(foreign.exit_code, 0);
  EXPECT_NE(foreign.output.find("run.h5: not a qshape results file"), std::string::npos) << foreign.output;
  std::ofstream(file("blocker")) << "x";
  const auto csv = cli("report results.h5 --csv blocker/csv");
  EXPECT_NE(csv.exit_code, 0);
  EXPECT_NE(csv.output.find("--csv blocker/csv: no directory blocker"), std::string::npos) << csv.output;
  // --png without a usable Python: a clear message.
  const auto no_python = cli("report results.h5 --png f.png", "QSHAPE_PYTHON=/nonexistent/python3");
  EXPECT_NE(no_python.exit_code, 0);
  EXPECT_NE(no_python.output.find("--png needs /nonexistent/python3"), std::string::npos) << no_python.output;
  EXPECT_FALSE(fs::exists(file("f.png")));
}

// --csv's tidy tables: runs.csv one row per run with every attribute its own
// column, curves.csv one row per training episode; existing files need --force.
TEST_F(ReportTest, CommandWritesTidyTablesAndRefusesToOverwrite) {
  const auto r = cli("report results.h5 --csv out --resamples 100");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string runs = read_text(file("out/runs.csv"));
  EXPECT_EQ(runs.substr(0, runs.find('\n')),
            "run,run_id,cell,role,algo,source_task,target_task,method,base_method,potential,terminal_potential,seed,"
            "task,status,message,episodes,config,direct_optimizer,model_hash,source_run,total_steps,updates,wall_time");
  EXPECT_EQ(std::count(runs.begin(), runs.end(), '\n'), static_cast<std::ptrdiff_t>(1 + runs_.size()));
  // Run 7 is scratch seed 1; the file has no /summary cell attributes, so the cell comes from its runs.
  EXPECT_NE(runs.find("\n7," + kDqn + "/scratch/seed1," + kDqn + ",target,dqn,acrobot,acrobot-restricted,scratch,"
                      "scratch,,,1,acrobot-restricted,complete,,10,,,,0,1000,1000,1.0\n"),
            std::string::npos) << runs;
  EXPECT_NE(runs.find("\n2," + kTd3 + "/source/seed0," + kTd3 + ",source,td3,pendulum,pendulum-restricted,source,"
                      "source,,,0,pendulum,complete,,5,"),
            std::string::npos) << runs;
  // No method attributes in this file: they come from the label (direct methods start a fresh optimiser).
  EXPECT_NE(runs.find(",direct+shaping,direct+shaping,z,zero,2,acrobot-restricted,failed,it broke,0,,fresh,"),
            std::string::npos) << runs;
  const std::string curves = read_text(file("out/curves.csv"));
  EXPECT_EQ(curves.substr(0, curves.find('\n')),
            "run_id,cell,algo,source_task,target_task,method,potential,seed,episode,end_step,return,length");
  // 2 x 10 + 5 source episodes, 3 x 3 x 10 + 2 x 10 dqn targets, 5 td3 target episodes.
  EXPECT_EQ(std::count(curves.begin(), curves.end(), '\n'), 1 + 140);
  // Scratch seed 1, episode 3: return -390 + 20 * 2, ended at step 300; returns always read as reals.
  EXPECT_NE(curves.find("\n" + kDqn + "/scratch/seed1," + kDqn + ",dqn,acrobot,acrobot-restricted,scratch,,1,3,300,"
                        "-350.0,100\n"),
            std::string::npos) << curves;

  const auto again = cli("report results.h5 --csv out --resamples 100");
  EXPECT_EQ(again.exit_code, 1);
  EXPECT_NE(again.output.find("--csv 'out/run_stats.csv' exists; pass --force to replace it"), std::string::npos)
      << again.output;
  for (const std::string& name : report_csv_files()) fs::remove(file("out") / name);
  const auto tidy_left = cli("report results.h5 --csv out --resamples 100");
  EXPECT_NE(tidy_left.output.find("--csv 'out/runs.csv' exists"), std::string::npos) << tidy_left.output;
  EXPECT_FALSE(fs::exists(file("out/run_stats.csv")));  // refused before anything was written
  std::ofstream(file("out/curves.csv")) << "stale";
  const auto forced = cli("report results.h5 --csv out --resamples 100 --force");
  ASSERT_EQ(forced.exit_code, 0) << forced.output;
  EXPECT_EQ(read_text(file("out/curves.csv")), curves);
  EXPECT_EQ(read_text(file("out/runs.csv")), runs);
}

TEST_F(ReportTest, CommandDrawsTheFigure) {
  const std::string python = testing::python_with_h5py();
  if (python != "/usr/bin/python3" ||
      run_command("/usr/bin/python3 -c 'import h5py, matplotlib'").exit_code != 0)
    GTEST_SKIP() << "no /usr/bin/python3 with h5py and matplotlib";
  const auto r = cli("report results.h5 --png figure.png --resamples 100");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ASSERT_TRUE(fs::exists(file("figure.png"))) << r.output;
  std::ifstream in(file("figure.png"), std::ios::binary);
  char magic[4] = {};
  in.read(magic, 4);
  EXPECT_EQ(std::string(magic + 1, 3), "PNG");
  // The plotting script with the source runs too (the report drew without them).
  const std::string tool = std::string(QSHAPE_TOOLS_DIR) + "/plot_results.py";
  const auto p = run_command(python + " " + shell_quote(tool) + " " + shell_quote(path()) + " --out " +
                             shell_quote(file("p.png").string()) + " --with-source --x steps");
  EXPECT_EQ(p.exit_code, 0) << p.output;
  EXPECT_TRUE(fs::exists(file("p.png")));
}

// ---- Figures ------------------------------------------------------------------

bool have_matplotlib() {
  return run_command("/usr/bin/python3 -c 'import h5py, matplotlib, numpy'").exit_code == 0;
}

std::string read_binary(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream bytes;
  bytes << in.rdbuf();
  return bytes.str();
}

// Width and height of a PNG from its IHDR chunk (big-endian at bytes 16..23).
std::pair<unsigned, unsigned> png_size(const fs::path& path) {
  const std::string b = read_binary(path);
  if (b.size() < 24 || b.substr(1, 3) != "PNG") return {0, 0};
  const auto word = [&](std::size_t at) {
    unsigned v = 0;
    for (std::size_t k = 0; k < 4; ++k) v = (v << 8) | static_cast<unsigned char>(b[at + k]);
    return v;
  };
  return {word(16), word(20)};
}

// The text drawn in an SVG (matplotlib keeps text as <text> with svg.fonttype none).
std::vector<std::string> svg_texts(const std::string& svg) {
  std::vector<std::string> texts;
  const std::regex element("<text[^>]*>([^<]*)</text>");
  for (auto it = std::sregex_iterator(svg.begin(), svg.end(), element); it != std::sregex_iterator(); ++it)
    texts.push_back((*it)[1]);
  return texts;
}

bool any_contains(const std::vector<std::string>& texts, const std::string& part) {
  return std::any_of(texts.begin(), texts.end(), [&](const std::string& t) { return t.find(part) != std::string::npos; });
}

// Distinct axes (panels, colour bars) of a matplotlib SVG: its <g id="axes_N"> groups.
std::size_t svg_axes(const std::string& svg) {
  std::set<std::string> ids;
  const std::regex group("id=\"(axes_[0-9]+)\"");
  for (auto it = std::sregex_iterator(svg.begin(), svg.end(), group); it != std::sregex_iterator(); ++it)
    ids.insert((*it)[1]);
  return ids.size();
}

TEST_F(ReportTest, ResultsFigureHasTheCellsAndTheAggregates) {
  if (!have_matplotlib()) GTEST_SKIP() << "no /usr/bin/python3 with h5py and matplotlib";
  ReportOptions options;
  options.resamples = 200;
  write_report_csv(file("stats"), compute_report(path(), options));
  const std::string tool = "/usr/bin/python3 " + shell_quote(std::string(QSHAPE_TOOLS_DIR) + "/plot_results.py") +
                           " " + shell_quote(path());
  const auto draw = [&](const std::string& args) {
    return run_command("cd " + shell_quote(dir().string()) + " && " + tool + " " + args);
  };
  // PNG at the default 200 dpi: 2 cells + 2 aggregate panels in one row of 3.5 x 2.75 in
  // panels plus 0.75 in for the legend: 14 x 3.5 in -> 2800 x 700 px.
  auto r = draw("--out fig.png --stats stats");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(png_size(file("fig.png")), (std::pair<unsigned, unsigned>{2800, 700}));
  // Without --stats only the cells: 2 panels, 7 x 3.5 in.
  r = draw("--out cells.png");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(png_size(file("cells.png")), (std::pair<unsigned, unsigned>{1400, 700}));
  // Size and resolution as asked.
  r = draw("--out sized.png --stats stats --size 8x5 --dpi 300 --font-size 7 --columns 2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(png_size(file("sized.png")), (std::pair<unsigned, unsigned>{2400, 1500}));

  // SVG: vector, text kept as text; read back the panels.
  r = draw("--out fig.svg --stats stats");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string svg = read_text(file("fig.svg"));
  EXPECT_EQ(svg_axes(svg), 4u);
  const std::vector<std::string> texts = svg_texts(svg);
  for (const char* part : {"across cells: IQM, 95% CI", "across cells: performance profile",
                                  "n = 2-3 runs per method", "n = 1 run per method", "mean \u00b1 std over runs",
                                  "IQM of normalised AUC", "environment steps", "episode"})
    EXPECT_TRUE(any_contains(texts, part)) << "no text '" << part << "' in fig.svg";
  // The legend is one, outside the panels (a figure legend, not in an axes group).
  EXPECT_EQ(std::count_if(texts.begin(), texts.end(), [](const std::string& t) { return t == "shaping"; }), 2)
      << "the legend's entry and the IQM panel's label";
  // Auto x axis: steps for the Acrobot cell, episodes (integer ticks) for Pendulum: no 1.5.
  EXPECT_FALSE(any_contains(texts, "1.5")) << "episode ticks are integers";
  // The grid name is metadata, not drawn.
  EXPECT_FALSE(any_contains(texts, "constructed"));
  EXPECT_NE(svg.find("<dc:title>qshape results: constructed</dc:title>"), std::string::npos);

  // Evaluation curves, PDF.
  r = draw("--out eval.pdf --curves eval --band ci --stats stats --metric final_return");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(read_binary(file("eval.pdf")).substr(0, 5), "%PDF-");
  r = draw("--out eval.svg --curves eval");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::vector<std::string> eval = svg_texts(read_text(file("eval.svg")));
  EXPECT_TRUE(any_contains(eval, "evaluation return"));
  EXPECT_FALSE(any_contains(eval, "moving average"));

  // Bad input: clear messages, nothing written.
  for (const auto& [args, message] :
       std::vector<std::pair<std::string, std::string>>{{"--out fig.jpg", "the extension must be one of .png, .pdf, .svg"},
                                                        {"--out nodir/fig.png", "no directory"},
                                                        {"--out x.png --stats nothere", "--stats nothere: no such directory"},
                                                        {"--out x.png --size 3", "expected WxH"}}) {
    r = draw(args);
    EXPECT_NE(r.exit_code, 0) << args;
    EXPECT_NE(r.output.find(message), std::string::npos) << args << "\n" << r.output;
  }
  EXPECT_FALSE(fs::exists(file("x.png")));
  fs::create_directories(file("empty"));
  r = draw("--out x.png --stats empty");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("no aggregates.csv"), std::string::npos) << r.output;

  // `qshape report --png` draws the aggregate panels too (from CSV files it writes and removes).
  const auto c = cli("report results.h5 --png report.svg --resamples 100");
  ASSERT_EQ(c.exit_code, 0) << c.output;
  EXPECT_EQ(svg_axes(read_text(file("report.svg"))), 4u);
}

TEST_F(ReportTest, PotentialFigureIsAGridWithTheHashInTheMetadata) {
  if (!have_matplotlib()) GTEST_SKIP() << "no /usr/bin/python3 with h5py and matplotlib";
  // Two tiny potential files (docs/hdf5_layout.md, "Potential file"): an actor-critic one
  // with 9 torques, and a DQN one.
  std::ofstream(file("make.py")) << R"PY(
import h5py, numpy as np
for name, torques in (("ac.h5", 9), ("dqn.h5", 0)):
    with h5py.File(name, "w") as f:
        f.attrs["qshape_format"] = "qshape-potential"
        f.attrs["qshape_format_version"] = 1
        f.attrs["model_hash"] = "fnv1a64:0123456789abcdef"
        f.attrs["algo"] = "td3" if torques else "dqn"
        f.attrs["source_task"] = "pendulum"
        f.attrs["task"] = "pendulum-restricted"
        f.attrs["z_size"] = 12
        f.attrs["slice"] = "the whole Pendulum state space: obs = [cos theta, sin theta, thdot]"
        for k, label in enumerate(("theta (rad)", "thdot (rad/s)")):
            f["axis_%d" % k] = np.linspace(-1, 1, 5)
            f["axis_%d" % k].attrs["label"] = label
        shape = (5, 5, torques) if torques else (5, 5)
        f["phi"] = np.arange(np.prod(shape), dtype=np.float32).reshape(shape)
        if torques:
            f["torques"] = np.linspace(0, 2, torques).astype(np.float32)
)PY";
  const std::string in_dir = "cd " + shell_quote(dir().string()) + " && /usr/bin/python3 ";
  ASSERT_EQ(run_command(in_dir + "make.py").exit_code, 0);
  const std::string tool = shell_quote(std::string(QSHAPE_TOOLS_DIR) + "/plot_potential.py");
  // Actor-critic: 4 torque panels and the max, in 2 rows of 3 (one colour bar):
  // (3 x 3.25 + 1.25) x (2 x 3 + 0.75) in = 11 x 6.75 in -> 2200 x 1350 px at 200 dpi.
  auto r = run_command(in_dir + tool + " ac.h5 --out ac.png");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(png_size(file("ac.png")), (std::pair<unsigned, unsigned>{2200, 1350}));
  r = run_command(in_dir + tool + " ac.h5 --out ac.svg");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string svg = read_text(file("ac.svg"));
  const std::vector<std::string> texts = svg_texts(svg);
  // Torques 0, 0.25, ..., 2: picks 0, 3, 5, 8 of linspace(0, 8, 4) rounded -> 0, 0.75, 1.25, 2.
  for (const char* part : {"a = 0 N", "a = 0.75 N", "a = 1.25 N", "a = 2 N", "max over 9 torques",
                                  "TD3 source (pendulum) on pendulum-restricted, |Z| = 12"})
    EXPECT_TRUE(any_contains(texts, part)) << "no text '" << part << "' in ac.svg";
  EXPECT_EQ(std::count_if(texts.begin(), texts.end(), [](const std::string& t) { return t.find("(s, a = ") != std::string::npos; }),
            4);
  // The hash only in the metadata.
  EXPECT_FALSE(any_contains(texts, "0123456789abcdef"));
  EXPECT_NE(svg.find("model_hash fnv1a64:0123456789abcdef"), std::string::npos);
  // DQN: one panel, at least 6 in wide: 6 x 3.75 in -> 1200 x 750; --size and PDF.
  r = run_command(in_dir + tool + " dqn.h5 --out dqn.png");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(png_size(file("dqn.png")), (std::pair<unsigned, unsigned>{1200, 750}));
  r = run_command(in_dir + tool + " ac.h5 --out ac2.png --size 6x4 --dpi 250 --columns 5 --font-size 6");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(png_size(file("ac2.png")), (std::pair<unsigned, unsigned>{1500, 1000}));
  r = run_command(in_dir + tool + " ac.h5 --out ac.pdf");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(read_binary(file("ac.pdf")).substr(0, 5), "%PDF-");
  r = run_command(in_dir + tool + " ac.h5 --out ac.gif");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("the extension must be one of"), std::string::npos) << r.output;
}

// A figure or CSV directory that cannot be written is refused before the
// report is computed, not after it was printed.
TEST_F(ReportTest, CommandChecksItsOutputsBeforeAnyWork) {
  const auto png = cli("report results.h5 --png missing_dir/fig.png");
  EXPECT_EQ(png.exit_code, 1) << png.output;
  EXPECT_NE(png.output.find("--png missing_dir/fig.png: no directory missing_dir"), std::string::npos) << png.output;
  EXPECT_EQ(png.output.find("shaping vs scratch"), std::string::npos) << png.output;  // no report
  const auto gif = cli("report results.h5 --png fig.gif");
  EXPECT_EQ(gif.exit_code, 2) << gif.output;
  EXPECT_NE(gif.output.find("the extension must be one of .png, .pdf, .svg"), std::string::npos) << gif.output;
  std::ofstream(file("afile")) << "x";
  const auto csv = cli("report results.h5 --csv afile");
  EXPECT_EQ(csv.exit_code, 1) << csv.output;
  EXPECT_NE(csv.output.find("--csv afile: exists and is not a directory"), std::string::npos) << csv.output;
  EXPECT_EQ(csv.output.find("shaping vs scratch"), std::string::npos) << csv.output;
}

// `--threshold KEY=X` with a KEY that is no cell, algorithm or family is
// refused before any work; `--json` holds the numbers the report computes.
TEST_F(ReportTest, CommandRefusesUnknownThresholdKeysAndWritesJson) {
  const auto unknown = cli("report results.h5 --threshold foo=1 --threshold dqn=-90");
  EXPECT_EQ(unknown.exit_code, 2) << unknown.output;
  EXPECT_EQ(unknown.output.rfind("qshape: error: --threshold foo=...: unknown key 'foo' (known keys: ", 0), 0u)
      << unknown.output;
  EXPECT_NE(unknown.output.find(kDqn), std::string::npos) << unknown.output;  // the file's cells are keys
  EXPECT_EQ(unknown.output.find("shaping vs scratch"), std::string::npos) << unknown.output;  // no report

  const auto r = cli("report results.h5 --resamples 300 --threshold " + shell_quote(kDqn + "=-150") +
                     " --threshold td3=-300 --json report.json");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("shaping vs scratch"), std::string::npos) << r.output;  // and the text
  if (run_command("python3 -c 'import json'").exit_code != 0) GTEST_SKIP() << "no python3 to read the JSON";
  ReportOptions options;
  options.resamples = 300;
  options.thresholds = {{kDqn, -150.0}, {"td3", -300.0}};
  const Report report = compute_report(path(), options);
  // Python prints what it read, numbers by repr (the shortest text that reads
  // back, as the JSON has them); the same lines from the report in C++.
  const auto repr = [](double x) {
    if (!std::isfinite(x)) return std::string("None");
    char text[32];
    std::string s(text, std::to_chars(text, text + sizeof text, x).ptr);
    if (s.find_first_of(".en") == std::string::npos) s += ".0";  // python's repr of an integral float
    return s;
  };
  std::string expected;
  for (const CellReport& cell : report.cells) {
    expected += "cell " + cell.name + " " + repr(cell.threshold) + "\n";
    for (const MethodReport& m : cell.methods)
      expected += "method " + m.method + " " + std::to_string(m.complete) + " " + repr(m.final_return.mean) + " " +
                  repr(m.auc.ci.low) + " " + std::to_string(m.reached) + "\n";
    for (const Comparison& c : cell.comparisons)
      expected += "comparison " + c.metric + " " + c.method + " " + c.baseline + " " + repr(c.difference) + "\n";
  }
  expected += "runs " + std::to_string(report.runs.size()) + "\n";
  const std::string script = R"PY(
import json, sys
r = json.load(open(sys.argv[1]))
assert r["command"] == "report" and r["resamples"] == 300, r
f = lambda x: "None" if x is None else repr(float(x))
for c in r["cells"]:
    print("cell", c["name"], f(c["threshold"]))
    for m in c["methods"]:
        print("method", m["method"], m["complete"], f(m["final_return"]["mean"]), f(m["auc"]["ci"][0]), m["reached"])
    for k in c["comparisons"]:
        print("comparison", k["metric"], k["method"], k["baseline"], f(k["difference"]))
print("runs", len(r["runs"]))
)PY";
  const auto py = run_command("python3 -c " + shell_quote(script) + " " + shell_quote(file("report.json").string()));
  ASSERT_EQ(py.exit_code, 0) << py.output;
  EXPECT_EQ(py.output, expected);
  EXPECT_NE(expected.find("cell " + kDqn + " -150.0\n"), std::string::npos) << expected;
}

}  // namespace
}  // namespace qshape
