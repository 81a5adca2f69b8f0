// The grid runner (include/qshape/experiment/experiment.hpp) and the `qshape experiment`
// command: a tiny grid (DQN zoo with a [16, 16] net on Acrobot, TD3 rltools
// on Pendulum, 2 seeds, all four methods) run in-process with one job and by
// the CLI with two must give the same results file (wall times aside); the
// file opens with h5py in the documented layout; the target runs of a seed
// start from the same networks; a bad grid fails before anything runs; and
// `qshape report` reads the file.
#include "qshape/experiment/experiment.hpp"
#include "qshape/experiment/experiment_checkpoint.hpp"
#include "qshape/experiment/report.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include "qshape/io/hdf5_io.hpp"
#include "qshape/experiment/results_file.hpp"
#include "test_support.hpp"

namespace qshape {
namespace {

namespace fs = std::filesystem;
using testing::expect_error;
using testing::python_with_h5py;
using testing::run_command;
using testing::shell_quote;

// About 1 s of training on one core: 20 runs.
const char* kGrid = R"([grid]
name = "tiny"
seeds = 2

[evaluation]
eval_freq = 1000
eval_episodes = 2

[z]
episodes = 2

[[cell]]
algo = "dqn"
source_task = "acrobot"
target_task = "acrobot-restricted"
preset = "zoo"
source_steps = 3000
target_steps = 2000
[cell.overrides]
net_arch = [16, 16]

[[cell]]
algo = "td3"
source_task = "pendulum"
target_task = "pendulum-restricted"
preset = "rltools"
source_steps = 1000
target_steps = 600
)";

// The CLI run in `dir` with `args`, behind `launcher` if given (an
// environment assignment, an mpiexec command line; ending in a space).
std::string cli(const fs::path& dir, const std::string& args, const std::string& launcher = "") {
  return "cd " + shell_quote(dir.string()) + " && " + launcher + shell_quote(QSHAPE_CLI_PATH) + " " + args;
}

// A directory for the suite; run_grid() runs the grid once per process:
// in-process with 1 job (jobs1.h5) and through the CLI with 2 jobs (jobs2.h5).
class ExperimentTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(fs::temp_directory_path() / ("qshape_test_experiment_" + std::to_string(::getpid())));
    fs::remove_all(*dir_);
    fs::create_directories(*dir_);
    std::ofstream(*dir_ / "tiny.toml") << kGrid;
  }
  // Runs the grid (once per process: ctest runs each test in its own).
  static void run_grid() {
    if (grid_ != nullptr) return;
    grid_ = new GridConfig(load_grid_config(*dir_ / "tiny.toml"));
    progress_ = new std::vector<ExperimentProgress>;
    // With checkpoints, which check_resume_in_process() resumes from.
    outcomes_ = new std::vector<RunOutcome>(run_experiment(*grid_, 1, [](const ExperimentProgress& p) {
      progress_->push_back(p);
    }, *dir_ / "ckpt"));
    write_experiment_results((*dir_ / "jobs1.h5").string(), *grid_, *outcomes_);
    cli_ = new testing::CommandResult(run_command(cli(*dir_, "experiment tiny.toml --out jobs2.h5 --jobs 2")));
  }
  // The checks of the one test that needs the grid's results.
  void check_every_run_completes();
  void check_target_methods_differ();
  void check_two_jobs_give_the_outcomes_of_one();
  void check_two_jobs_write_the_same_file();
  void check_documented_layout();
  void check_report();
  void check_flop_limit();
  void check_resume_in_process();
  void check_resume_after_kill();
  static void TearDownTestSuite() {
    std::error_code ignored;
    fs::remove_all(*dir_, ignored);
    delete dir_;
    delete grid_;
    delete progress_;
    delete outcomes_;
    delete cli_;
    dir_ = nullptr;
    grid_ = nullptr;
    progress_ = nullptr;
    outcomes_ = nullptr;
    cli_ = nullptr;
  }

  // Index of the run (cell, method, seed) in the grid's run list.
  static std::size_t run_index(std::size_t cell, const std::string& method, std::uint64_t seed) {
    for (std::size_t i = 0; i < grid_->runs.size(); ++i) {
      const RunSpec& r = grid_->runs[i];
      if (r.cell == cell && r.method == method && r.seed == seed) return i;
    }
    ADD_FAILURE() << "no run " << cell << " " << method << " " << seed;
    return 0;
  }

  static fs::path* dir_;
  static GridConfig* grid_;
  static std::vector<ExperimentProgress>* progress_;
  static std::vector<RunOutcome>* outcomes_;
  static testing::CommandResult* cli_;
};

fs::path* ExperimentTest::dir_ = nullptr;
GridConfig* ExperimentTest::grid_ = nullptr;
std::vector<ExperimentProgress>* ExperimentTest::progress_ = nullptr;
std::vector<RunOutcome>* ExperimentTest::outcomes_ = nullptr;
testing::CommandResult* ExperimentTest::cli_ = nullptr;

