// Results files (include/qshape/experiment/results_file.hpp, docs/results_layout.md):
// the summary of synthetic runs read back with qshape and recomputed from the
// raw curves with h5py + numpy; tools/plot_results.py draws it.
#include "qshape/experiment/results_file.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <map>
#include <string>

#include "qshape/experiment/experiment_config.hpp"
#include "test_support.hpp"

namespace qshape {
namespace {

using qshape::testing::expect_error;
using qshape::testing::python_with_h5py;
using qshape::testing::run_command;
using qshape::testing::shell_quote;
namespace fs = std::filesystem;

// A deterministic synthetic run: 12 + 3 r episodes of varying length, the
// returns rising with the episode, an evaluation of 3 episodes every 500 steps.
TrainCurves synthetic_run(int r, int method) {
  TrainCurves c;
  std::int64_t step = 0;
  const int episodes = 12 + 3 * r;
  for (int i = 0; i < episodes; ++i) {
    const std::int64_t length = 60 + (i * 7 + r * 13 + method * 5) % 50;
    step += length;
    c.episodes.push_back({-500.0 + 12.0 * i + 7.0 * r + 20.0 * method + (i % 3), length, step, 0.01 * i});
  }
  c.steps = step + 37;  // an episode still running at the end
  for (std::int64_t s = 500; s <= c.steps; s += 500)
    c.evals.push_back({s, {-400.0 + 0.1 * s + r, -410.0 + 0.1 * s, -390.0 + 0.1 * s - method}});
  c.evals.push_back({c.steps, {-100.0 + r, -90.0, -95.0}});
  c.updates = c.steps / 4;
  c.wall_time = 1.5 + r;
  return c;
}

const char* kGrid = R"([grid]
name = "synthetic"
seeds = 3
[[cell]]
algo = "dqn"
source_task = "acrobot"
target_task = "acrobot-restricted"
preset = "zoo"
source_steps = 3000
target_steps = 2000
methods = ["scratch", "shaping"]
[[cell]]
algo = "td3"
source_task = "pendulum"
target_task = "pendulum-restricted"
preset = "rltools"
source_steps = 3000
target_steps = 2000
methods = ["scratch"]
)";

class ResultsFileTest : public qshape::testing::TempDirTest {
 protected:
  // Writes a results file of the synthetic grid: 3 runs of dqn scratch and
  // shaping, 1 run (n = 1) of td3 scratch; returns the groups summarised.
  void write_file(const std::string& name) {
    grid_ = parse_grid_config(kGrid, "synthetic.toml");
    const std::string dqn = grid_.cells[0].name, td3 = grid_.cells[1].name;
    struct Spec {
      std::string cell, method;
      int method_index, count;
    };
    for (const Spec& s : {Spec{dqn, "scratch", 0, 3}, Spec{dqn, "shaping", 1, 3}, Spec{td3, "scratch", 0, 1}})
      for (int r = 0; r < s.count; ++r) runs_.push_back({s.cell, s.method, synthetic_run(r, s.method_index)});
    std::map<std::pair<std::string, std::string>, MethodCurves> groups;
    for (const auto& run : runs_) {
      auto& g = groups[{run.cell, run.method}];
      g.cell = run.cell;
      g.method = run.method;
      g.runs.push_back(&run.curves);
    }
    for (auto& [key, g] : groups) groups_.push_back(g);

    h5::AtomicFileWriter writer(file(name));
    const h5::Group root = writer.root();
    write_results_header(root, grid_.name, grid_.text);
    for (std::size_t i = 0; i < runs_.size(); ++i) {
      const h5::Group run = root.create_group("runs/" + std::to_string(i));
      run.set_attr_string("cell", runs_[i].cell);
      run.set_attr_string("method", runs_[i].method);
      write_run_curves(run, runs_[i].curves);
    }
    options_.resamples = 500;
    options_.seed = 4;
    options_.step_interval = 100;
    write_summary(root, groups_, options_, &grid_);
    writer.commit();
  }

