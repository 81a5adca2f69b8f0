// Tests that no command loses work or destroys an input: write failures (a
// file-size limit, a full filesystem), outputs that are inputs or exist,
// locks, resuming after a stopped cleanup or a damaged checkpoint, stale
// temporaries, non-finite inputs, bounds and memory, MPI only under a
// launcher, a corpus of broken inputs (tools/make_corpus.py) fed to every
// reading command, and the inputs the fuzzers found (tests/fuzz/).
#include <gtest/gtest.h>
#include <sys/mount.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "qshape/core/toml_text.hpp"
#include "qshape/experiment/experiment.hpp"
#include "qshape/experiment/experiment_checkpoint.hpp"
#include "qshape/experiment/resources.hpp"
#include "qshape/io/hdf5_io.hpp"
#include "qshape/io/output_guard.hpp"
#include "qshape/io/replay_file.hpp"
#include "test_support.hpp"

namespace qshape {
namespace {

namespace fs = std::filesystem;
using testing::expect_error;
using testing::python_with_h5py;
using testing::shell_quote;

// 3 runs of a few hundred steps each: a source, its scratch and shaping targets.
const char* kGrid = R"([grid]
name = "small"
seeds = 1

[evaluation]
eval_freq = 500
eval_episodes = 2

[z]
episodes = 2

[[cell]]
algo = "dqn"
source_task = "acrobot"
target_task = "acrobot-restricted"
preset = "zoo"
source_steps = 1000
target_steps = 600
methods = ["scratch", "shaping"]
[cell.overrides]
net_arch = [16, 16]
learning_starts = 200
)";

const std::string kTrain = "train --steps 1200 --set learning_starts=300 --set eval_episodes=2 --set eval_freq=600 "
                           "--set net_arch=[16,16] --quiet";

// How a command ended, and what it printed on each stream.
struct Outcome {
  bool exited = false;  // false: killed by a signal
  int code = -1;        // exit code, or the signal
  std::string out, err;
  // Non-empty lines of stderr.
  std::vector<std::string> err_lines() const {
    std::vector<std::string> lines;
    std::istringstream in(err);
    for (std::string line; std::getline(in, line);)  // (CLI11 adds a hint to a usage error)
      if (!line.empty() && line != "Run with --help for more information.") lines.push_back(line);
    return lines;
  }
};

std::string slurp(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

class Robustness : public testing::TempDirTest {
 protected:
  void TearDown() override {
    for (const auto& point : mounts_) ::umount2(point.c_str(), MNT_DETACH);
    TempDirTest::TearDown();
  }

  // Runs `qshape args` in dir(), after the shell commands `before` (e.g. a
  // ulimit) and under `wrapper` (e.g. strace) if given.
  Outcome qshape(const std::string& args, const std::string& before = "", const std::string& wrapper = "") const {
    const fs::path out = dir() / ".stdout", err = dir() / ".stderr";
    const std::string command = "cd " + shell_quote(dir().string()) + " && " + before + " exec " + wrapper + " " +
                                shell_quote(QSHAPE_CLI_PATH) + " " + args + " >" + shell_quote(out.string()) +
                                " 2>" + shell_quote(err.string());
    const int status = std::system(command.c_str());
    Outcome o;
    o.exited = WIFEXITED(status);
    o.code = o.exited ? WEXITSTATUS(status) : WTERMSIG(status);
    o.out = slurp(out);
    o.err = slurp(err);
    fs::remove(out);
    fs::remove(err);
    return o;
  }

  // A clean failure: exit code 1 or 2, one line on stderr, no signal. After
  // work began (`started`), the command's start line may come first.
  static bool clean_failure(const Outcome& o, bool started = false) {
    auto lines = o.err_lines();
    // A usage error's one line may be followed by the "Try 'qshape X --help'." hint.
    if (lines.size() >= 2 && lines.back().starts_with("Try 'qshape")) lines.pop_back();
    const bool one_line = started ? !lines.empty() && lines.size() <= 2 && lines.back().starts_with("qshape: error: ")
                                  : lines.size() == 1;
    return o.exited && (o.code == 1 || o.code == 2) && one_line;
  }
  static void expect_clean_failure(const Outcome& o, const std::string& what, bool started = false) {
    EXPECT_TRUE(clean_failure(o, started)) << what << ": " << (o.exited ? "exit " : "signal ") << o.code << "\n"
                                           << o.err;
  }

  // Files in `directory` whose name holds ".tmp.".
  static std::vector<std::string> temporaries(const fs::path& directory) {
    std::vector<std::string> found;
    for (const auto& e : fs::recursive_directory_iterator(directory))
      if (e.path().filename().string().find(".tmp.") != std::string::npos) found.push_back(e.path().string());
    return found;
  }

  // Mounts a tmpfs of `kilobytes` at dir()/name (read-only if asked); false where the test cannot mount.
  bool mount_tmpfs(const std::string& name, int kilobytes, bool read_only = false) {
    const fs::path point = file(name);
    fs::create_directories(point);
    const std::string options = "size=" + std::to_string(kilobytes) + "k";
    if (::mount("tmpfs", point.c_str(), "tmpfs", read_only ? MS_RDONLY : 0, options.c_str()) != 0) return false;
    mounts_.push_back(point);
    return true;
  }

  void write_grid(const std::string& name, const std::string& text = kGrid) const {
    std::ofstream(file(name)) << text;
  }

  // A small DQN source run, its Z, and a finished results file of kGrid.
  void make_valid_files() {
    ASSERT_EQ(qshape(kTrain + " --seed 3 --out src.h5").code, 0);
    ASSERT_EQ(qshape("sample-z --model src.h5 --episodes 2 --out z.h5").code, 0);
    write_grid("grid.toml");
    const Outcome grid = qshape("experiment grid.toml --out results.h5 --quiet");
    ASSERT_EQ(grid.code, 0) << grid.err;
  }

 private:
  std::vector<fs::path> mounts_;
};

// ---- Write failures ---------------------------------------------------------------------

// Past a file-size limit every writer fails with one line naming the file
// and the cause (EFBIG: SIGXFSZ is ignored), exits 1 with no signal, leaves
// no temporary and keeps the previous file.
TEST_F(Robustness, AFileSizeLimitFailsEveryWriterCleanly) {
  make_valid_files();
  const std::string before_src = slurp(file("src.h5")), before_z = slurp(file("z.h5"));
  // (dash counts ulimit -f in 512-byte blocks: 8 blocks are 4 KB, less than any of these files)
  const std::string limit = "ulimit -f 8 &&";
  struct Case {
    std::string args, out;
  };
  const std::vector<Case> cases = {
      {kTrain + " --out new.h5", "new.h5"},
      {kTrain + " --save-replay --force --out src.h5", "src.h5"},
      {"sample-z --model src.h5 --episodes 2 --force --out z.h5", "z.h5"},
      {"potential --model src.h5 --z z.h5 --task acrobot-restricted --grid 5 --out phi.h5", "phi.h5"},
  };
  int clean = 0;
  for (const auto& c : cases) {
    const Outcome o = qshape(c.args, limit);
    expect_clean_failure(o, c.args, true);
    EXPECT_EQ(o.code, 1) << c.args;
    EXPECT_NE(o.err.find("cannot write '" + c.out + "'"), std::string::npos) << o.err;
    EXPECT_NE(o.err.find("File too large"), std::string::npos) << o.err;
    clean += clean_failure(o, true);
  }
  EXPECT_EQ(slurp(file("src.h5")), before_src);
  EXPECT_EQ(slurp(file("z.h5")), before_z);
  EXPECT_FALSE(fs::exists(file("new.h5")));
  EXPECT_FALSE(fs::exists(file("phi.h5")));
  EXPECT_EQ(temporaries(dir()), std::vector<std::string>{});
  // A grid: its checkpoints fail (each said so), then its results file (the error, last).
  const Outcome grid = qshape("experiment grid.toml --force --out results2.h5 --quiet", limit);
  EXPECT_TRUE(grid.exited) << grid.code;
  EXPECT_EQ(grid.code, 1) << grid.err;
  ASSERT_FALSE(grid.err_lines().empty());
  EXPECT_NE(grid.err.find("checkpoint not saved"), std::string::npos) << grid.err;
  EXPECT_NE(grid.err_lines().back().find("results2.h5"), std::string::npos) << grid.err;
  EXPECT_FALSE(fs::exists(file("results2.h5")));
  EXPECT_EQ(temporaries(dir()), std::vector<std::string>{});
  std::printf("write-failure cases under a file-size limit: %d of %zu clean, and the grid\n", clean, cases.size());
}

// In process: a commit past the file-size limit throws one message naming
// the file and the cause, removes its temporary, keeps the old file, and
// leaves no HDF5 object open (none to crash the library's cleanup at exit).
TEST_F(Robustness, AFailedCommitLeavesNothingOpen) {
  const fs::path path = file("data.h5");
  {
    h5::AtomicFileWriter writer(path);
    writer.root().set_attr_int("version", 1);
    writer.commit();
  }
  const std::string before = slurp(path);
  const auto previous = std::signal(SIGXFSZ, SIG_IGN);
  struct rlimit saved {};
  ASSERT_EQ(::getrlimit(RLIMIT_FSIZE, &saved), 0);
  struct rlimit small = saved;
  small.rlim_cur = 4096;
  ASSERT_EQ(::setrlimit(RLIMIT_FSIZE, &small), 0);
  {
    h5::AtomicFileWriter writer(path);
    const h5::Group group = writer.root().create_group("big");
    group.write<double>("values", std::vector<double>(10000, 1.0));
    expect_error<std::runtime_error>([&] { writer.commit(); }, {"cannot write '" + path.string() + "'", "File too large"});
  }
  ::setrlimit(RLIMIT_FSIZE, &saved);
  std::signal(SIGXFSZ, previous);
  EXPECT_EQ(H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL), 0);
  EXPECT_EQ(slurp(path), before);
  EXPECT_EQ(entries(), std::vector<std::string>{"data.h5"});
}

// A full filesystem (a 100 KB tmpfs, where the test may mount one): the same.
TEST_F(Robustness, AFullFilesystemFailsCleanly) {
  if (!mount_tmpfs("full", 100)) GTEST_SKIP() << "cannot mount a tmpfs here (needs root or CAP_SYS_ADMIN)";
  const Outcome o = qshape("train --preset zoo --steps 3000 --quiet --save-replay --out full/run.h5");
  expect_clean_failure(o, "train onto a full tmpfs", true);
  EXPECT_NE(o.err.find("full/run.h5"), std::string::npos) << o.err;
  EXPECT_NE(o.err.find("No space left on device"), std::string::npos) << o.err;
  EXPECT_TRUE(fs::is_empty(file("full")));
  // Checkpoints on a 48 KB tmpfs: the grid still writes every run, and says which saves failed.
  ASSERT_TRUE(mount_tmpfs("ckpt", 48));
  write_grid("grid.toml");
  const Outcome grid = qshape("experiment grid.toml --out results.h5 --checkpoints ckpt --quiet");
  EXPECT_TRUE(grid.exited);
  EXPECT_EQ(grid.code, 0) << grid.err;
  EXPECT_NE(grid.err.find("checkpoints could not be saved"), std::string::npos) << grid.err;
  EXPECT_TRUE(fs::exists(file("results.h5")));
}

// A checkpoint that cannot be saved is said at once, even under --quiet; the
// grid completes, its results file holds every run, and it exits 0.
TEST_F(Robustness, AFailedCheckpointSaveIsReportedEvenQuiet) {
  write_grid("grid.toml");
  fs::create_directories(file("ckpt/run_1.h5"));  // a directory where run 1's checkpoint goes
  const Outcome o = qshape("experiment grid.toml --out results.h5 --checkpoints ckpt --quiet");
  ASSERT_TRUE(o.exited);
  EXPECT_EQ(o.code, 0) << o.err;
  EXPECT_NE(o.err.find("run dqn:acrobot->acrobot-restricted/scratch/seed0: checkpoint not saved"), std::string::npos)
      << o.err;
  EXPECT_NE(o.err.find("1 of 3 checkpoints could not be saved"), std::string::npos) << o.err;
  EXPECT_TRUE(results_are_finished(file("results.h5"), load_grid_config(file("grid.toml"))));
}

// ---- Outputs --------------------------------------------------------------------------------

// An output that is an input (by device and inode: a hard link too) is
// refused before any work, even with --force, and the input is kept.
TEST_F(Robustness, AnOutputThatIsAnInputIsRefused) {
  make_valid_files();
  fs::create_hard_link(file("src.h5"), file("alias.h5"));
  const std::string src = slurp(file("src.h5")), z = slurp(file("z.h5")), grid = slurp(file("grid.toml"));
  for (const std::string& args :
       {std::string("sample-z --model src.h5 --out src.h5"), std::string("sample-z --model src.h5 --force --out alias.h5"),
        std::string("potential --model src.h5 --z z.h5 --task acrobot-restricted --out z.h5"),
        kTrain + " --method shaping --source src.h5 --z z.h5 --force --out z.h5",
        std::string("experiment grid.toml --out grid.toml"), std::string("experiment grid.toml --force --out grid.toml")}) {
    const Outcome o = qshape(args);
    expect_clean_failure(o, args);
    EXPECT_NE(o.err.find("is the input file"), std::string::npos) << args << ": " << o.err;
  }
  EXPECT_EQ(slurp(file("src.h5")), src);
  EXPECT_EQ(slurp(file("z.h5")), z);
  EXPECT_EQ(slurp(file("grid.toml")), grid);
}

// An existing output is kept unless --force.
TEST_F(Robustness, AnExistingOutputNeedsForce) {
  ASSERT_EQ(qshape(kTrain + " --out run.h5").code, 0);
  const std::string before = slurp(file("run.h5"));
  const Outcome again = qshape(kTrain + " --seed 1 --out run.h5");
  expect_clean_failure(again, "train onto an existing file");
  EXPECT_NE(again.err.find("'run.h5' exists; pass --force"), std::string::npos) << again.err;
  EXPECT_EQ(slurp(file("run.h5")), before);
  ASSERT_EQ(qshape(kTrain + " --seed 1 --force --out run.h5").code, 0);
  EXPECT_NE(slurp(file("run.h5")), before);
  // A results file of another grid is kept too.
  write_grid("grid.toml");
  const Outcome grid = qshape("experiment grid.toml --out run.h5 --quiet");
  expect_clean_failure(grid, "experiment onto a run file");
  EXPECT_NE(grid.err.find("holds no results of this grid; pass --force"), std::string::npos) << grid.err;
}

// A finished grid run again says so and exits 0 at once, the results file
// unchanged; checkpoints left by a grid stopped while removing them go too.
TEST_F(Robustness, AFinishedGridIsNotRunAgain) {
  write_grid("grid.toml");
  ASSERT_EQ(qshape("experiment grid.toml --out results.h5 --quiet").code, 0);
  const std::string before = slurp(file("results.h5"));
  fs::create_directories(file("results.h5.runs"));
  std::ofstream(file("results.h5.runs/run_2.h5")) << "left by a stopped cleanup";
  const Outcome again = qshape("experiment grid.toml --out results.h5 --quiet");
  EXPECT_EQ(again.code, 0) << again.err;
  EXPECT_NE(again.out.find("already holds the finished results of grid 'small' (3 runs); nothing to do"),
            std::string::npos) << again.out;
  EXPECT_EQ(slurp(file("results.h5")), before);
  EXPECT_FALSE(fs::exists(file("results.h5.runs")));
  EXPECT_EQ(entries(), (std::vector<std::string>{"grid.toml", "results.h5"}));  // no lock files left
}

// An output directory that takes no files fails before any work.
TEST_F(Robustness, AnUnwritableOutputDirectoryFailsBeforeWork) {
  if (!mount_tmpfs("ro", 16, true)) GTEST_SKIP() << "cannot mount a read-only tmpfs here";
  write_grid("grid.toml");
  for (const char* args : {"train --steps 100000000 --quiet --out ro/run.h5",
                                  "experiment grid.toml --out ro/results.h5"}) {
    const Outcome o = qshape(args);
    expect_clean_failure(o, args);
    EXPECT_NE(o.err.find("cannot create files in directory 'ro'"), std::string::npos) << o.err;
  }
}

// ---- Locks --------------------------------------------------------------------------------

// While a process holds a grid's output or checkpoint directory, another
// grid on it is refused at once, naming the holder's pid and host.
TEST_F(Robustness, ASecondGridOnTheSameOutputIsRefused) {
  write_grid("grid.toml");
  const std::string me = "pid " + std::to_string(::getpid()) + " on host ";
  {
    const OutputLock held(file("results.h5"));
    EXPECT_TRUE(fs::exists(file("results.h5.lock")));
    expect_error<std::runtime_error>([&] { OutputLock again(file("results.h5")); }, {"in use", me});
    const Outcome o = qshape("experiment grid.toml --out results.h5 --quiet");
    expect_clean_failure(o, "a second grid");
    EXPECT_NE(o.err.find("in use by another qshape process (" + me), std::string::npos) << o.err;
  }
  EXPECT_FALSE(fs::exists(file("results.h5.lock")));  // released, and removed
  {
    const OutputLock held(file("shared"));
    const Outcome o = qshape("experiment grid.toml --out other.h5 --checkpoints shared --quiet");
    expect_clean_failure(o, "a second grid on the same checkpoints");
    EXPECT_NE(o.err.find("'shared' is in use"), std::string::npos) << o.err;
  }
  // And two real processes: the one started second is refused while the
  // first runs; the first, stopped by SIGTERM, exits 143.
  std::string text = kGrid;
  write_grid("long.toml", text.replace(text.find("source_steps = 1000"), 19, "source_steps = 10000000"));
  const std::string cli = shell_quote(QSHAPE_CLI_PATH);
  const auto r = testing::run_command(
      "cd " + shell_quote(dir().string()) + " && { " + cli + " experiment long.toml --out two.h5 --quiet & pid=$!; " +
      "while [ ! -e two.h5.lock ] && kill -0 $pid 2>/dev/null; do sleep 0.01; done; " + cli +
      " experiment long.toml --out two.h5 --quiet; echo second=$?; kill -TERM $pid; wait $pid; echo first=$?; }");
  EXPECT_NE(r.output.find("is in use by another qshape process (pid"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("second=1"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("first=143"), std::string::npos) << r.output;
}

// ---- Resume ----------------------------------------------------------------------------------

// True if every run of `a` is complete and equals b's (model and evaluation returns).
bool same_results(const std::vector<RunOutcome>& a, const std::vector<RunOutcome>& b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (a[i].status != RunOutcome::Status::Complete || a[i].model_hash != b[i].model_hash) return false;
    if (a[i].curves.evals.size() != b[i].curves.evals.size()) return false;
    for (std::size_t k = 0; k < a[i].curves.evals.size(); ++k)
      if (a[i].curves.evals[k].returns != b[i].curves.evals[k].returns) return false;
  }
  return true;
}

// A cleanup stopped at any of its removals (a kill between two unlinks)
// leaves a directory that resumes to the uninterrupted grid's results; so
// does the old, unsafe order (a Z file before its run file), with a warning.
TEST_F(Robustness, ACleanupStoppedAtAnyRemovalResumes) {
  write_grid("grid.toml");
  const GridConfig grid = load_grid_config(file("grid.toml"));
  const auto reference = run_experiment(grid, 1, {}, file("ckpt"));
  const std::vector<fs::path> order = checkpoint_removal_order(file("ckpt"));
  ASSERT_EQ(order.size(), 4u);  // 3 run files and the source's Z file
  EXPECT_EQ(order[0].filename(), "run_0.h5");
  EXPECT_EQ(order[1].filename(), "run_0.z.h5");
  const std::vector<std::size_t> loaded = {3, 2, 2, 1, 0};  // runs still saved after k removals
  int identical = 0;
  for (std::size_t k = 0; k <= order.size(); ++k) {
    const fs::path copy = file("stopped_" + std::to_string(k));
    fs::copy(file("ckpt"), copy);
    for (std::size_t i = 0; i < k; ++i) fs::remove(copy / order[i].filename());
    const auto resumed = run_experiment(grid, 1, {}, copy);
    const bool same = same_results(resumed, reference);
    EXPECT_TRUE(same) << "stopped after " << k << " removals";
    std::size_t from_checkpoints = 0;
    for (const auto& r : resumed) from_checkpoints += r.resumed;
    EXPECT_EQ(from_checkpoints, loaded[k]) << k;
    identical += same;
  }
  // The order a directory listing gave before: run_0.z.h5 gone, run_0.h5 kept.
  fs::copy(file("ckpt"), file("unsafe"));
  fs::remove(file("unsafe/run_0.z.h5"));
  ::testing::internal::CaptureStderr();
  const auto resumed = run_experiment(grid, 1, {}, file("unsafe"));
  const std::string warned = ::testing::internal::GetCapturedStderr();
  EXPECT_TRUE(same_results(resumed, reference)) << "Z removed first";
  EXPECT_FALSE(resumed[0].resumed);
  EXPECT_NE(warned.find("damaged checkpoint of run " + grid.runs[0].id + ", run again"), std::string::npos) << warned;
  std::printf("kill-during-cleanup trials: %d of %zu resumed to identical results\n", identical, order.size() + 1);
}

// A damaged checkpoint (truncated, or noise) is run again with a warning;
// the rest resume and the results equal an uninterrupted grid's.
TEST_F(Robustness, ADamagedCheckpointIsRunAgain) {
  write_grid("grid.toml");
  const GridConfig grid = load_grid_config(file("grid.toml"));
  const auto reference = run_experiment(grid, 1, {}, file("ckpt"));
  fs::resize_file(file("ckpt/run_1.h5"), fs::file_size(file("ckpt/run_1.h5")) / 2);
  std::ofstream(file("ckpt/run_2.h5"), std::ios::trunc) << "noise";
  ::testing::internal::CaptureStderr();
  const auto resumed = run_experiment(grid, 1, {}, file("ckpt"));
  const std::string warned = ::testing::internal::GetCapturedStderr();
  EXPECT_TRUE(same_results(resumed, reference)) << "damaged";
  EXPECT_TRUE(resumed[0].resumed);
  EXPECT_FALSE(resumed[1].resumed);
  EXPECT_FALSE(resumed[2].resumed);
  EXPECT_NE(warned.find("damaged checkpoint of run " + grid.runs[1].id), std::string::npos) << warned;
  EXPECT_NE(warned.find("damaged checkpoint of run " + grid.runs[2].id), std::string::npos) << warned;
  // A whole checkpoint of another grid is still refused, not run over.
  const GridConfig edited = parse_grid_config(grid.text + "# edited\n", "edited.toml");
  expect_error<std::runtime_error>([&] { run_experiment(edited, 1, {}, file("ckpt")); }, {"another grid"});
}

// A pid that runs no process here.
long dead_pid() {
  for (long pid = 4'000'000;; --pid)
    if (::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH) return pid;
}

// Temporaries of writers that run no more are removed at start; a live
// writer's are kept.
TEST_F(Robustness, StaleTemporariesAreRemoved) {
  const std::string dead = std::to_string(dead_pid()), live = std::to_string(::getpid());
  std::ofstream(file("run.h5.tmp." + dead)) << "from a killed write";
  std::ofstream(file("run.h5.tmp." + live)) << "being written";
  ASSERT_EQ(qshape(kTrain + " --out run.h5").code, 0);
  EXPECT_EQ(entries(), (std::vector<std::string>{"run.h5", "run.h5.tmp." + live}));
  fs::remove(file("run.h5.tmp." + live));
  write_grid("grid.toml");
  fs::create_directories(file("results.h5.runs"));
  std::ofstream(file("results.h5.runs/run_1.h5.tmp." + dead)) << "from a killed checkpoint";
  std::ofstream(file("results.h5.tmp." + dead)) << "from a killed grid";
  ASSERT_EQ(qshape("experiment grid.toml --out results.h5 --quiet").code, 0);
  EXPECT_EQ(entries(), (std::vector<std::string>{"grid.toml", "results.h5", "run.h5"}));
}

// ---- Finite values and bounds --------------------------------------------------------------

// Non-finite settings are refused, as are grids asking for absurd counts or
// names with control characters.
TEST_F(Robustness, NonFiniteSettingsAndAbsurdCountsAreRefused) {
  for (const char* setting : {"shaping_scale=inf", "learning_rate=nan", "gamma=-inf"}) {
    const Outcome o = qshape(kTrain + " --set " + setting + " --out run.h5");
    expect_clean_failure(o, setting);
    EXPECT_NE(o.err.find("must be a finite number"), std::string::npos) << o.err;
  }
  // 1e999 overflows to an infinity; a settings file and a grid name the file and line.
  const Outcome huge = qshape(kTrain + " --set tau=1e999 --out run.h5");
  expect_clean_failure(huge, "tau=1e999");
  EXPECT_NE(huge.err.find("setting tau = \"1e999\" must be a finite number"), std::string::npos) << huge.err;
  std::ofstream(file("settings.toml")) << "batch_size = 32\naction_noise_std = nan\n";
  const Outcome config = qshape("train --task pendulum --algo td3 --config settings.toml --out run.h5");
  expect_clean_failure(config, "action_noise_std = nan");
  EXPECT_NE(config.err.find("settings.toml:2"), std::string::npos) << config.err;
  EXPECT_NE(config.err.find("must be a finite number"), std::string::npos) << config.err;
  std::string overridden = kGrid;
  write_grid("inf.toml", overridden + "gamma = inf\n");
  const Outcome grid_inf = qshape("experiment inf.toml --out results.h5");
  expect_clean_failure(grid_inf, "gamma = inf in a grid");
  const auto inf_line = std::count(overridden.begin(), overridden.end(), '\n') + 1;
  EXPECT_NE(grid_inf.err.find("inf.toml:" + std::to_string(inf_line)), std::string::npos) << grid_inf.err;
  EXPECT_NE(grid_inf.err.find("must be a finite number"), std::string::npos) << grid_inf.err;
  for (const char* threshold : {"--threshold acrobot=inf", "--threshold acrobot=nan", "--threshold-dqn inf"}) {
    const Outcome o = qshape(std::string("report results.h5 ") + threshold);
    expect_clean_failure(o, threshold);
    EXPECT_NE(o.err.find("finite number"), std::string::npos) << o.err;
  }
  // A name with a control character cannot break the error line.
  const Outcome name = qshape("train --task 'bad\nname' --out run.h5");
  expect_clean_failure(name, "a task name with a newline");
  EXPECT_NE(name.err.find("'bad\\nname'"), std::string::npos) << name.err;
  fs::remove(file("settings.toml"));
  fs::remove(file("inf.toml"));
  std::string text = kGrid;
  write_grid("huge_z.toml", text.replace(text.find("[z]\nepisodes = 2"), 16, "[z]\nepisodes = 100000"));
  const Outcome z = qshape("experiment huge_z.toml --out results.h5");
  expect_clean_failure(z, "z.episodes = 100000");
  EXPECT_NE(z.err.find("more than 10000"), std::string::npos) << z.err;
  text = kGrid;
  write_grid("nul.toml", text.replace(text.find("[[cell]]"), 8, "[[cell]]\nname = \"a\\u0000b\""));
  const Outcome nul = qshape("experiment nul.toml --out results.h5");
  expect_clean_failure(nul, "a NUL in a cell name");
  EXPECT_NE(nul.err.find("control characters"), std::string::npos) << nul.err;
  const Outcome episodes = qshape("sample-z --model nothing.h5 --episodes 100000 --out z.h5");
  expect_clean_failure(episodes, "sample-z --episodes 100000");
  EXPECT_EQ(entries(), (std::vector<std::string>{"huge_z.toml", "nul.toml"}));
}

// The memory check of a grid counts --jobs runs at once, before any run.
TEST_F(Robustness, AGridsMemoryIsCheckedForItsConcurrentRuns) {
  write_grid("grid.toml");
  const GridConfig grid = load_grid_config(file("grid.toml"));
  std::uint64_t largest = 0, all = 0;
  for (const auto& run : grid.runs) {
    largest = std::max(largest, estimate_run_bytes(grid, run));
    all += estimate_run_bytes(grid, run);
  }
  ASSERT_GT(largest, 0u);
  ASSERT_GT(all, largest);
  EXPECT_NO_THROW(check_grid_memory(grid, 1, MemoryRoom{largest, "MemAvailable"}));
  expect_error<std::runtime_error>([&] { check_grid_memory(grid, 3, MemoryRoom{all - 1, "MemAvailable"}); },
                                   {"--jobs 3", "lower --jobs"});
  // A target replay buffer of 2e9 transitions (about 130 GB): refused before the source trains.
  std::string text = kGrid;
  write_grid("huge.toml", text + "[cell.target_overrides]\nbuffer_size = 2000000000\n");
  const Outcome o = qshape("experiment huge.toml --out results.h5 --quiet");
  expect_clean_failure(o, "a grid too large for the machine", true);
  EXPECT_NE(o.err.find("lower --jobs or buffer_size"), std::string::npos) << o.err;
  EXPECT_FALSE(fs::exists(file("results.h5.runs/run_0.h5")));
}

// Each command that allocates much estimates its peak before any work and
// refuses, naming the limit and what to lower, when the process's limits
// (ulimit -v, ulimit -d) leave too little; under the same limits a small run works.
TEST_F(Robustness, ACommandTooLargeForItsLimitsIsRefusedBeforeWork) {
#if defined(__SANITIZE_ADDRESS__)
  GTEST_SKIP() << "AddressSanitizer's shadow memory does not start under ulimit -v or -d";
#endif
  ASSERT_EQ(qshape(kTrain + " --seed 3 --out src.h5").code, 0);
  ASSERT_EQ(qshape("sample-z --model src.h5 --episodes 2 --out z.h5").code, 0);
  struct Case {
    std::string limit, args, named, hint;
  };
  // ulimit counts kilobytes: 4 GB of address space, 400 MB of data.
  const std::string as = "ulimit -v 4000000 &&", data = "ulimit -d 400000 &&", as_1gb = "ulimit -v 1000000 &&";
  const std::vector<Case> cases = {
      {as, kTrain + " --set buffer_size=200000000 --out o.h5", "RLIMIT_AS (ulimit -v)", "lower buffer_size"},
      {data, kTrain + " --method shaping --source src.h5 --z z.h5 --set buffer_size=20000000 --out o.h5",
       "RLIMIT_DATA (ulimit -d)", "lower buffer_size"},
      {data, "eval src.h5 --episodes 1000000", "RLIMIT_DATA (ulimit -d)", "lower --episodes"},
      {as_1gb, "sample-z --model src.h5 --episodes 10000 --out o.h5", "RLIMIT_AS (ulimit -v)", "lower --episodes"},
      {as, "potential --model src.h5 --z z.h5 --task acrobot-restricted --grid 20000 --out o.h5",
       "RLIMIT_AS (ulimit -v)", "lower --grid"},
  };
  for (const auto& c : cases) {
    const Outcome o = qshape(c.args, c.limit);
    expect_clean_failure(o, c.args);
    EXPECT_NE(o.err.find("are left (" + c.named + "): " + c.hint), std::string::npos) << c.args << ": " << o.err;
    EXPECT_FALSE(fs::exists(file("o.h5")));
  }
  const std::vector<std::pair<std::string, std::string>> small = {
      {as, kTrain + " --out o.h5"}, {data, "eval src.h5 --episodes 100"},
      {as_1gb, "sample-z --model src.h5 --episodes 2 --out o.h5"}};
  for (const auto& [limit, args] : small) {
    const Outcome o = qshape(args, limit);
    EXPECT_EQ(o.code, 0) << args << ": " << o.err;
    fs::remove(file("o.h5"));
  }
}

// The memory left is the least of MemAvailable, the limits' room and a cap the process set.
TEST(Memory, TheRoomIsTheTightestLimit) {
  const auto room = memory_room();
  ASSERT_TRUE(room);  // /proc/meminfo is readable here
  EXPECT_GT(room->bytes, 0u);
  cap_memory_room(room->bytes / 2);
  const auto capped = memory_room();
  ASSERT_TRUE(capped);
  EXPECT_LE(capped->bytes, room->bytes / 2);
  expect_error<std::runtime_error>([&] { check_claimed_bytes(room->bytes, "dataset /x"); },
                                   {"dataset /x needs about", "damaged"});
  EXPECT_NO_THROW(check_claimed_bytes(1 << 20, "dataset /y"));
  cap_memory_room(std::numeric_limits<std::uint64_t>::max());
}

// ---- MPI only under a launcher -------------------------------------------------------------

// A single-process grid initialises no MPI: it opens nothing in /dev/shm,
// and it and a train run die of SIGHUP like any program (the handler that
// the MPI transport's library installs as it loads is taken back).
TEST_F(Robustness, ASingleProcessGridNeedsNoMpi) {
  write_grid("grid.toml");
  if (std::system("strace -V >/dev/null 2>&1") == 0) {
    // LeakSanitizer cannot run under ptrace: a sanitizer build checks leaks everywhere but here.
    const Outcome o = qshape("experiment grid.toml --out results.h5 --quiet",
                             "export ASAN_OPTIONS=\"${ASAN_OPTIONS:+$ASAN_OPTIONS:}detect_leaks=0\";",
                             "strace -f -qq -e trace=openat -o trace.txt");
    EXPECT_EQ(o.code, 0) << o.err;
    const std::string trace = slurp(file("trace.txt"));
    EXPECT_FALSE(trace.empty());
    EXPECT_EQ(trace.find("/dev/shm"), std::string::npos) << "MPI initialised in a single-process run";
  } else {
    std::printf("(no strace: /dev/shm use not checked)\n");
  }
  // A grid long enough to be running when the signal comes, and a train run.
  std::string text = kGrid;
  write_grid("long.toml", text.replace(text.find("source_steps = 1000"), 19, "source_steps = 10000000"));
  const std::string cli = shell_quote(QSHAPE_CLI_PATH);
  for (const std::string& args : {std::string("experiment long.toml --out hup.h5 --quiet"),
                                  std::string("train --steps 100000000 --quiet --out hup.h5")}) {
    const auto r = testing::run_command("cd " + shell_quote(dir().string()) + " && { " + cli + " " + args +
                                        " & pid=$!; sleep 1; kill -HUP $pid; sleep 2; kill -9 $pid 2>/dev/null; "
                                        "wait $pid; echo exit=$?; }");
    EXPECT_NE(r.output.find("exit=129"), std::string::npos) << args << ": " << r.output;
  }
}

// ---- The corpus of broken inputs -------------------------------------------------------------

// Every broken input crafted by tools/make_corpus.py from small valid files,
// fed to every command that reads its kind, fails cleanly: exit 1 or 2, one
// line on stderr, no signal, and no output written.
TEST_F(Robustness, EveryBrokenInputFailsCleanly) {
  const std::string python = python_with_h5py().empty() ? "python3" : python_with_h5py();
  if (std::system((python + " -c '' >/dev/null 2>&1").c_str()) != 0) GTEST_SKIP() << "no python3";
  if (python_with_h5py().empty()) std::printf("(no h5py: byte-level corpus entries only)\n");
  make_valid_files();
  const auto listing = testing::run_command(
      python + " " + shell_quote(std::string(QSHAPE_TOOLS_DIR) + "/make_corpus.py") + " --run " +
      shell_quote(file("src.h5").string()) + " --z " + shell_quote(file("z.h5").string()) + " --results " +
      shell_quote(file("results.h5").string()) + " --grid " + shell_quote(file("grid.toml").string()) + " --out " +
      shell_quote(file("corpus").string()));
  ASSERT_EQ(listing.exit_code, 0) << listing.output;
  const std::map<std::string, std::vector<std::string>> readers = {
      {"run",
       {"eval @ --episodes 2", "sample-z --model @ --episodes 2 --out o.h5",
        kTrain + " --method direct --source @ --out o.h5",
        "potential --model @ --z z.h5 --task acrobot-restricted --grid 5 --out o.h5"}},
      {"z",
       {kTrain + " --method shaping --source src.h5 --z @ --out o.h5",
        "potential --model src.h5 --z @ --task acrobot-restricted --grid 5 --out o.h5"}},
      {"results", {"report @"}},
      {"grid", {"experiment @ --out o.h5 --quiet"}},
  };
  std::istringstream lines(listing.output);
  int tried = 0, clean = 0, entries_seen = 0;
  for (std::string kind, path; lines >> kind >> path;) {
    ++entries_seen;
    for (std::string command : readers.at(kind)) {
      command.replace(command.find('@'), 1, shell_quote(path));
      const Outcome o = qshape(command);
      ++tried;
      const bool ok = clean_failure(o) && !fs::exists(file("o.h5"));
      clean += ok;
      EXPECT_TRUE(ok) << command << ": " << (o.exited ? "exit " : "signal ") << o.code << "\n" << o.err;
      fs::remove(file("o.h5"));
    }
  }
  EXPECT_GE(entries_seen, 40);
  std::printf("corpus: %d entries, %d of %d command runs clean\n", entries_seen, clean, tried);
}

// A replay buffer read back with a NaN or an infinity is refused, naming the column.
TEST_F(Robustness, AReplayBufferWithNonFiniteValuesIsRefused) {
  ReplayBuffer buffer({.capacity = 4, .obs_dim = 2});
  const std::vector<float> obs{0.5f, 1.0f}, next{0.25f, 2.0f};
  buffer.add({.obs = obs, .next_obs = next, .discrete_action = 1, .reward = -1.0f});
  const std::vector<std::pair<std::string, float>> edits = {{"rewards", std::numeric_limits<float>::quiet_NaN()},
                                                            {"next_obs", std::numeric_limits<float>::infinity()}};
  for (const auto& [column, value] : edits) {
    const fs::path path = file(column + ".h5");
    {
      h5::AtomicFileWriter writer(path);
      write_replay_buffer(writer.root().create_group("replay"), buffer);
      writer.commit();
    }
    {
      // The column's first value replaced in place.
      const h5::FileHandle f(H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT));
      ASSERT_TRUE(f);
      const h5::ObjectHandle dataset(H5Dopen2(f.get(), ("replay/" + column).c_str(), H5P_DEFAULT));
      ASSERT_TRUE(dataset);
      std::vector<float> values(column == "rewards" ? 1 : 2);
      ASSERT_GE(H5Dread(dataset.get(), H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()), 0);
      values[0] = value;
      ASSERT_GE(H5Dwrite(dataset.get(), H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()), 0);
    }
    const h5::File f = h5::File::open(path);
    expect_error<std::runtime_error>([&] { read_replay_buffer(f.root().open_group("replay")); },
                                     {column + " holds non-finite values"});
  }
}

// ---- TOML that toml++ cannot parse safely, and the fuzzers' findings -------------------------

// Text on which toml++ 3.3 reaches undefined behaviour is found before it
// parses, with its line; valid TOML (every file of data/ among it) passes.
TEST(TomlText, HazardsAreFoundAndValidTextPasses) {
  struct Case {
    std::string text;
    std::uint32_t line;
    std::string message;
  };
  const std::vector<Case> hazards = {
      {"a = 1\nmethods = \xCF\xBE\n", 2, "a non-ASCII character outside a string or comment"},
      {"k\xC3\xA9 = 1\n", 1, "a non-ASCII character outside"},
      {"# header\n[:r+id]\n", 2, "a table header must start with a key"},
      {"[[ \n", 1, "a table header must start with a key"},
      {"m = [\"a\", }]\n", 1, "a '}' where an array expects a value"},
      {"m = [\n  # c\n  }]\n", 3, "a '}' where an array expects a value"},
      {"s = \"\"\"a \\\n  \xC3\xA9\"\"\"\n", 2, "after a backslash in a multi-line string"},
      {"s = \"\"\"\\\xC3\xA9\"\"\"", 1, "after a backslash in a multi-line string"},
  };
  for (const auto& c : hazards) {
    const auto hazard = find_toml_hazard(c.text);
    ASSERT_TRUE(hazard) << c.text;
    EXPECT_EQ(hazard->line, c.line) << c.text;
    EXPECT_NE(hazard->message.find(c.message), std::string::npos) << hazard->message;
  }
  const std::vector<std::string> valid = {
      "# caf\xC3\xA9\nname = \"caf\xC3\xA9\" # \xC3\xA9\n", "a = [\n  [1, 2],\n  [3],\n]\n[b]\n",
      "[\"caf\xC3\xA9\"]\nx = 'caf\xC3\xA9'\n",              "s = \"\"\"\xC3\xA9 \\\n  x\"\"\"\n",
      "s = '''\\\xC3\xA9'''\n",                               "s = \"\"\"a\"\"\"\"\"\n[t]\n", "t = { a = [1, {b = 2}], c = {} }\n",
      "\xEF\xBB\xBF[a]\n"};
  for (const auto& text : valid) {
    const auto hazard = find_toml_hazard(text);
    EXPECT_FALSE(hazard) << text << ": " << hazard->message;
  }
  int files = 0;
  for (const auto& entry : fs::recursive_directory_iterator(QSHAPE_DATA_DIR))
    if (entry.path().extension() == ".toml") {
      ++files;
      EXPECT_FALSE(find_toml_hazard(slurp(entry.path()))) << entry.path();
    }
  EXPECT_GE(files, 10);
}

// Every input the fuzzers found (tests/fuzz/findings/<kind>/) is refused
// cleanly by each command that reads its kind (a replay buffer, which no
// command reads alone, by its reader); the TOML ones before toml++ sees them.
TEST_F(Robustness, EveryFuzzFindingFailsCleanly) {
  make_valid_files();
  const std::map<std::string, std::vector<std::string>> readers = {
      {"grid", {"experiment @ --out o.h5 --quiet"}},
      {"task", {kTrain + " --tasks @ --out o.h5", "potential --model src.h5 --z z.h5 --task acrobot --tasks @ --out o.h5"}},
      {"settings", {kTrain + " --config @ --out o.h5"}},
      {"run_file", {"eval @ --episodes 2", "sample-z --model @ --episodes 2 --out o.h5",
                    kTrain + " --method direct --source @ --out o.h5"}},
      {"z_file", {"potential --model src.h5 --z @ --task acrobot-restricted --grid 5 --out o.h5"}},
      {"results_file", {"report @"}},
      {"golden_csv", {"verify-golden @", "verify-golden @ --precision float"}},
  };
  const fs::path findings = fs::path(QSHAPE_TOOLS_DIR).parent_path() / "tests/fuzz/findings";
  int inputs = 0, tried = 0, clean = 0;
  for (const auto& kind_dir : fs::directory_iterator(findings)) {
    if (!kind_dir.is_directory()) continue;
    const std::string kind = kind_dir.path().filename().string();
    for (const auto& entry : fs::directory_iterator(kind_dir.path())) {
      ++inputs;
      const fs::path input = file("finding");
      fs::copy_file(entry.path(), input, fs::copy_options::overwrite_existing);
      if (kind == "grid" || kind == "task" || kind == "settings") {
        EXPECT_TRUE(find_toml_hazard(slurp(input))) << entry.path() << " would reach toml++";
      }
      if (kind == "replay_file") {
        ++tried;
        try {
          read_replay_buffer(h5::File::open(input).root().open_group("replay"));
          ADD_FAILURE() << entry.path() << " was read";
        } catch (const std::exception&) {
          ++clean;
        }
        continue;
      }
      ASSERT_TRUE(readers.count(kind)) << "no reader for findings of kind " << kind;
      for (std::string command : readers.at(kind)) {
        command.replace(command.find('@'), 1, "finding");
        const Outcome o = qshape(command);
        ++tried;
        const bool ok = clean_failure(o) && !fs::exists(file("o.h5"));
        clean += ok;
        EXPECT_TRUE(ok) << entry.path() << ": " << command << ": " << (o.exited ? "exit " : "signal ") << o.code
                        << "\n" << o.err;
        fs::remove(file("o.h5"));
      }
    }
  }
  EXPECT_GE(inputs, 2);
  std::printf("fuzz findings: %d inputs, %d of %d reads clean\n", inputs, clean, tried);
}

}  // namespace
}  // namespace qshape