void ExperimentTest::check_every_run_completes() {
  ASSERT_EQ(grid_->runs.size(), 20u);  // 2 cells x 2 seeds x (1 source + 4 methods)
  ASSERT_EQ(outcomes_->size(), grid_->runs.size());
  for (std::size_t i = 0; i < outcomes_->size(); ++i) {
    const RunOutcome& o = (*outcomes_)[i];
    EXPECT_EQ(o.status, RunOutcome::Status::Complete) << grid_->runs[i].id << ": " << o.message;
    EXPECT_FALSE(o.curves.episodes.empty()) << grid_->runs[i].id;
    EXPECT_FALSE(o.curves.evals.empty()) << grid_->runs[i].id;
    EXPECT_EQ(o.model_hash.rfind("fnv1a64:", 0), 0u) << o.model_hash;
    EXPECT_EQ(o.z.has_value(), grid_->runs[i].role == RunRole::Source) << grid_->runs[i].id;
  }
  ASSERT_EQ(progress_->size(), grid_->runs.size());
  for (std::size_t k = 0; k < progress_->size(); ++k) {
    EXPECT_EQ((*progress_)[k].done, k + 1);
    EXPECT_EQ((*progress_)[k].total, grid_->runs.size());
    EXPECT_EQ((*progress_)[k].failed, 0u);
  }
  EXPECT_EQ(cli_->exit_code, 0) << cli_->output;
  EXPECT_NE(cli_->output.find("20 complete, 0 failed or skipped"), std::string::npos) << cli_->output;
}

void ExperimentTest::check_target_methods_differ() {
  for (std::size_t cell = 0; cell < grid_->cells.size(); ++cell)
    for (std::uint64_t seed : grid_->seeds) {
      const auto hash = [&](const std::string& m) { return (*outcomes_)[run_index(cell, m, seed)].model_hash; };
      EXPECT_NE(hash("scratch"), hash("shaping")) << grid_->cells[cell].name << " seed " << seed;
      EXPECT_NE(hash("scratch"), hash("direct")) << grid_->cells[cell].name << " seed " << seed;
      EXPECT_NE(hash("direct"), hash("direct+shaping")) << grid_->cells[cell].name << " seed " << seed;
    }
}

// With no gradient step at all, a target run ends with its initial networks:
// scratch and shaping of one seed share them (fresh, from the seed), direct
// and direct+shaping share the source's; seeds and sources differ.
TEST_F(ExperimentTest, TargetsOfASeedShareTheirInitialNetworks) {
  std::string text = kGrid;
  text += "[cell.target_overrides]\ngradient_steps = 0\n";  // the TD3 cell
  const auto dqn = text.find("net_arch = [16, 16]\n") + std::string("net_arch = [16, 16]\n").size();
  text.insert(dqn, "[cell.target_overrides]\ngradient_steps = 0\n");
  const GridConfig grid = parse_grid_config(text, "frozen.toml");
  const std::vector<RunOutcome> out = run_experiment(grid, 2);
  std::map<std::tuple<std::size_t, std::string, std::uint64_t>, std::string> hash;
  for (std::size_t i = 0; i < grid.runs.size(); ++i) {
    ASSERT_EQ(out[i].status, RunOutcome::Status::Complete) << grid.runs[i].id << ": " << out[i].message;
    hash[{grid.runs[i].cell, grid.runs[i].method, grid.runs[i].seed}] = out[i].model_hash;
    if (grid.runs[i].role == RunRole::Target) {
      EXPECT_EQ(out[i].curves.updates, 0) << grid.runs[i].id;
    }
  }
  for (std::size_t cell = 0; cell < grid.cells.size(); ++cell) {
    const std::string name = grid.cells[cell].name;
    for (std::uint64_t seed : grid.seeds) {
      const auto h = [&](const std::string& m) { return hash.at({cell, m, seed}); };
      EXPECT_EQ(h("scratch"), h("shaping")) << name << " seed " << seed;
      EXPECT_EQ(h("direct"), h("direct+shaping")) << name << " seed " << seed;
      EXPECT_NE(h("scratch"), h("direct")) << name << " seed " << seed;
    }
    EXPECT_NE(hash.at({cell, "scratch", 0}), hash.at({cell, "scratch", 1})) << name;
    EXPECT_NE(hash.at({cell, "direct", 0}), hash.at({cell, "direct", 1})) << name;  // one source per seed
  }
}

// The CLI's file (2 jobs) read back with qshape's reader equals the
// in-process outcomes (1 job), run by run.
void ExperimentTest::check_two_jobs_give_the_outcomes_of_one() {
  ASSERT_EQ(cli_->exit_code, 0) << cli_->output;
  const h5::File file = h5::File::open(*dir_ / "jobs2.h5");
  const h5::Group root = file.root();
  EXPECT_EQ(h5::check_format(root, kResultsFormat, 1, 1), 1);
  for (std::size_t i = 0; i < grid_->runs.size(); ++i) {
    const h5::Group run = root.open_group("runs/" + std::to_string(i));
    const RunOutcome& want = (*outcomes_)[i];
    const std::string id = grid_->runs[i].id;
    EXPECT_EQ(run.attr_string("run_id"), id);
    EXPECT_EQ(run.attr_string("status"), "complete") << id;
    EXPECT_EQ(run.attr_string("model_hash"), want.model_hash) << id;
    const TrainCurves got = read_run_curves(run);
    EXPECT_EQ(got.steps, want.curves.steps) << id;
    EXPECT_EQ(got.updates, want.curves.updates) << id;
    ASSERT_EQ(got.episodes.size(), want.curves.episodes.size()) << id;
    for (std::size_t e = 0; e < got.episodes.size(); ++e) {
      EXPECT_EQ(got.episodes[e].episode_return, want.curves.episodes[e].episode_return) << id << " episode " << e;
      EXPECT_EQ(got.episodes[e].length, want.curves.episodes[e].length) << id << " episode " << e;
      EXPECT_EQ(got.episodes[e].end_step, want.curves.episodes[e].end_step) << id << " episode " << e;
    }
    ASSERT_EQ(got.evals.size(), want.curves.evals.size()) << id;
    for (std::size_t v = 0; v < got.evals.size(); ++v) {
      EXPECT_EQ(got.evals[v].step, want.curves.evals[v].step) << id;
      EXPECT_EQ(got.evals[v].returns, want.curves.evals[v].returns) << id;
    }
  }
}