  struct Run {
    std::string cell, method;
    TrainCurves curves;
  };
  GridConfig grid_;
  std::vector<Run> runs_;  // stable: reserved below
  std::vector<MethodCurves> groups_;
  SummaryOptions options_;

  void SetUp() override {
    TempDirTest::SetUp();
    runs_.reserve(16);
  }
};

void expect_same(const std::vector<double>& got, const std::vector<double>& want, const std::string& what) {
  ASSERT_EQ(got.size(), want.size()) << what;
  for (std::size_t i = 0; i < got.size(); ++i) {
    if (std::isnan(want[i])) EXPECT_TRUE(std::isnan(got[i])) << what << "[" << i << "]";
    else EXPECT_EQ(got[i], want[i]) << what << "[" << i << "]";
  }
}

TEST_F(ResultsFileTest, SummaryReadsBackAsComputed) {
  write_file("results.h5");
  const h5::File f = h5::File::open(file("results.h5"));
  const h5::Group root = f.root();
  EXPECT_EQ(h5::check_format(root, kResultsFormat, 1, 1), 1);
  EXPECT_EQ(root.attr_string("grid_config"), kGrid);
  EXPECT_EQ(root.attr_string("grid_name"), "synthetic");

  // Run curves round-trip exactly.
  const TrainCurves back = read_run_curves(root.open_group("runs/4"));
  ASSERT_EQ(back.episodes.size(), runs_[4].curves.episodes.size());
  EXPECT_EQ(back.episodes[3].end_step, runs_[4].curves.episodes[3].end_step);
  EXPECT_EQ(back.episodes[3].episode_return, runs_[4].curves.episodes[3].episode_return);
  ASSERT_EQ(back.evals.size(), runs_[4].curves.evals.size());
  EXPECT_EQ(back.evals.back().returns, runs_[4].curves.evals.back().returns);
  EXPECT_EQ(back.steps, runs_[4].curves.steps);
  EXPECT_EQ(back.wall_time, runs_[4].curves.wall_time);

  for (const auto& g : groups_) {
    const MethodSummary s = summarise_method(g.runs, options_);
    const h5::Group m = root.open_group("summary/" + g.cell + "/" + g.method);
    EXPECT_EQ(m.attr_int("runs"), static_cast<std::int64_t>(g.runs.size()));
    EXPECT_EQ(m.attr_int("window"), 7);
    for (const auto& [axis, c] : {std::pair{"episodes", &s.episodes}, std::pair{"steps", &s.steps},
                                  std::pair{"eval", &s.eval}}) {
      const std::string where = g.cell + "/" + g.method + "/" + axis;
      const h5::Group a = m.open_group(axis);
      expect_same(a.read_1d<double>("x"), c->x, where + "/x");
      expect_same(a.read_1d<double>("mean"), c->mean, where + "/mean");
      expect_same(a.read_1d<double>("std"), c->std, where + "/std");
      expect_same(a.read_1d<double>("ci_low"), c->ci_low, where + "/ci_low");
      expect_same(a.read_1d<double>("ci_high"), c->ci_high, where + "/ci_high");
      expect_same(a.read_1d<double>("iqm"), c->iqm, where + "/iqm");
      EXPECT_EQ(a.read_1d<std::int64_t>("n_runs"), c->n_runs) << where;
    }
  }
  // Cell attributes from the grid; the steps axis ends at the largest budget.
  const h5::Group cell = root.open_group("summary/" + grid_.cells[0].name);
  EXPECT_EQ(cell.attr_string("algo"), "dqn");
  EXPECT_EQ(cell.attr_string("target_task"), "acrobot-restricted");
  const auto x = cell.open_group("scratch/steps").read_1d<double>("x");
  ASSERT_FALSE(x.empty());
  EXPECT_EQ(x.front(), 100);
  EXPECT_EQ(x.back(), static_cast<double>(runs_[2].curves.steps));  // run 2 has the most episodes
  // n = 1 (td3): std NaN, CI degenerate.
  const h5::Group one = root.open_group("summary/" + grid_.cells[1].name + "/scratch/episodes");
  EXPECT_TRUE(std::isnan(one.read_1d<double>("std")[0]));
  EXPECT_EQ(one.read_1d<double>("ci_low")[0], one.read_1d<double>("mean")[0]);
}

TEST_F(ResultsFileTest, H5pyRecomputesTheSummaryFromTheRawCurves) {
  const std::string python = python_with_h5py();
  if (python.empty()) GTEST_SKIP() << "no Python with h5py";
  write_file("results.h5");
  // The summary, recomputed from /runs/<i>/curves with numpy alone, as
  // docs/results_layout.md defines it.
  const auto script = file("check.py");
  std::ofstream(script) << R"PY(
import sys
import h5py, numpy as np

def moving_average(x, w):
    h, n = w // 2, len(x)
    return np.array([np.mean(x[max(0, i - h):min(n, i + h + 1)]) for i in range(n)])

def iqm(v):
    v = np.sort(v); g = len(v) // 4
    return v[g:len(v) - g].mean()

def close(a, b, what):
    assert abs(a - b) <= 1e-9 * max(1.0, abs(b)), f"{what}: {a} != {b}"

def check(group, k, vals, what):
    n = len(vals)
    assert group["n_runs"][k] == n, f"{what} n_runs {group['n_runs'][k]} != {n}"
    mean, lo, hi = group["mean"][k], group["ci_low"][k], group["ci_high"][k]
    if n == 0:
        assert np.isnan(mean) and np.isnan(lo) and np.isnan(group["iqm"][k]), what
        return
    close(mean, vals.mean(), what + " mean")
    close(group["iqm"][k], iqm(vals), what + " iqm")
    if n == 1:
        assert np.isnan(group["std"][k]), what
        close(lo, vals[0], what + " ci"); close(hi, vals[0], what + " ci")
    else:
        close(group["std"][k], vals.std(ddof=1), what + " std")
        assert vals.min() - 1e-9 <= lo <= mean + 1e-9 and mean - 1e-9 <= hi <= vals.max() + 1e-9, what + " ci"

f = h5py.File(sys.argv[1], "r")
assert f.attrs["qshape_format"] == "qshape-results" and f.attrs["qshape_format_version"] == 1
summary = f["summary"]
w = int(summary.attrs["window"])
groups = {}
for i in range(len(f["runs"])):
    r = f["runs"][str(i)]
    groups.setdefault((r.attrs["cell"], r.attrs["method"]), []).append(r)
points = 0
for (cell, method), runs in groups.items():
    m = summary[cell][method]
    assert m.attrs["runs"] == len(runs)
    curves = [moving_average(r["curves/train/episode_return"][()], w) for r in runs]
    e = m["episodes"]
    assert len(e["x"]) == max(len(c) for c in curves)
    for k in range(len(e["x"])):
        assert e["x"][k] == k + 1
        check(e, k, np.array([c[k] for c in curves if k < len(c)]), f"{cell}/{method}/episodes[{k}]")
        points += 1
    s = m["steps"]
    for k, x in enumerate(s["x"][()].astype(np.int64)):
        vals = []
        for r, c in zip(runs, curves):
            j = np.searchsorted(r["curves/train/end_step"][()], x, side="right")  # episodes ended at or before x
            if j > 0:
                vals.append(c[j - 1])
        check(s, k, np.array(vals), f"{cell}/{method}/steps[{k}]")
        points += 1
    v = m["eval"]
    for k, x in enumerate(v["x"][()]):
        vals = [r["curves/eval/mean_return"][list(r["curves/eval/step"][()]).index(x)]
                for r in runs if x in r["curves/eval/step"][()]]
        check(v, k, np.array(vals), f"{cell}/{method}/eval[{k}]")
        points += 1
print("OK", points, "points")
)PY";
  const auto result = run_command(python + " " + shell_quote(script.string()) + " " +
                                  shell_quote(file("results.h5").string()));
  EXPECT_EQ(result.exit_code, 0) << result.output;
  EXPECT_NE(result.output.find("OK"), std::string::npos) << result.output;
}