// Every dataset and attribute of two results files of the tiny grid,
// compared with h5py: equal except the wall times (the only
// non-deterministic values) and how the grid was run (jobs). Call only when
// python_with_h5py() is not empty.
testing::CommandResult compare_results_files(const fs::path& dir, const fs::path& a, const fs::path& b) {
  const fs::path script = dir / "compare.py";
  std::ofstream(script) << R"PY(
import sys
import h5py, numpy as np

def items(f):
    out = {}
    def visit(name, obj):
        out[name] = obj
    f.visititems(visit)
    return out

a, b = (h5py.File(p, "r") for p in sys.argv[1:3])
# The machine's GEMM samples (written by the CLI only) are timings too.
ia, ib = ({k: v for k, v in items(f).items() if not k.startswith("gemm_samples")} for f in (a, b))
assert sorted(ia) == sorted(ib), set(ia) ^ set(ib)
datasets = curves = summaries = attrs = 0
for name in [""] + sorted(ia):
    oa, ob = (a, b) if name == "" else (ia[name], ib[name])
    # Timings and how the grid was run (the machine's measurements only where the CLI made them).
    how = {"wall_time", "grid_wall_time", "jobs", "resumed_runs", "gemm_gflops", "grid_cpu_time", "host_steal_time", "cpus"}
    assert sorted(set(oa.attrs) - how) == sorted(set(ob.attrs) - how), name
    for k in oa.attrs:
        if k in how:
            continue
        va, vb = oa.attrs[k], ob.attrs[k]
        assert np.array_equal(va, vb), f"{name} attr {k}: {va!r} != {vb!r}"
        attrs += 1
    if isinstance(oa, h5py.Dataset):
        if name.endswith("wall_time"):
            continue
        va, vb = oa[()], ob[()]
        assert va.dtype == vb.dtype and va.shape == vb.shape, name
        assert np.array_equal(va, vb, equal_nan=va.dtype.kind == "f"), f"{name} differs"
        datasets += 1
        curves += "/curves/" in name
        summaries += name.startswith("summary/")
assert curves >= 20 * 6 and summaries > 0, (curves, summaries)
print("OK", datasets, "datasets", curves, "curves", summaries, "summary", attrs, "attributes")
)PY";
  return run_command(python_with_h5py() + " " + shell_quote(script.string()) + " " + shell_quote(a.string()) + " " +
                     shell_quote(b.string()));
}

void ExperimentTest::check_two_jobs_write_the_same_file() {
  if (python_with_h5py().empty()) {
    std::printf("(skipped: no Python with h5py)\n");
    return;
  }
  ASSERT_EQ(cli_->exit_code, 0) << cli_->output;
  const auto r = compare_results_files(*dir_, *dir_ / "jobs1.h5", *dir_ / "jobs2.h5");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("OK"), std::string::npos) << r.output;
}

// The documented groups and attributes (docs/results_layout.md), read with h5py.
void ExperimentTest::check_documented_layout() {
  const std::string python = python_with_h5py();
  if (python.empty()) {
    std::printf("(skipped: no Python with h5py)\n");
    return;
  }
  ASSERT_EQ(cli_->exit_code, 0) << cli_->output;
  const fs::path script = *dir_ / "layout.py";
  std::ofstream(script) << R"PY(
import sys, tomllib
import h5py, numpy as np

f = h5py.File(sys.argv[1], "r")
assert f.attrs["qshape_format"] == "qshape-results" and f.attrs["qshape_format_version"] == 1
assert f.attrs["grid_name"] == "tiny"
grid = tomllib.loads(f.attrs["grid_config"])
assert grid["grid"]["seeds"] == 2 and len(grid["cell"]) == 2
runs = f["runs"]
assert len(runs) == 20
types = {"run_id": str, "cell": str, "role": str, "algo": str, "method": str, "seed": np.int64, "task": str,
         "source_task": str, "source_run": np.int64, "status": str, "message": str, "wall_time": np.float64,
         "total_steps": np.int64, "updates": np.int64, "model_hash": str, "config": str}
cells = set()
for i in range(len(runs)):
    r = runs[str(i)]
    for k, t in types.items():
        assert isinstance(r.attrs[k], t), (i, k, type(r.attrs[k]))
    assert r.attrs["status"] == "complete" and r.attrs["message"] == ""
    role, method, cell = r.attrs["role"], r.attrs["method"], r.attrs["cell"]
    cells.add(cell)
    assert r.attrs["run_id"] == f"{cell}/{method}/seed{r.attrs['seed']}"
    assert (role == "source") == (method == "source") == (i < 4), i
    src = runs[str(r.attrs["source_run"])]
    assert src.attrs["role"] == "source" and src.attrs["cell"] == cell and src.attrs["seed"] == r.attrs["seed"]
    t = r["curves/train"]
    e = len(t["episode_return"])
    assert e > 0
    for k, dt in [("episode_return", "f8"), ("episode_length", "i8"), ("end_step", "i8"), ("wall_time", "f8")]:
        assert t[k].dtype == np.dtype(dt) and t[k].shape == (e,), (i, k)
    assert t["end_step"][-1] <= r.attrs["total_steps"]
    v = r["curves/eval"]
    n = len(v["step"])
    assert n > 0 and v["returns"].shape == (n, 2) and v["step"][-1] == r.attrs["total_steps"]
    assert np.allclose(v["mean_return"][()], v["returns"][()].mean(axis=1))
    if role == "source":
        s = f[f"sources/{cell}/seed{r.attrs['seed']}"]
        assert s.attrs["run"] == i and s.attrs["model_hash"] == r.attrs["model_hash"]
        assert len(s["model"]) >= 1 and s["z/embeddings"].shape[0] == len(s["z/values"]) > 0
assert len(cells) == 2
for cell in cells:
    g = f["summary"][cell]
    for k in ["algo", "source_task", "target_task", "preset", "source_steps", "target_steps"]:
        assert k in g.attrs, (cell, k)
    assert sorted(g) == sorted(["source", "scratch", "direct", "shaping", "direct+shaping"]), list(g)
    for m in g.values():
        assert m.attrs["runs"] == 2
        for axis in ["episodes", "steps", "eval"]:
            a = m[axis]
            p = len(a["x"])
            assert p > 0
            for k in ["x", "mean", "std", "ci_low", "ci_high", "iqm", "n_runs"]:
                assert a[k].shape == (p,), (cell, axis, k)
assert f["summary"].attrs["window"] == 7
print("OK layout")
)PY";
  const auto r = run_command(python + " " + shell_quote(script.string()) + " " +
                             shell_quote((*dir_ / "jobs2.h5").string()));
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("OK layout"), std::string::npos) << r.output;
}

TEST_F(ExperimentTest, ABadGridFailsBeforeRunningAndWritesNothing) {
  const fs::path dir = *dir_ / "bad";
  fs::create_directories(dir);
  std::string text = kGrid;
  const auto cell = text.find("preset = \"zoo\"");  // line 16 of the grid
  text.insert(cell, "budget = 5\n");                 // becomes line 16
  std::ofstream(dir / "bad.toml") << text;
  const auto r = run_command(cli(dir, "experiment bad.toml --out results.h5 --jobs 2"));
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("bad.toml:16:"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("unknown key 'budget'"), std::string::npos) << r.output;
  std::vector<std::string> left;
  for (const auto& e : fs::directory_iterator(dir)) left.push_back(e.path().filename().string());
  EXPECT_EQ(left, std::vector<std::string>{"bad.toml"});  // no results.h5, no temporary
  // A missing output directory is refused before the runs too.
  const auto missing = run_command(cli(*dir_, "experiment tiny.toml --out nowhere/results.h5"));
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(missing.output.find("--out 'nowhere/results.h5'"), std::string::npos) << missing.output;
  // So is a launch by a launcher whose ranks this MPI cannot see (each copy
  // would run the whole grid into the same file).
  const auto foreign = run_command(cli(dir, "experiment ../tiny.toml --out foreign.h5", "OMPI_COMM_WORLD_SIZE=2 "));
  EXPECT_EQ(foreign.exit_code, 1) << foreign.output;
  EXPECT_NE(foreign.output.find("launched as one of 2 processes (OMPI_COMM_WORLD_SIZE=2)"), std::string::npos)
      << foreign.output;
  EXPECT_FALSE(fs::exists(dir / "foreign.h5"));
  EXPECT_FALSE(fs::exists(dir / "foreign.h5.runs"));
}