TEST_F(ResultsFileTest, PlotScriptDrawsFigureTwo) {
  const std::string python = python_with_h5py();
  if (python.empty()) GTEST_SKIP() << "no Python with h5py";
  if (run_command(python + " -c 'import matplotlib'").exit_code != 0) GTEST_SKIP() << "no matplotlib";
  write_file("results.h5");
  const std::string tool = std::string(QSHAPE_TOOLS_DIR) + "/plot_results.py";
  for (const std::string& flags : {std::string(""), std::string("--x steps --band ci")}) {
    const auto png = file(flags.empty() ? "episodes.png" : "steps.png");
    const auto result = run_command(python + " " + shell_quote(tool) + " " + shell_quote(file("results.h5").string()) +
                                    " --out " + shell_quote(png.string()) + " " + flags);
    EXPECT_EQ(result.exit_code, 0) << result.output;
    ASSERT_TRUE(fs::exists(png)) << result.output;
    EXPECT_GT(fs::file_size(png), 1000u);
    std::ifstream in(png, std::ios::binary);
    char magic[4] = {};
    in.read(magic, 4);
    EXPECT_EQ(std::string(magic + 1, 3), "PNG");
  }
  // Not a results file: a clear refusal.
  {
    h5::AtomicFileWriter writer(file("other.h5"));
    h5::write_format(writer.root(), "qshape-run", 1);
    writer.commit();
  }
  const auto bad = run_command(python + " " + shell_quote(tool) + " " + shell_quote(file("other.h5").string()) +
                               " --out " + shell_quote(file("x.png").string()));
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find("not a qshape results file"), std::string::npos) << bad.output;
}