void ExperimentTest::check_report() {
  ASSERT_EQ(cli_->exit_code, 0) << cli_->output;
  const auto r = run_command(cli(*dir_, "report jobs2.h5 --csv report"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const CellSpec& cell : grid_->cells) {
    EXPECT_NE(r.output.find("\n" + cell.name + "  ("), std::string::npos) << cell.name << "\n" << r.output;
    EXPECT_NE(r.output.find("source on " + cell.source_task), std::string::npos) << r.output;
  }
  for (const char* line : {"shaping vs scratch", "shaping vs direct", "direct+shaping vs scratch",
                                  "\n  scratch ", "\n  direct ", "\n  shaping ", "\n  direct+shaping "})
    EXPECT_NE(r.output.find(line), std::string::npos) << line << "\n" << r.output;
  std::ifstream runs(*dir_ / "report" / "run_stats.csv");
  std::size_t lines = 0;
  for (std::string line; std::getline(runs, line);) ++lines;
  EXPECT_EQ(lines, 1 + grid_->runs.size());
}

// The FLOPs of the grid's updates, counted by hand (nn_bench.hpp's rule,
// F = sum of 2 in out B over layers, F1 the first layer's):
//   dqn zoo, batch 128, source {6, 16, 16, 3}: F = 256 (96 + 256 + 48) = 102400,
//     F1 = 256 * 96 = 24576, one update = 3F + F - F1 = 385024;
//   target {6, 16, 16, 2}: F = 256 (96 + 256 + 32) = 98304, 4F - F1 = 368640;
//   td3 rltools, batch 100, actor {3, 64, 64, 1}: Fa = 200 * 4352 = 870400,
//     Fa1 = 38400; critic {4, 64, 64, 1}: Fc = 200 * 4416 = 883200, Fc1 = 51200;
//     every step Fa + 2 Fc + 2 (3 Fc - Fc1) = 7833600, actor step
//     3 Fa - Fa1 + 2 Fc = 4339200 every 2nd step: 7833600 + 2169600 = 10003200
//     (sources and targets alike: the action is one torque either way).
void ExperimentTest::check_flop_limit() {
  const ComputeReport c = compute_flop_limit((*dir_ / "jobs2.h5").string(), 100.0);
  double expected = 0;
  std::int64_t updates = 0;
  for (std::size_t i = 0; i < grid_->runs.size(); ++i) {
    const RunSpec& run = grid_->runs[i];
    const double per_update = grid_->cells[run.cell].algo == Algo::Td3 ? 10003200.0
                              : run.role == RunRole::Source       ? 385024.0
                                                                  : 368640.0;
    expected += per_update * static_cast<double>((*outcomes_)[i].curves.updates);
    updates += (*outcomes_)[i].curves.updates;
  }
  EXPECT_EQ(c.updates, updates);
  EXPECT_DOUBLE_EQ(c.update_flops, expected);
  EXPECT_EQ(c.jobs, 2);
  EXPECT_GT(c.wall_time, 0.0);
  // The CLI measured the GEMM rate as the grid ran; the limit uses it: the
  // time average of the samples it stored, one per job at the start and at
  // the end at least (this grid is shorter than the 30 s between samples).
  const auto root = h5::File::open(*dir_ / "jobs2.h5").root();
  const double measured = root.attr_double("gemm_gflops");
  EXPECT_GT(measured, 0.0);
  EXPECT_TRUE(c.gemm_from_grid);
  EXPECT_EQ(c.gemm_gflops, measured);
  const auto time = root.read_1d<double>("gemm_samples/time");
  const auto worker = root.read_1d<std::int64_t>("gemm_samples/worker");
  const auto gflops = root.read_1d<double>("gemm_samples/gflops");
  ASSERT_GE(time.size(), 4u);
  ASSERT_EQ(worker.size(), time.size());
  ASSERT_EQ(gflops.size(), time.size());
  std::vector<GemmSample> samples;
  for (std::size_t i = 0; i < time.size(); ++i) {
    EXPECT_TRUE(worker[i] == 0 || worker[i] == 1) << i;
    EXPECT_GE(time[i], 0.0) << i;
    samples.push_back({time[i], worker[i], gflops[i]});
  }
  EXPECT_DOUBLE_EQ(measured, time_averaged_gflops(samples));
  EXPECT_EQ(c.gemm_samples, static_cast<std::int64_t>(time.size()));
  EXPECT_EQ(c.gemm_gflops_min, *std::min_element(gflops.begin(), gflops.end()));
  EXPECT_EQ(c.gemm_gflops_max, *std::max_element(gflops.begin(), gflops.end()));
  EXPECT_EQ(c.gemm_gflops_now, 100.0);
  EXPECT_DOUBLE_EQ(c.limit_seconds(), expected / (measured * 1e9 * 2));
  // What the machine gave the grid: CPU time no more than its CPUs had in
  // the grid's wall time, and steal time where Linux reports it.
  EXPECT_GT(c.cpu_time, 0.0);
  EXPECT_EQ(c.cpus, static_cast<std::int64_t>(std::thread::hardware_concurrency()));
  EXPECT_LE(c.cpu_time, c.wall_time * static_cast<double>(c.cpus) + 0.01);
  if (fs::exists("/proc/stat")) {
    EXPECT_GE(c.steal_time, 0.0);
    EXPECT_LE(c.steal_time, c.wall_time * static_cast<double>(c.cpus) + 0.01);
  }
  // The runs' wall times, summed: what the workers spent in runs, which
  // they cannot exceed.
  double run_time = 0;
  const auto runs = root.open_group("runs");
  for (std::size_t i = 0; i < grid_->runs.size(); ++i)
    run_time += runs.open_group(std::to_string(i)).attr_double("wall_time");
  EXPECT_DOUBLE_EQ(c.run_time, run_time);
  EXPECT_GT(c.run_time, 0.0);
  EXPECT_LE(c.run_time, c.wall_time * static_cast<double>(c.jobs) + 0.01);
  std::ostringstream printed;
  print_compute_report(printed, c);
  EXPECT_NE(printed.str().find("workers busy with runs "), std::string::npos) << printed.str();
  EXPECT_NE(printed.str().find("CPU time: "), std::string::npos) << printed.str();
  EXPECT_NE(printed.str().find(" per job = "), std::string::npos) << printed.str();
  EXPECT_NE(printed.str().find(std::to_string(c.gemm_samples) + " samples"), std::string::npos) << printed.str();
  // A file without a measured rate (written in-process) uses the rate given,
  // and has no CPU or steal times to show.
  const ComputeReport given = compute_flop_limit((*dir_ / "jobs1.h5").string(), 100.0);
  EXPECT_FALSE(given.gemm_from_grid);
  EXPECT_DOUBLE_EQ(given.limit_seconds(), expected / (100.0e9 * 1));
  EXPECT_LT(given.cpu_time, 0.0);
  EXPECT_LT(given.steal_time, 0.0);
  printed.str("");
  print_compute_report(printed, given);
  EXPECT_EQ(printed.str().find("CPU time"), std::string::npos) << printed.str();
}

// Outcomes equal run by run: status, curves, model hashes, and for sources
// the networks' parameters and Z.
void expect_same_outcomes(const GridConfig& grid, const std::vector<RunOutcome>& got,
                          const std::vector<RunOutcome>& want) {
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < got.size(); ++i) {
    const std::string id = grid.runs[i].id;
    const RunOutcome& g = got[i];
    const RunOutcome& w = want[i];
    EXPECT_EQ(g.status, w.status) << id;
    EXPECT_EQ(g.model_hash, w.model_hash) << id;
    EXPECT_EQ(g.config_toml, w.config_toml) << id;
    EXPECT_EQ(g.curves.steps, w.curves.steps) << id;
    EXPECT_EQ(g.curves.updates, w.curves.updates) << id;
    ASSERT_EQ(g.curves.episodes.size(), w.curves.episodes.size()) << id;
    for (std::size_t e = 0; e < g.curves.episodes.size(); ++e)
      EXPECT_EQ(g.curves.episodes[e].episode_return, w.curves.episodes[e].episode_return) << id << " episode " << e;
    ASSERT_EQ(g.curves.evals.size(), w.curves.evals.size()) << id;
    for (std::size_t v = 0; v < g.curves.evals.size(); ++v)
      EXPECT_EQ(g.curves.evals[v].returns, w.curves.evals[v].returns) << id;
    ASSERT_EQ(g.networks.size(), w.networks.size()) << id;
    for (std::size_t n = 0; n < g.networks.size(); ++n) {
      EXPECT_EQ(g.networks[n].first, w.networks[n].first) << id;
      EXPECT_EQ(g.networks[n].second.parameters(), w.networks[n].second.parameters()) << id;
    }
    ASSERT_EQ(g.z.has_value(), w.z.has_value()) << id;
    if (g.z) {
      EXPECT_EQ(g.z->embeddings, w.z->embeddings) << id;
      EXPECT_EQ(g.z->values, w.z->values) << id;
      EXPECT_EQ(g.z->model_hash, w.z->model_hash) << id;
      ASSERT_TRUE(g.z_rollout && w.z_rollout) << id;
      EXPECT_EQ(g.z_rollout->pair_episode, w.z_rollout->pair_episode) << id;
      EXPECT_EQ(g.z_rollout->mean_return(), w.z_rollout->mean_return()) << id;
    }
  }
}

// A grid stopped part-way resumes from its checkpoints: the grid ran with
// a checkpoint directory (run_grid), some of its files are removed as if the grid had
// stopped before those runs (one source, whose targets then need its
// reloaded networks and Z, and every target of another cell's seed), a
// half-written temporary is left behind; run again, exactly the kept runs are
// loaded, the rest run, and the outcomes and the results file equal the
// uninterrupted grid's. A checkpoint of an edited grid file is refused.
void ExperimentTest::check_resume_in_process() {
  const fs::path ckpt = *dir_ / "ckpt";
  for (std::size_t i = 0; i < grid_->runs.size(); ++i) {
    EXPECT_FALSE((*outcomes_)[i].resumed);
    EXPECT_TRUE(fs::exists(ckpt / ("run_" + std::to_string(i) + ".h5"))) << i;
    EXPECT_EQ(fs::exists(ckpt / ("run_" + std::to_string(i) + ".z.h5")), grid_->runs[i].role == RunRole::Source) << i;
  }
  std::vector<bool> keep(grid_->runs.size(), true);
  const std::size_t lost_source = run_index(0, "source", 1);
  keep[lost_source] = false;
  for (const char* m : {"scratch", "direct", "shaping", "direct+shaping"}) keep[run_index(1, m, 0)] = false;
  for (std::size_t i = 0; i < keep.size(); ++i)
    if (!keep[i]) fs::remove(ckpt / ("run_" + std::to_string(i) + ".h5"));
  std::ofstream(ckpt / ("run_" + std::to_string(lost_source) + ".h5.tmp.12345")) << "half a file";

  std::vector<std::string> reported;
  std::mutex between_lock;
  std::vector<std::size_t> between_runs;  // the worker, each time one is about to take a run
  const auto resumed = run_experiment(*grid_, 2, [&](const ExperimentProgress& p) {
    reported.push_back(p.last->id + (p.last_outcome->resumed ? " resumed" : " ran"));
  }, ckpt, {}, [&](std::size_t worker) {
    std::lock_guard guard(between_lock);
    between_runs.push_back(worker);
  });
  expect_same_outcomes(*grid_, resumed, *outcomes_);
  std::size_t kept = 0;
  for (std::size_t i = 0; i < keep.size(); ++i) {
    EXPECT_EQ(resumed[i].resumed, keep[i]) << grid_->runs[i].id;
    kept += keep[i];
  }
  // Once before each run that ran, none for the loaded ones; workers 0 and 1.
  EXPECT_EQ(between_runs.size(), keep.size() - kept);
  for (std::size_t worker : between_runs) EXPECT_LT(worker, 2u);
  ASSERT_EQ(reported.size(), grid_->runs.size());
  for (std::size_t k = 0; k < reported.size(); ++k)  // loaded runs are reported first
    EXPECT_EQ(reported[k].ends_with(" resumed"), k < kept) << reported[k];
  write_experiment_results((*dir_ / "resumed.h5").string(), *grid_, resumed);
  if (!python_with_h5py().empty()) {
    const auto r = compare_results_files(*dir_, *dir_ / "jobs1.h5", *dir_ / "resumed.h5");
    EXPECT_EQ(r.exit_code, 0) << r.output;
  }
  const h5::File file = h5::File::open(*dir_ / "resumed.h5");
  EXPECT_EQ(file.root().attr_int("resumed_runs"), static_cast<std::int64_t>(kept));
  EXPECT_EQ(compute_flop_limit((*dir_ / "resumed.h5").string(), 100.0).resumed_runs, static_cast<std::int64_t>(kept));

  // Every run is saved now. A share (an MPI rank of a launch with another
  // rank count) loads only its own runs from them, runs nothing, and leaves
  // the others Pending: share 1 of 3 owns the 5 runs of source 1.
  std::vector<std::size_t> totals;
  const auto shared = run_experiment(*grid_, 1, [&](const ExperimentProgress& p) { totals.push_back(p.total); }, ckpt,
                                     RunShare{1, 3});
  EXPECT_EQ(totals, std::vector<std::size_t>(5, 5));
  for (std::size_t i = 0; i < grid_->runs.size(); ++i) {
    const bool owned = grid_->runs[i].source_run == 1;
    EXPECT_EQ(shared[i].status, owned ? RunOutcome::Status::Complete : RunOutcome::Status::Pending) << i;
    EXPECT_EQ(shared[i].resumed, owned) << i;
    if (owned) {
      EXPECT_EQ(shared[i].curves.evals.back().returns, (*outcomes_)[i].curves.evals.back().returns) << i;
    }
  }

  GridConfig edited = parse_grid_config(grid_->text + "# edited\n", "edited.toml");
  expect_error<std::runtime_error>([&] { run_experiment(edited, 1, {}, ckpt); }, {"ckpt/run_", "another grid", "grid_hash"});

  std::ofstream(ckpt / "notes.txt") << "a file of the user's";
  remove_run_checkpoints(ckpt);
  std::vector<std::string> left;
  for (const auto& e : fs::directory_iterator(ckpt)) left.push_back(e.path().filename().string());
  EXPECT_EQ(left, std::vector<std::string>{"notes.txt"});  // ours removed, the user's kept
  fs::remove(ckpt / "notes.txt");
  remove_run_checkpoints(ckpt);
  EXPECT_FALSE(fs::exists(ckpt));
}