TEST(ResultsSummary, EmptyGroupsAndBadInput) {
  // No runs: every axis is empty.
  const MethodSummary none = summarise_method({}, SummaryOptions{});
  EXPECT_TRUE(none.episodes.x.empty() && none.steps.x.empty() && none.eval.x.empty());
  // One run with no episodes: the steps axis exists, with no values.
  TrainCurves empty;
  empty.steps = 1000;
  const MethodSummary s = summarise_method({&empty}, SummaryOptions{});
  EXPECT_TRUE(s.episodes.x.empty());
  ASSERT_EQ(s.steps.x.size(), 500u);  // ceil(1000 / 500) = 2 steps apart: 2, 4, ..., 1000
  EXPECT_EQ(s.step_interval, 2);
  EXPECT_EQ(s.steps.n_runs.back(), 0);
  SummaryOptions bad;
  bad.step_interval = -1;
  expect_error<std::invalid_argument>([&] { summarise_method({&empty}, bad); }, {"step_interval"});
}

TEST_F(ResultsFileTest, DuplicateGroupsAreRefused) {
  TrainCurves run = synthetic_run(0, 0);
  h5::AtomicFileWriter writer(file("dup.h5"));
  const std::vector<MethodCurves> groups{{"c", "scratch", {&run}}, {"c", "scratch", {&run}}};
  expect_error<std::invalid_argument>([&] { write_summary(writer.root(), groups, SummaryOptions{}); },
                                      {"cell 'c' method 'scratch' appears twice"});
  const std::vector<MethodCurves> slash{{"a/b", "scratch", {&run}}};
  expect_error<std::invalid_argument>([&] { write_summary(writer.root(), slash, SummaryOptions{}); },
                                      {"no '/'"});
}

}  // namespace
}  // namespace qshape