// The CLI killed (SIGKILL) after its first checkpoint, then run again with
// the same arguments, writes the file an uninterrupted run writes, says how
// many runs came from checkpoints and removes them once every run is done.
// Built with MPI, the second run is spread over 3 MPI ranks (4 sources: rank
// 0 owns two), so this also checks that a grid over ranks, resumed with
// another rank count than it was stopped with, writes the same file.
void ExperimentTest::check_resume_after_kill() {
  const std::string args = "experiment tiny.toml --out killed.h5 --jobs 1";
  const std::string command = cli(*dir_, args);
  const fs::path ckpt = *dir_ / "killed.h5.runs";
  const auto r = run_command(command + " & pid=$!; "
                             "while [ ! -e " + shell_quote(ckpt.string()) + "/run_0.h5 ]; do "
                             "kill -0 $pid 2>/dev/null || break; sleep 0.01; done; "
                             "kill -9 $pid; wait $pid; echo exit=$?");
  ASSERT_NE(r.output.find("exit=137"), std::string::npos) << "killed before it finished: " << r.output;
  ASSERT_FALSE(fs::exists(*dir_ / "killed.h5"));
  ASSERT_TRUE(fs::exists(ckpt / "run_0.h5"));
  const bool mpi = !std::string(QSHAPE_MPIEXEC).empty();
  if (!mpi) std::printf("(built without MPI: resuming in one process)\n");
  const auto again = run_command(mpi ? cli(*dir_, args, shell_quote(QSHAPE_MPIEXEC) + " -n 3 ") : command);
  ASSERT_EQ(again.exit_code, 0) << again.output;
  if (mpi) {
    EXPECT_NE(again.output.find(" with 1 jobs x 3 ranks ("), std::string::npos) << again.output;
    const auto root = h5::File::open(*dir_ / "killed.h5").root();
    EXPECT_EQ(root.attr_int("jobs"), 3);  // every worker of every rank
    // Every rank's GEMM samples, gathered: its start and end ones at least.
    const auto workers = root.read_1d<std::int64_t>("gemm_samples/worker");
    EXPECT_EQ(std::set<std::int64_t>(workers.begin(), workers.end()), (std::set<std::int64_t>{0, 1, 2}));
  }
  std::size_t from = 0;
  const auto at = again.output.find(" from checkpoints)");
  ASSERT_NE(at, std::string::npos) << again.output;
  from = std::stoul(again.output.substr(again.output.rfind('(', at) + 1));
  EXPECT_GE(from, 1u) << again.output;
  EXPECT_LT(from, grid_->runs.size()) << again.output;
  EXPECT_FALSE(fs::exists(ckpt));
  if (!python_with_h5py().empty()) {
    const auto same = compare_results_files(*dir_, *dir_ / "jobs2.h5", *dir_ / "killed.h5");
    EXPECT_EQ(same.exit_code, 0) << same.output;
  }
}

// One test for everything that needs the grid's results, so that the grid
// runs once (ctest runs every test in a process of its own).
TEST_F(ExperimentTest, TinyGridEndToEnd) {
  run_grid();
  {
    SCOPED_TRACE("every run completes");
    check_every_run_completes();
  }
  {
    SCOPED_TRACE("target methods differ after training");
    check_target_methods_differ();
  }
  {
    SCOPED_TRACE("2 jobs give the outcomes of 1");
    check_two_jobs_give_the_outcomes_of_one();
  }
  {
    SCOPED_TRACE("2 jobs write the same file as 1 (h5py)");
    check_two_jobs_write_the_same_file();
  }
  {
    SCOPED_TRACE("documented layout (h5py)");
    check_documented_layout();
  }
  {
    SCOPED_TRACE("qshape report");
    check_report();
  }
  {
    SCOPED_TRACE("FLOP limit");
    check_flop_limit();
  }
  {
    SCOPED_TRACE("resume from checkpoints");
    check_resume_in_process();
  }
  {
    SCOPED_TRACE("resume after kill -9 (over MPI ranks)");
    check_resume_after_kill();
  }
}

// Shares of a grid over 3 processes: every run in exactly one, each target
// with its source, and every cell's sources spread over the shares.
TEST(RunShare, EveryRunHasOneOwnerWhichAlsoOwnsItsSource) {
  const GridConfig grid = parse_grid_config(kGrid, "tiny.toml");
  constexpr int kShares = 3;
  std::vector<std::size_t> owned(kShares, 0);
  for (const RunSpec& run : grid.runs) {
    int owners = 0;
    for (int k = 0; k < kShares; ++k) {
      const RunShare share{k, kShares};
      if (!share.owns(run)) continue;
      ++owners;
      ++owned[static_cast<std::size_t>(k)];
      EXPECT_TRUE(share.owns(grid.runs[run.source_run])) << run.id;
    }
    EXPECT_EQ(owners, 1) << run.id;
  }
  // 4 sources of 5 runs each (a source, 4 methods): 2, 1 and 1 of them.
  EXPECT_EQ(owned, (std::vector<std::size_t>{10, 5, 5}));
  // Sources cell by cell, seed by seed, dealt out in turn: share 0 gets the
  // first cell's seed 0 and the second cell's seed 1.
  const auto sources = grid.runs_of(RunRole::Source);
  ASSERT_EQ(sources.size(), 4u);
  EXPECT_TRUE((RunShare{0, kShares}.owns(*sources[0])));
  EXPECT_TRUE((RunShare{1, kShares}.owns(*sources[1])));
  EXPECT_TRUE((RunShare{2, kShares}.owns(*sources[2])));
  EXPECT_TRUE((RunShare{0, kShares}.owns(*sources[3])));
}

TEST(RunShare, AShareOutsideTheCountIsRefused) {
  const GridConfig grid = parse_grid_config(kGrid, "tiny.toml");
  expect_error<std::invalid_argument>([&] { run_experiment(grid, 1, {}, {}, RunShare{3, 3}); }, {"run share 3 of 3"});
  expect_error<std::invalid_argument>([&] { run_experiment(grid, 1, {}, {}, RunShare{0, 0}); }, {"run share 0 of 0"});
}

// direct:carry in a grid: the target starts from the source's Adam state, so
// it differs from direct; the state survives the source's checkpoint (a
// resumed grid reruns the carry target from the reloaded source and gets the
// same network), and the results file names the optimiser.
TEST(ExperimentCarry, TheSourcesOptimiserStateSurvivesItsCheckpoint) {
  const fs::path dir = fs::temp_directory_path() / ("qshape_test_carry_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const GridConfig grid = parse_grid_config(R"([grid]
name = "carry"
seeds = 1
[evaluation]
eval_freq = 0
eval_episodes = 1
[z]
episodes = 1
[[cell]]
algo = "dqn"
source_task = "acrobot"
target_task = "acrobot-expanded"
preset = "zoo"
source_steps = 1500
target_steps = 1000
methods = ["direct", "direct:carry"]
[cell.overrides]
net_arch = [16]
learning_starts = 200
)",
                                            "carry.toml");
  std::size_t direct = grid.runs.size(), carry = grid.runs.size();
  for (std::size_t i = 0; i < grid.runs.size(); ++i) {
    if (grid.runs[i].method == "direct") direct = i;
    if (grid.runs[i].method == "direct:carry") carry = i;
  }
  ASSERT_LT(direct, grid.runs.size());
  ASSERT_LT(carry, grid.runs.size());
  const auto first = run_experiment(grid, 1, {}, dir / "ckpt");
  for (const auto& outcome : first) ASSERT_EQ(outcome.status, RunOutcome::Status::Complete) << outcome.message;
  EXPECT_NE(first[carry].model_hash, first[direct].model_hash);

  fs::remove(dir / "ckpt" / ("run_" + std::to_string(carry) + ".h5"));
  const auto resumed = run_experiment(grid, 1, {}, dir / "ckpt");
  EXPECT_TRUE(resumed[grid.runs[carry].source_run].resumed);
  EXPECT_FALSE(resumed[carry].resumed);
  EXPECT_EQ(resumed[carry].model_hash, first[carry].model_hash);

  write_experiment_results((dir / "results.h5").string(), grid, first);
  const auto file = h5::File::open(dir / "results.h5");
  EXPECT_EQ(file.root().open_group("runs/" + std::to_string(carry)).attr_string("direct_optimizer"), "carry");
  EXPECT_EQ(file.root().open_group("runs/" + std::to_string(direct)).attr_string("direct_optimizer"), "fresh");
  fs::remove_all(dir);
}

}  // namespace
}  // namespace qshape
