// Tests of the `qshape` program's train and eval commands (src/cli/train.cpp),
// run as a user would, and of its run files read back with h5py
// (tools/check_run_file.py) and with qshape's own loader; of the conventions
// every command shares (docs/cli.md: errors, exit statuses, integers, --help,
// --quiet, --json, progress); and of the ETA arithmetic (progress.hpp).
#include <gtest/gtest.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <unistd.h>
#include <variant>
#include <vector>

#include "../src/cli/exit_codes.hpp"
#include "qshape/agents/actor_critic.hpp"
#include "qshape/agents/dqn.hpp"
#include "qshape/experiment/experiment_config.hpp"
#include "qshape/io/hdf5_io.hpp"
#include "qshape/experiment/progress.hpp"
#include "qshape/io/run_file.hpp"
#include "qshape/envs/task.hpp"
#include "test_support.hpp"

namespace qshape {
namespace {

namespace fs = std::filesystem;
using testing::CommandResult;
using testing::python_with_h5py;
using testing::run_command;
using testing::shell_quote;

// ---- A minimal JSON reader for check_run_file.py's output ---------------------------

struct Json {
  std::variant<std::nullptr_t, bool, double, std::string, std::vector<Json>, std::map<std::string, Json>> value;

  const Json& operator[](const std::string& key) const {
    const auto& object = std::get<std::map<std::string, Json>>(value);
    const auto found = object.find(key);
    if (found == object.end()) throw std::out_of_range("JSON has no key '" + key + "'");
    return found->second;
  }
  const Json& operator[](std::size_t i) const { return std::get<std::vector<Json>>(value).at(i); }
  double number() const { return std::get<double>(value); }
  std::int64_t integer() const { return static_cast<std::int64_t>(std::get<double>(value)); }
  const std::string& string() const { return std::get<std::string>(value); }
  std::size_t size() const { return std::get<std::vector<Json>>(value).size(); }
  bool is_null() const { return std::holds_alternative<std::nullptr_t>(value); }
  std::vector<std::int64_t> integers() const {
    std::vector<std::int64_t> out;
    for (std::size_t i = 0; i < size(); ++i) out.push_back((*this)[i].integer());
    return out;
  }
};

class JsonParser {
 public:
  explicit JsonParser(const std::string& text) : s_(text) {}
  Json parse() {
    Json j = value();
    skip();
    if (i_ != s_.size()) fail("trailing characters");
    return j;
  }

 private:
  [[noreturn]] void fail(const std::string& why) const {
    throw std::runtime_error("bad JSON at " + std::to_string(i_) + ": " + why);
  }
  void skip() {
    while (i_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[i_]))) ++i_;
  }
  bool eat(char c) {
    skip();
    if (i_ < s_.size() && s_[i_] == c) return ++i_, true;
    return false;
  }
  void expect(char c) {
    if (!eat(c)) fail(std::string("expected '") + c + "'");
  }
  std::string string() {
    expect('"');
    std::string out;
    while (i_ < s_.size() && s_[i_] != '"') {
      if (s_[i_] == '\\') {
        ++i_;
        if (i_ >= s_.size()) fail("bad escape");
        const char e = s_[i_];
        out += e == 'n' ? '\n' : e == 't' ? '\t' : e;  // \" \\ \/ as themselves; no \u in our output
      } else {
        out += s_[i_];
      }
      ++i_;
    }
    expect('"');
    return out;
  }
  Json value() {
    skip();
    if (i_ >= s_.size()) fail("unexpected end");
    const char c = s_[i_];
    if (c == '{') {
      ++i_;
      std::map<std::string, Json> object;
      if (eat('}')) return {object};
      do {
        skip();
        std::string key = string();
        expect(':');
        object[key] = value();
      } while (eat(','));
      expect('}');
      return {object};
    }
    if (c == '[') {
      ++i_;
      std::vector<Json> array;
      if (eat(']')) return {array};
      do array.push_back(value());
      while (eat(','));
      expect(']');
      return {array};
    }
    if (c == '"') return {string()};
    for (const auto& [word, j] : {std::pair<std::string, Json>{"true", {true}}, {"false", {false}}, {"null", {nullptr}}})
      if (s_.compare(i_, word.size(), word) == 0) return i_ += word.size(), j;
    // Python's json writes floats with repr (shortest round-trip), so strtod is exact.
    char* end = nullptr;
    const double number = std::strtod(s_.c_str() + i_, &end);
    if (end == s_.c_str() + i_) fail("expected a value");
    i_ = static_cast<std::size_t>(end - s_.c_str());
    return {number};
  }

  const std::string& s_;
  std::size_t i_ = 0;
};

// ---- Fixture ----------------------------------------------------------------------------

// Small budgets: the paper preset with 2000 steps trains 375 gradient steps.
const std::string kTrainSmallNoSeed =
    "--steps 2000 --set learning_starts=500 --set eval_episodes=3 --set eval_freq=1000";
const std::string kTrainSmall = kTrainSmallNoSeed + " --seed 7";

class CliTest : public testing::TempDirTest {
 protected:
  // Runs `qshape <args>` in the test's directory.
  CommandResult qshape(const std::string& args, const std::string& env = "") const {
    return run_command("cd " + shell_quote(dir().string()) + " && " + env + " " + shell_quote(QSHAPE_CLI_PATH) +
                       " " + args);
  }
  // Runs tools/check_run_file.py on `run` and parses its JSON.
  Json check_run_file(const fs::path& run, const std::string& extra = "") const {
    const std::string python = python_with_h5py();
    const CommandResult r = run_command(python + " " + shell_quote(std::string(QSHAPE_TOOLS_DIR) + "/check_run_file.py") +
                                        " " + shell_quote(run.string()) + " " + extra + " 2>/dev/null");
    if (r.exit_code != 0) throw std::runtime_error("check_run_file.py failed on " + run.string() + ":\n" + r.output);
    return JsonParser(r.output).parse();
  }
  // Runs python code with argv[1] = `path`; returns its exit code.
  int python(const std::string& code, const fs::path& path) const {
    const std::string command =
        python_with_h5py() + " -c " + shell_quote(code) + " " + shell_quote(path.string()) + " 2>&1";
    const CommandResult r = run_command(command);
    if (r.exit_code != 0) ADD_FAILURE() << "python failed: " << r.output;
    return r.exit_code;
  }
  // Names in the directory containing "tmp" (leftover temporaries of an atomic write).
  std::vector<std::string> temporaries() const {
    std::vector<std::string> found;
    for (const auto& name : entries())
      if (name.find(".tmp.") != std::string::npos) found.push_back(name);
    return found;
  }
  static bool has_python() { return !python_with_h5py().empty(); }
};

#define REQUIRE_H5PY() \
  if (!has_python()) GTEST_SKIP() << "no python3 with h5py and numpy (set QSHAPE_PYTHON)"

// ---- train, and reading its run file back ---------------------------------------------------

TEST_F(CliTest, TrainWritesARunFileThatH5pyAndQshapeReadAlike) {
  const CommandResult r = qshape("train " + kTrainSmall + " --save-replay --out run.h5");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("run.h5: 2000 steps"), std::string::npos) << r.output;
  EXPECT_EQ(entries(), std::vector<std::string>{"run.h5"});  // no temporaries left
  REQUIRE_H5PY();

  const std::vector<std::vector<float>> observations = {
      {1.0f, 0.0f, 1.0f, 0.0f, 0.0f, 0.0f},          // hanging still
      {0.6f, -0.8f, -0.28f, 0.96f, 3.5f, -7.25f},    // mid-swing
      {-0.99f, 0.14f, 0.5f, -0.866f, -12.5f, 28.0f}, // near the velocity limits
  };
  const fs::path path = file("run.h5");
  const LoadedModel model = load_run_model(path.string(), "q_network");
  std::string args;
  for (const auto& obs : observations) {
    args += " --obs=";
    for (std::size_t k = 0; k < obs.size(); ++k) {
      if (k) args += ',';
      args += std::to_string(obs[k]);  // 6 decimals: the script and stof below read the same text
    }
  }
  const Json first = check_run_file(path, args);

  // Identity and counters.
  const h5::File f = h5::File::open(path);
  const h5::Group root = f.root();
  EXPECT_EQ(first["format"].string(), "qshape-run");
  EXPECT_EQ(first["version"].integer(), kRunFormatVersion);
  EXPECT_EQ(first["task"].string(), model.info.task);
  EXPECT_EQ(first["algo"].string(), "dqn");
  EXPECT_EQ(first["method"].string(), model.info.method);
  EXPECT_EQ(first["seed"].integer(), 7);
  EXPECT_EQ(model.info.seed, 7u);
  EXPECT_EQ(first["total_steps"].integer(), 2000);
  EXPECT_EQ(first["updates"].integer(), root.attr_int("updates"));
  EXPECT_EQ(first["updates"].integer(), (2000 - 500) / 4);  // one gradient step per 4 steps after learning_starts
  EXPECT_EQ(first["config"]["learning_starts"].integer(), 500);
  EXPECT_EQ(first["config"]["total_timesteps"].integer(), 2000);

  // Learning curve: what qshape's HDF5 layer reads, summed the same way.
  const auto returns = root.read_1d<double>("curves/train/episode_return");
  const auto lengths = root.read_1d<std::int64_t>("curves/train/episode_length");
  double sum = 0;
  for (double x : returns) sum += x;
  std::int64_t total_length = 0;
  for (auto x : lengths) total_length += x;
  ASSERT_GT(returns.size(), 0u);
  EXPECT_EQ(first["num_episodes"].integer(), static_cast<std::int64_t>(returns.size()));
  EXPECT_EQ(first["sum_episode_return"].number(), sum);
  EXPECT_EQ(first["sum_episode_length"].integer(), total_length);

  // Evaluations: at 1000 and at the end, 3 episodes each.
  const auto eval = root.read_2d<double>("curves/eval/returns");
  const auto means = root.read_1d<double>("curves/eval/mean_return");
  EXPECT_EQ(first["eval_steps"].integers(), (std::vector<std::int64_t>{1000, 2000}));
  EXPECT_EQ(first["eval_episodes"].integer(), 3);
  ASSERT_EQ(eval.rows, 2u);
  ASSERT_EQ(eval.cols, 3u);
  EXPECT_EQ(first["final_eval_mean"].number(), means.back());
  EXPECT_EQ(first["final_eval_mean"].number(),
            return_stats(std::vector<double>(eval.values.begin() + 3, eval.values.end())).mean);
  // The train command's summary line prints that same mean.
  char expected_line[64];
  std::snprintf(expected_line, sizeof expected_line, "final greedy return %.2f", means.back());
  EXPECT_NE(r.output.find(expected_line), std::string::npos) << r.output;

  // Layer shapes, as the C++ loader builds the net.
  const Json& net = first["networks"]["q_network"];
  std::vector<std::int64_t> sizes(model.net.sizes().begin(), model.net.sizes().end());
  EXPECT_EQ(net["layer_sizes"].integers(), sizes);
  EXPECT_EQ(sizes, (std::vector<std::int64_t>{6, 64, 64, 3}));
  ASSERT_EQ(net["layer_shapes"].size(), 3u);
  for (int k = 0; k < 3; ++k)
    EXPECT_EQ(net["layer_shapes"][static_cast<std::size_t>(k)].integers(),
              (std::vector<std::int64_t>{model.net.weight(k).rows(), model.net.weight(k).cols()}));
  EXPECT_EQ(net["embedding_layer"].integer(), 1);

  // Replay buffer: every step stored, every finished episode a truncation or a termination.
  const Json& replay = first["replay"];
  EXPECT_EQ(replay["size"].integer(), 2000);
  EXPECT_EQ(replay["capacity"].integer(), 1'000'000);
  EXPECT_EQ(replay["truncated"].integer() + replay["terminated"].integer(), first["num_episodes"].integer());

  // The Q-network recomputed by numpy from the stored weights against
  // qshape's Mlp::infer. Tolerance: both evaluate the same float32 weights;
  // numpy in float64 (exact to ~1e-16), qshape in float32 with its own
  // summation order and FMAs, whose rounding error is bounded by about
  // n * 2^-24 * sum |w| |x| per layer (n <= 64 terms plus the bias, so
  // < 4e-6 of the magnitude q_scale = |W| ... |W| |x| + |b| that the script
  // also reports). 1e-5 of q_scale therefore bounds the float32 error with
  // margin, while any real mistake (a transposed weight, a missing bias or
  // ReLU) changes Q by a sizeable fraction of q_scale.
  const Json& j = first;
  ASSERT_EQ(j["q"].size(), observations.size());
  for (std::size_t o = 0; o < observations.size(); ++o) {
    Eigen::MatrixXf x(6, 1), q(3, 1);
    for (int k = 0; k < 6; ++k) x(k, 0) = std::stof(std::to_string(observations[o][static_cast<std::size_t>(k)]));
    MlpScratch<float> scratch;
    model.net.infer(x, q, scratch);
    ASSERT_EQ(j["q"][o].size(), 3u);
    for (std::size_t a = 0; a < 3; ++a) {
      const double numpy = j["q"][o][a].number(), scale = j["q_scale"][o][a].number();
      EXPECT_GT(scale, 0.0);
      EXPECT_LE(std::abs(q(static_cast<Eigen::Index>(a), 0) - numpy), 1e-5 * scale)
          << "observation " << o << ", action " << a << ": qshape " << q(static_cast<Eigen::Index>(a), 0)
          << ", numpy " << numpy << ", scale " << scale;
    }
  }
}

// A trained source stores its Adam state; --direct-optimizer carry (or the
// label option) starts the target from it and the run file says so.
TEST_F(CliTest, DirectCarryStartsFromTheSourcesStoredOptimiser) {
  ASSERT_EQ(qshape("train " + kTrainSmall + " --quiet --out src.h5").exit_code, 0);
  {
    const auto f = h5::File::open(file("src.h5"));
    EXPECT_EQ(f.root().open_group("optimizer/q_network").attr_int("step"), f.root().attr_int("updates"));
  }
  const std::string target = "train " + kTrainSmall + " --quiet --task acrobot-expanded --source src.h5 ";
  const CommandResult carry = qshape(target + "--method direct --direct-optimizer carry --out carry.h5");
  ASSERT_EQ(carry.exit_code, 0) << carry.output;
  ASSERT_EQ(qshape(target + "--method direct:carry --out label.h5").exit_code, 0);
  ASSERT_EQ(qshape(target + "--method direct --out fresh.h5").exit_code, 0);
  const auto carried = h5::File::open(file("carry.h5")), fresh = h5::File::open(file("fresh.h5"));
  EXPECT_EQ(carried.root().attr_string("method"), "direct:carry");
  EXPECT_EQ(carried.root().attr_string("direct_optimizer"), "carry");
  EXPECT_EQ(fresh.root().attr_string("direct_optimizer"), "fresh");
  const auto src = h5::File::open(file("src.h5"));
  EXPECT_EQ(carried.root().open_group("optimizer/q_network").attr_int("step"),
            src.root().attr_int("updates") + carried.root().attr_int("updates"));
  EXPECT_EQ(fresh.root().open_group("optimizer/q_network").attr_int("step"), fresh.root().attr_int("updates"));
  EXPECT_EQ(load_run_model(file("carry.h5").string(), "q_network").net.parameters(),
            load_run_model(file("label.h5").string(), "q_network").net.parameters());
  EXPECT_NE(load_run_model(file("carry.h5").string(), "q_network").net.parameters(),
            load_run_model(file("fresh.h5").string(), "q_network").net.parameters());
  const CommandResult scratch = qshape("train --steps 100 --quiet --direct-optimizer carry --out x.h5");
  EXPECT_EQ(scratch.exit_code, 2);
  EXPECT_NE(scratch.output.find("--direct-optimizer applies to direct and direct+shaping, not scratch"),
            std::string::npos)
      << scratch.output;
}

TEST_F(CliTest, CheckRunFileRejectsWhatBreaksTheLayout) {
  REQUIRE_H5PY();
  ASSERT_EQ(qshape("train " + kTrainSmall + " --out run.h5").exit_code, 0);
  const std::string script = std::string(QSHAPE_TOOLS_DIR) + "/check_run_file.py";
  const auto broken = [&](const std::string& name, const std::string& edit) {
    fs::copy_file(file("run.h5"), file(name));
    EXPECT_EQ(python("import sys, h5py, numpy as np\nf = h5py.File(sys.argv[1], \"r+\")\n" + edit, file(name)), 0);
    return run_command(python_with_h5py() + " " + shell_quote(script) + " " + shell_quote(file(name).string()));
  };
  const CommandResult transposed =
      broken("t.h5", "w = f[\"model/q_network/layer_0/weight\"][()]\ndel f[\"model/q_network/layer_0/weight\"]\n"
                     "f[\"model/q_network/layer_0/weight\"] = w.T.copy()\n");
  EXPECT_EQ(transposed.exit_code, 1);
  EXPECT_NE(transposed.output.find("layer_0/weight has shape (6, 64)"), std::string::npos) << transposed.output;
  const CommandResult mean = broken("m.h5", "f[\"curves/eval/mean_return\"][0] += 1e-9\n");
  EXPECT_EQ(mean.exit_code, 1);
  EXPECT_NE(mean.output.find("mean_return[0]"), std::string::npos) << mean.output;
  const CommandResult dtype = broken("d.h5", "del f[\"curves/train/end_step\"]\n"
                                             "f[\"curves/train/end_step\"] = np.zeros(0, np.int32)\n");
  EXPECT_EQ(dtype.exit_code, 1);
  EXPECT_NE(dtype.output.find("end_step has dtype int32"), std::string::npos) << dtype.output;
}

// ---- eval ------------------------------------------------------------------------------------

// "mean M std S min A max B" of returns, as eval prints them.
std::string stats_text(const std::vector<double>& returns) {
  const ReturnStats s = return_stats(returns);
  char text[128];
  std::snprintf(text, sizeof text, "mean %.2f std %.2f min %.2f max %.2f", s.mean, s.std, s.min, s.max);
  return text;
}

TEST_F(CliTest, EvalPrintsTheStatsOfGreedyEpisodesOfTheStoredNet) {
  // A hand-made policy that swings up: torque +1 when dtheta2 > 0, else -1,
  // i.e. Q = (relu(-dtheta2), 0, relu(dtheta2)). Its returns vary with the
  // initial state, so mean, std, min and max are all distinct numbers.
  Mlp<float> pump({6, 2, 3});
  pump.parameters().setZero();
  pump.weight(0)(0, 5) = 1;
  pump.weight(0)(1, 5) = -1;
  pump.weight(1)(2, 0) = 1;
  pump.weight(1)(0, 1) = 1;
  TrainCurves curves;
  curves.steps = 1;
  curves.evals.push_back({1, {-100.0}});
  RunInfo info;
  info.task = "acrobot";
  info.algo = Algo::Dqn;
  info.seed = 4;
  write_run_file(file("pump.h5").string(), info, curves, {{"q_network", &pump}}, nullptr);

  const CommandResult r = qshape("eval pump.h5 --episodes 5");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto at = r.output.find("5 greedy episodes: mean ");
  ASSERT_NE(at, std::string::npos) << r.output;
  double mean = 0, std = 0, min = 0, max = 0;
  ASSERT_EQ(std::sscanf(r.output.c_str() + at, "5 greedy episodes: mean %lf std %lf min %lf max %lf", &mean, &std,
                        &min, &max),
            4)
      << r.output;
  EXPECT_NE(r.output.find("pump.h5 (dqn on acrobot, seed 4)"), std::string::npos) << r.output;
  // The same evaluation through the library: 5 episodes, seed 1000003 (eval's default).
  const auto returns = evaluate_dqn(pump, task_by_name("acrobot"), 5, 1'000'003);
  EXPECT_NE(r.output.find(stats_text(returns)), std::string::npos) << r.output << "expected " << stats_text(returns);
  EXPECT_GT(std, 0.0);
  EXPECT_LT(min, mean);
  EXPECT_LT(mean, max);
  EXPECT_GT(min, -500.0) << "the swing-up policy should reach the goal";

  // One batch of episodes: more than a million is refused before any work.
  const CommandResult huge = qshape("eval pump.h5 --episodes 1000001");
  EXPECT_EQ(huge.exit_code, 2) << huge.output;
  EXPECT_NE(huge.output.find("1000000"), std::string::npos) << huge.output;

  // --seed picks another batch; the same seed gives the same line.
  EXPECT_EQ(qshape("eval pump.h5 --episodes 5").output, r.output);
  const CommandResult other = qshape("eval pump.h5 --episodes 7 --seed 12");
  ASSERT_EQ(other.exit_code, 0) << other.output;
  EXPECT_NE(other.output.find("7 greedy episodes: " + stats_text(evaluate_dqn(pump, task_by_name("acrobot"), 7, 12))),
            std::string::npos)
      << other.output;

  // And a model written by train.
  ASSERT_EQ(qshape("train " + kTrainSmall + " --out run.h5").exit_code, 0);
  const CommandResult trained = qshape("eval run.h5 --episodes 5");
  ASSERT_EQ(trained.exit_code, 0) << trained.output;
  const LoadedModel model = load_run_model(file("run.h5").string(), "q_network");
  EXPECT_NE(trained.output.find("run.h5 (dqn on acrobot, seed 7): 5 greedy episodes: " +
                                stats_text(evaluate_dqn(model.net, task_by_name("acrobot"), 5, 1'000'003))),
            std::string::npos)
      << trained.output;
}

// ---- Errors: non-zero exit, a message naming the problem, and no output left behind ----------

struct BadTrain {
  std::string name;
  std::string args;
  std::vector<std::string> message;
};

void PrintTo(const BadTrain& bad, std::ostream* os) { *os << "train " << bad.args; }

class CliBadTrain : public CliTest, public ::testing::WithParamInterface<BadTrain> {};

TEST_P(CliBadTrain, FailsClearlyAndWritesNothing) {
  const BadTrain& bad = GetParam();
  std::ofstream(file("bad.toml")) << "gamma = 0.9\nbuffer_size = 0\n";
  const CommandResult r = qshape("train --steps 200 --quiet --out run.h5 " + bad.args);
  EXPECT_NE(r.exit_code, 0) << r.output;
  for (const auto& part : bad.message) EXPECT_NE(r.output.find(part), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(file("run.h5")));
  EXPECT_EQ(temporaries(), std::vector<std::string>{});
}

INSTANTIATE_TEST_SUITE_P(
    Cases, CliBadTrain,
    ::testing::Values(
        BadTrain{"UnknownSetting", "--set foo=1", {"unknown dqn setting 'foo'", "known settings:", "gamma"}},
        BadTrain{"OutOfRange", "--set gamma=2", {"command line", "gamma = 2", "must be in [0.0, 1.0]"}},
        BadTrain{"WrongType", "--set batch_size=big", {"batch_size = \"big\"", "must be an integer"}},
        BadTrain{"EmptyNetArch", "--set net_arch=[]", {"net_arch = []", "non-empty"}},
        BadTrain{"NotKeyValue", "--set gamma", {"'gamma'", "key=value"}},
        BadTrain{"BadConfigFile", "--config bad.toml", {"bad.toml:2", "buffer_size = 0", "[1, "}},
        BadTrain{"MissingConfigFile", "--config nope.toml", {"nope.toml"}},
        BadTrain{"UnknownTask", "--task nope", {"unknown task 'nope'", "known tasks:", "acrobot"}},
        BadTrain{"UnknownPreset", "--preset nope", {"unknown dqn preset 'nope'", "paper", "zoo"}},
        BadTrain{"UnknownAlgo", "--algo ppo", {"unknown algo 'ppo'", "dqn"}},
        BadTrain{"ContinuousTask", "--task pendulum", {"dqn needs a discrete task", "'pendulum'"}},
        BadTrain{"ZeroSteps", "--steps 0", {"--steps: must be at least 1, got 0"}}),
    [](const auto& info) { return info.param.name; });

TEST_F(CliTest, TrainWithoutOutIsAnError) {
  const CommandResult r = qshape("train --steps 100 --quiet");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("--out"), std::string::npos) << r.output;
}

TEST_F(CliTest, UnwritableOutFailsBeforeTraining) {
  // Checked up front, so that a long run is not lost to a typo in --out
  // (the steps budget here would take minutes).
  fs::create_directory(file("out"));
  const CommandResult dir = qshape("train --steps 100000000 --quiet --out out");
  EXPECT_NE(dir.exit_code, 0) << dir.output;
  EXPECT_NE(dir.output.find("--out 'out' is a directory"), std::string::npos) << dir.output;
  EXPECT_TRUE(fs::is_empty(file("out")));
  const CommandResult missing = qshape("train --steps 100000000 --quiet --out nowhere/run.h5");
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(missing.output.find("directory 'nowhere' does not exist"), std::string::npos) << missing.output;
  EXPECT_EQ(entries(), std::vector<std::string>{"out"});
}

TEST_F(CliTest, FailedTrainingKeepsAnExistingRunFile) {
  ASSERT_EQ(qshape("train " + kTrainSmall + " --out run.h5").exit_code, 0);
  std::ifstream in(file("run.h5"), std::ios::binary);
  const std::string before((std::istreambuf_iterator<char>(in)), {});
  EXPECT_NE(qshape("train --steps 200 --quiet --task pendulum --force --out run.h5").exit_code, 0);
  EXPECT_NE(qshape("train --steps 200 --quiet --set gamma=2 --force --out run.h5").exit_code, 0);
  std::ifstream again(file("run.h5"), std::ios::binary);
  EXPECT_EQ(std::string((std::istreambuf_iterator<char>(again)), {}), before);
  EXPECT_EQ(temporaries(), std::vector<std::string>{});
}

TEST_F(CliTest, EvalRejectsWhatIsNotARunFile) {
  ASSERT_EQ(qshape("train " + kTrainSmall + " --out run.h5").exit_code, 0);
  std::ofstream(file("text.h5")) << "not an HDF5 file\n";
  {
    std::ifstream in(file("run.h5"), std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), {});
    std::ofstream(file("half.h5"), std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  }
  std::vector<std::pair<std::string, std::vector<std::string>>> cases = {
      {"missing.h5", {"cannot open HDF5 file", "missing.h5", "No such file or directory"}},
      {"text.h5", {"text.h5", "not an HDF5 file"}},
      {"half.h5", {"half.h5", "truncated or corrupt"}},
      {".", {"it is a directory"}},
  };
  if (has_python()) {
    // Written by h5py, without our attributes.
    python("import sys, h5py, numpy as np\nf = h5py.File(sys.argv[1], \"w\")\nf[\"x\"] = np.arange(3)\n",
           file("foreign.h5"));
    cases.push_back({"foreign.h5", {"foreign.h5", "not a qshape run file", "no qshape_format attribute"}});
    // A run file from a newer qshape.
    fs::copy_file(file("run.h5"), file("newer.h5"));
    python("import sys, h5py, numpy as np\nf = h5py.File(sys.argv[1], \"r+\")\n"
           "f.attrs[\"qshape_format_version\"] = np.int64(3)\n",
           file("newer.h5"));
    cases.push_back({"newer.h5", {"newer.h5", "version 3", "newer"}});
    // Another kind of qshape file.
    python("import sys, h5py, numpy as np\nf = h5py.File(sys.argv[1], \"w\")\n"
           "f.attrs[\"qshape_format\"] = \"qshape-results\"\nf.attrs[\"qshape_format_version\"] = np.int64(1)\n",
           file("results.h5"));
    cases.push_back({"results.h5", {"results.h5", "not a qshape run file", "'qshape-results'"}});
    // A run file whose network has a transposed weight.
    fs::copy_file(file("run.h5"), file("transposed.h5"));
    python("import sys, h5py\nf = h5py.File(sys.argv[1], \"r+\")\nw = f[\"model/q_network/layer_1/weight\"]\n"
           "x = w[()]\ndel f[\"model/q_network/layer_1/weight\"]\n"
           "f[\"model/q_network/layer_1/weight\"] = x[:32].T.copy()\n",
           file("transposed.h5"));
    cases.push_back({"transposed.h5", {"layer_1/weight", "has shape (64, 32), expected (64, 64)"}});
    // A run file without its network.
    fs::copy_file(file("run.h5"), file("nonet.h5"));
    python("import sys, h5py\nf = h5py.File(sys.argv[1], \"r+\")\ndel f[\"model/q_network\"]\n", file("nonet.h5"));
    cases.push_back({"nonet.h5", {"nonet.h5", "has no network 'q_network'"}});
  }
  for (const auto& [name, message] : cases) {
    const CommandResult r = qshape("eval " + shell_quote(name) + " --episodes 5");
    EXPECT_NE(r.exit_code, 0) << name << ": " << r.output;
    EXPECT_EQ(r.output.find("greedy episodes"), std::string::npos) << name << ": " << r.output;
    for (const auto& part : message) EXPECT_NE(r.output.find(part), std::string::npos) << name << ": " << r.output;
  }
  const CommandResult zero = qshape("eval run.h5 --episodes 0");
  EXPECT_NE(zero.exit_code, 0);
  EXPECT_NE(zero.output.find("--episodes"), std::string::npos) << zero.output;
}

// ---- Determinism of whole runs ----------------------------------------------------------------

TEST_F(CliTest, SameCommandTwiceGivesIdenticalDatasets) {
  REQUIRE_H5PY();
  ASSERT_EQ(qshape("train " + kTrainSmall + " --save-replay --out a.h5").exit_code, 0);
  ASSERT_EQ(qshape("train " + kTrainSmall + " --save-replay --out b.h5").exit_code, 0);
  ASSERT_EQ(qshape("train " + kTrainSmallNoSeed + " --save-replay --seed 8 --out c.h5").exit_code, 0);
  const Json same = check_run_file(file("a.h5"), "--same-as " + shell_quote(file("b.h5").string()));
  EXPECT_EQ(same["differences"].size(), 0u) << same["differences"][0].string();
  // The comparison does see differences: another seed changes the weights, curves and buffer.
  const Json other = check_run_file(file("a.h5"), "--same-as " + shell_quote(file("c.h5").string()));
  std::string listed;
  for (std::size_t i = 0; i < other["differences"].size(); ++i) listed += other["differences"][i].string() + "\n";
  for (const char* path : {"/seed: attribute differs", "/model/q_network/layer_0/weight: values differ",
                           "/replay/obs: values differ", "/curves/train/episode_return"})
    EXPECT_NE(listed.find(path), std::string::npos) << listed;
}

TEST_F(CliTest, ThreadCountDoesNotChangeTheRunFile) {
  REQUIRE_H5PY();
  // 2048 environments are two chunks of 1024, stepped by two threads when OpenMP has two.
  const std::string args =
      "train --steps 131072 --set n_envs=2048 --set learning_starts=16384 --set train_freq=8 "
      "--set gradient_steps=2 --set buffer_size=50000 --set net_arch=[16] --set eval_freq=65536 "
      "--set eval_episodes=4 --set target_update_interval=32768 --seed 3 --quiet --save-replay";
  const CommandResult one = qshape(args + " --out one.h5", "OMP_NUM_THREADS=1");
  ASSERT_EQ(one.exit_code, 0) << one.output;
  const CommandResult two = qshape(args + " --out two.h5", "OMP_NUM_THREADS=2");
  ASSERT_EQ(two.exit_code, 0) << two.output;
  const Json j = check_run_file(file("one.h5"), "--same-as " + shell_quote(file("two.h5").string()));
  EXPECT_EQ(j["differences"].size(), 0u) << j["differences"][0].string();
  EXPECT_EQ(j["eval_steps"].integers(), (std::vector<std::int64_t>{65536, 131072}));
  EXPECT_EQ(j["replay"]["size"].integer(), 50'000);
  EXPECT_EQ(j["updates"].integer(), 2 * 7);  // phases of 8 x 2048 steps ending past 16384: 7 of 8
}

// ---- Command-line conventions (docs/cli.md) ---------------------------------------------------

constexpr auto npos = std::string::npos;

// A run file of a small Q-network with all weights zero (always action 0).
void write_zero_net(const fs::path& path) {
  Mlp<float> net({6, 4, 3});
  net.parameters().setZero();
  TrainCurves curves;
  curves.steps = 1;
  curves.evals.push_back({1, {-500.0}});
  RunInfo info;
  info.task = "acrobot";
  info.algo = Algo::Dqn;
  info.seed = 4;
  write_run_file(path.string(), info, curves, {{"q_network", &net}}, nullptr);
}

// A grid whose `direct` run fails at run time (its net_arch differs from its
// source's), its scratch run and source complete: about 0.1 s of work.
const char* kFailingGrid = R"([grid]
name = "fails"
seeds = 1
[evaluation]
eval_freq = 0
eval_episodes = 1
[z]
episodes = 1
[[cell]]
algo = "dqn"
source_task = "acrobot"
target_task = "acrobot-restricted"
preset = "zoo"
source_steps = 600
target_steps = 600
methods = ["scratch", "direct"]
[cell.overrides]
learning_starts = 100
[cell.source_overrides]
net_arch = [16]
[cell.target_overrides]
net_arch = [8]
)";

// Whether python3's json module reads `path` (the JSON is valid, not just
// what JsonParser accepts); true if there is no python3 to ask.
bool python_reads_json(const fs::path& path) {
  if (run_command("python3 -c 'import json'").exit_code != 0) return true;
  const CommandResult r = run_command("python3 -c 'import json, sys; json.load(open(sys.argv[1]))' " +
                                      shell_quote(path.string()));
  if (r.exit_code != 0) ADD_FAILURE() << path << ": " << r.output;
  return r.exit_code == 0;
}

TEST_F(CliTest, UnknownCommandsAndOptionsAreNamedWithTheNearest) {
  const CommandResult command = qshape("trian");
  EXPECT_EQ(command.exit_code, 2);
  EXPECT_EQ(command.output.rfind("qshape: error: unknown command 'trian'; did you mean 'train'? (commands: ", 0), 0u)
      << command.output;
  EXPECT_NE(command.output.find("\nTry 'qshape --help'."), npos) << command.output;
  // The unknown option is named, not the --out it leaves missing.
  const CommandResult option = qshape("train --otu x.h5");
  EXPECT_EQ(option.exit_code, 2);
  EXPECT_NE(option.output.find("qshape: error: unknown option '--otu' for 'qshape train'; did you mean '--out'?"), npos)
      << option.output;
  EXPECT_EQ(option.output.find("required"), npos) << option.output;
  EXPECT_NE(option.output.find("Try 'qshape train --help'."), npos) << option.output;
  const CommandResult equals = qshape("eval run.h5 --episdes=3");
  EXPECT_EQ(equals.exit_code, 2);
  EXPECT_NE(equals.output.find("unknown option '--episdes' for 'qshape eval'; did you mean '--episodes'?"), npos)
      << equals.output;
  const CommandResult nested = qshape("bench envz");
  EXPECT_EQ(nested.exit_code, 2);
  EXPECT_NE(nested.output.find("unknown command 'envz'; did you mean 'envs'? (commands: nn, envs,"), npos)
      << nested.output;
  // Nothing near: no suggestion.
  const CommandResult far = qshape("frobnicate");
  EXPECT_EQ(far.exit_code, 2);
  EXPECT_NE(far.output.find("unknown command 'frobnicate' (commands: verify-golden, bench, train,"), npos) << far.output;
  EXPECT_EQ(far.output.find("did you mean"), npos) << far.output;
  const CommandResult none = qshape("");
  EXPECT_EQ(none.exit_code, 2);
  EXPECT_EQ(none.output.rfind("qshape: error: a command is required (commands: verify-golden, bench,", 0), 0u)
      << none.output;
  // Names the registries know.
  const CommandResult algo = qshape("train --algo dqm --out x.h5");
  EXPECT_EQ(algo.exit_code, 2);
  EXPECT_NE(algo.output.find("qshape: error: --algo: unknown algo 'dqm'; did you mean 'dqn'? (known algos: "), npos)
      << algo.output;
  const CommandResult method = qshape("train --method shapping --out x.h5");
  EXPECT_EQ(method.exit_code, 2);
  EXPECT_NE(method.output.find("unknown method 'shapping'; did you mean 'shaping'?"), npos) << method.output;
  const CommandResult task = qshape("train --task acrobt --out x.h5");
  EXPECT_EQ(task.exit_code, 2);
  EXPECT_NE(task.output.find("qshape: error: unknown task 'acrobt'; did you mean 'acrobot'? (known tasks: acrobot,"),
            npos)
      << task.output;
  const CommandResult preset = qshape("train --algo td3 --task pendulum --preset rltool --out x.h5");
  EXPECT_EQ(preset.exit_code, 2);
  EXPECT_NE(preset.output.find("unknown td3 preset 'rltool'; did you mean 'rltools'?"), npos) << preset.output;
  EXPECT_EQ(entries(), std::vector<std::string>{});
}

TEST_F(CliTest, IntegersAreWrittenAsUsersWriteThem) {
  write_zero_net(file("net.h5"));
  const std::vector<std::pair<std::string, std::int64_t>> accepted = {
      {"100", 100}, {"1e2", 100}, {"0.1k", 100}, {"1.5e2", 150}, {"2k", 2000}, {"+7", 7}, {"2.50E1", 25}, {"0.000002M", 2}};
  for (const auto& [text, value] : accepted) {
    const CommandResult r = qshape("eval net.h5 --json - --episodes " + text);
    ASSERT_EQ(r.exit_code, 0) << text << ": " << r.output;
    const Json j = JsonParser(r.output).parse();
    EXPECT_EQ(j["episodes"].integer(), value) << text;
    EXPECT_EQ(j["returns"].size(), static_cast<std::size_t>(value)) << text;
  }
  const std::vector<std::pair<std::string, std::string>> refused = {
      {"1.5", "1.5 is not an integer"},
      {"1e-3", "1e-3 is not an integer"},
      {"1.5e3x", "1.5e3x is not an integer"},
      {"ten", "ten is not an integer"},
      {"1k5", "1k5 is not an integer"},
      {"1e", "1e is not an integer"},
      {"0", "must be at least 1, got 0"},
      {"-3", "must be at least 1, got -3"},
      // eval's bound is a million episodes (one batch); past int64 is refused the same way, never wrapped.
      {"1000001", "must be at most 1000000, got 1000001"},
      {"1e19", "must be at most 1000000, got 1e19"},
      {"99999999999999999999999", "must be at most 1000000, got 99999999999999999999999"},
      {"1e999999999999", "must be at most 1000000"},
  };
  // `command` is a usage error whose message starts "qshape: error: <option>: <message>".
  const auto expect_refused = [&](const std::string& command, const std::string& option, const std::string& message) {
    const CommandResult r = qshape(command);
    EXPECT_EQ(r.exit_code, 2) << command << ": " << r.output;
    EXPECT_EQ(r.output.rfind("qshape: error: " + option + ": " + message, 0), 0u) << command << ": " << r.output;
  };
  for (const auto& [text, message] : refused) expect_refused("eval net.h5 --episodes " + text, "--episodes", message);
  // An option bounded by int64 itself refuses what does not fit, never wraps it.
  for (const std::string text : {"1e19", "99999999999999999999999"})
    expect_refused("train --steps " + text + " --out never.h5", "--steps",
                   "must be at most 9223372036854775807, got " + text);
  // Seeds: the whole of uint64, and not one past it; no negative seed.
  const CommandResult max = qshape("eval net.h5 --episodes 1 --json - --seed 18446744073709551615");
  ASSERT_EQ(max.exit_code, 0) << max.output;
  EXPECT_NE(max.output.find("\"seed\": 18446744073709551615,"), npos) << max.output;
  const CommandResult two_million = qshape("eval net.h5 --episodes 1 --json - --seed 2M");
  EXPECT_NE(two_million.output.find("\"seed\": 2000000,"), npos) << two_million.output;
  const CommandResult past = qshape("eval net.h5 --seed 18446744073709551616");
  EXPECT_EQ(past.exit_code, 2);
  EXPECT_NE(past.output.find("--seed: must be at most 18446744073709551615, got 18446744073709551616"), npos)
      << past.output;
  const CommandResult negative = qshape("train --seed -1 --out x.h5");
  EXPECT_EQ(negative.exit_code, 2);
  EXPECT_NE(negative.output.find("qshape: error: --seed: must be at least 0, got -1"), npos) << negative.output;
  EXPECT_EQ(entries(), std::vector<std::string>{"net.h5"});
}

TEST_F(CliTest, VersionNamesTheProjectVersion) {
  const CommandResult version = qshape("--version");
  ASSERT_EQ(version.exit_code, 0) << version.output;
  EXPECT_EQ(version.output.rfind("qshape 0.", 0), 0u) << version.output;
}

TEST_F(CliTest, HelpListsTheValidNames) {
  const CommandResult train = qshape("train --help");
  ASSERT_EQ(train.exit_code, 0) << train.output;
  for (const auto& name : task_names()) EXPECT_NE(train.output.find(name), npos) << name;
  for (const auto& name : method_names()) EXPECT_NE(train.output.find(name), npos) << name;
  std::size_t presets = 0;
  for (const auto& algo : fs::directory_iterator(fs::path(QSHAPE_DATA_DIR) / "presets")) {
    const std::string name = algo.path().filename().string();
    for (const auto& preset : fs::directory_iterator(algo.path())) {
      EXPECT_NE(train.output.find(name + ": "), npos) << name;
      EXPECT_NE(train.output.find(preset.path().stem().string()), npos) << preset.path();
      ++presets;
    }
  }
  EXPECT_GE(presets, 6u);
  EXPECT_NE(train.output.find("Exit status: 0 done, 1 error, 2 usage error, 3 some runs"), npos) << train.output;
  const CommandResult golden = qshape("verify-golden --help");
  EXPECT_EQ(golden.exit_code, 0);
  EXPECT_NE(golden.output.find("--precision double|float"), npos) << golden.output;
  EXPECT_EQ(golden.output.find("ENUM"), npos) << golden.output;
  const CommandResult bad_precision = qshape("verify-golden x.csv --precision half");
  EXPECT_EQ(bad_precision.exit_code, 2);
  EXPECT_NE(bad_precision.output.find("unknown precision 'half' (known precisions: double, float)"), npos)
      << bad_precision.output;
  const CommandResult potential = qshape("potential --help");
  for (const auto& name : task_names()) EXPECT_NE(potential.output.find(name), npos) << name;
  const CommandResult report = qshape("report --help");
  for (const char* option : {"--threshold-dqn", "--threshold-td3", "--threshold-ddpg", "--threshold-acrobot",
                             "--threshold-pendulum"})
    EXPECT_NE(report.output.find(option), npos) << option << "\n" << report.output;
}

TEST_F(CliTest, ExitStatusesFollowTheDocumentedTable) {
  namespace code = cli::exit_code;
  EXPECT_EQ(code::kDone, 0);
  EXPECT_EQ(code::kError, 1);
  EXPECT_EQ(code::kUsage, 2);
  EXPECT_EQ(code::kRunsFailed, 3);
  EXPECT_EQ(code::kHangup, 129);
  EXPECT_EQ(code::kInterrupt, 130);
  EXPECT_EQ(code::kTerminate, 143);
  std::ifstream doc(fs::path(QSHAPE_TOOLS_DIR).parent_path() / "docs" / "cli.md");
  const std::string table((std::istreambuf_iterator<char>(doc)), {});
  for (const char* row : {"| 0 | done |", "| 1 | error:", "| 2 | usage:", "| 3 | `experiment`: some runs",
                          "| 128 + N | stopped by signal N: 129 SIGHUP, 130 SIGINT (Ctrl-C), 143 SIGTERM |"})
    EXPECT_NE(table.find(row), npos) << row;

  EXPECT_EQ(qshape("train --help").exit_code, code::kDone);
  EXPECT_EQ(qshape("eval missing.h5").exit_code, code::kError);
  EXPECT_EQ(qshape("train --steps 1e5x --out x.h5").exit_code, code::kUsage);
  // A grid with a run that fails: the results are written, the status says so.
  std::ofstream(file("fails.toml")) << kFailingGrid;
  const CommandResult grid = qshape("experiment fails.toml --out fails.h5");
  EXPECT_EQ(grid.exit_code, code::kRunsFailed) << grid.output;
  EXPECT_TRUE(fs::exists(file("fails.h5")));
  EXPECT_NE(grid.output.find("2 complete, 1 failed or skipped"), npos) << grid.output;
  // Progress on a pipe: a line per run, with its ETA.
  EXPECT_NE(grid.output.find("[3/3] dqn:acrobot->acrobot-restricted/direct/seed0 ("), npos) << grid.output;
  EXPECT_NE(grid.output.find("|  1 failed, elapsed "), npos) << grid.output;
  EXPECT_NE(grid.output.find(", ETA 0.0 s\n"), npos) << grid.output;  // nothing left after the last run
}

TEST_F(CliTest, QuietPrintsNothingButErrors) {
  const CommandResult train = qshape("train " + kTrainSmall + " --quiet --out run.h5");
  ASSERT_EQ(train.exit_code, 0) << train.output;
  EXPECT_EQ(train.output, "");
  EXPECT_TRUE(fs::exists(file("run.h5")));
  const CommandResult error = qshape("train --quiet --steps 200 --task pendulum --out x.h5");
  EXPECT_EQ(error.exit_code, 1);
  EXPECT_EQ(error.output.rfind("qshape: error: dqn needs a discrete task, got 'pendulum'", 0), 0u) << error.output;
  EXPECT_EQ(std::count(error.output.begin(), error.output.end(), '\n'), 1) << error.output;
  std::ofstream(file("fails.toml")) << kFailingGrid;
  const CommandResult grid = qshape("experiment fails.toml --out fails.h5 --quiet");
  EXPECT_EQ(grid.exit_code, 3);
  // Only the run that failed, as one line.
  EXPECT_EQ(grid.output.rfind("  dqn:acrobot->acrobot-restricted/direct/seed0 failed: direct: the source q_network", 0),
            0u)
      << grid.output;
  EXPECT_EQ(std::count(grid.output.begin(), grid.output.end(), '\n'), 1) << grid.output;
}

TEST_F(CliTest, JsonOfTrainAndEvalIsWhatTheRunFileHolds) {
  const CommandResult r = qshape("train " + kTrainSmall + " --json train.json --out run.h5");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("run.h5: 2000 steps"), npos) << r.output;  // the text too, with a FILE
  // Progress on a pipe: plain lines, the last at the end.
  EXPECT_NE(r.output.find("\ntrain 100%  2k/2k steps  "), npos) << r.output;
  EXPECT_EQ(r.output.find('\r'), npos) << r.output;
  ASSERT_TRUE(python_reads_json(file("train.json")));
  std::ifstream in(file("train.json"));
  const Json j = JsonParser(std::string((std::istreambuf_iterator<char>(in)), {})).parse();
  const h5::Group root = h5::File::open(file("run.h5")).root();
  EXPECT_EQ(j["command"].string(), "train");
  EXPECT_EQ(j["out"].string(), "run.h5");
  EXPECT_EQ(j["task"].string(), "acrobot");
  EXPECT_EQ(j["algo"].string(), "dqn");
  EXPECT_EQ(j["method"].string(), "scratch");
  EXPECT_EQ(j["preset"].string(), "paper");
  EXPECT_EQ(j["seed"].integer(), 7);
  EXPECT_EQ(j["steps"].integer(), 2000);
  EXPECT_EQ(j["updates"].integer(), root.attr_int("updates"));
  EXPECT_EQ(j["episodes"].integer(),
            static_cast<std::int64_t>(root.read_1d<double>("curves/train/episode_return").size()));
  const auto means = root.read_1d<double>("curves/eval/mean_return");
  const auto eval = root.read_2d<double>("curves/eval/returns");
  const ReturnStats last = return_stats(std::vector<double>(eval.values.end() - 3, eval.values.end()));
  EXPECT_EQ(j["final_eval"]["step"].integer(), 2000);
  EXPECT_EQ(j["final_eval"]["episodes"].integer(), 3);
  EXPECT_EQ(j["final_eval"]["mean"].number(), means.back());
  EXPECT_EQ(j["final_eval"]["std"].number(), last.std);
  EXPECT_EQ(j["final_eval"]["min"].number(), last.min);
  EXPECT_EQ(j["final_eval"]["max"].number(), last.max);
  ASSERT_EQ(j["evals"].size(), 2u);
  EXPECT_EQ(j["evals"][0]["step"].integer(), 1000);
  EXPECT_EQ(j["evals"][0]["mean"].number(), means.front());
  EXPECT_GT(j["wall_time"].number(), 0.0);
  EXPECT_NEAR(j["steps_per_second"].number(), 2000 / j["wall_time"].number(), 1e-9 * j["steps_per_second"].number());

  // --json -: the JSON alone on stdout (with --quiet, nothing on stderr).
  const CommandResult alone = qshape("eval run.h5 --episodes 4 --seed 12 --json -");
  ASSERT_EQ(alone.exit_code, 0) << alone.output;
  std::ofstream(file("eval.json")) << alone.output;
  ASSERT_TRUE(python_reads_json(file("eval.json")));
  const Json e = JsonParser(alone.output).parse();
  const LoadedModel model = load_run_model(file("run.h5").string(), "q_network");
  const auto returns = evaluate_dqn(model.net, task_by_name("acrobot"), 4, 12);
  ASSERT_EQ(e["returns"].size(), returns.size());
  for (std::size_t i = 0; i < returns.size(); ++i) EXPECT_EQ(e["returns"][i].number(), returns[i]) << i;
  const ReturnStats s = return_stats(returns);
  EXPECT_EQ(e["command"].string(), "eval");
  EXPECT_EQ(e["run"].string(), "run.h5");
  EXPECT_EQ(e["run_seed"].integer(), 7);
  EXPECT_EQ(e["seed"].integer(), 12);
  EXPECT_EQ(e["episodes"].integer(), 4);
  EXPECT_EQ(e["mean"].number(), s.mean);
  EXPECT_EQ(e["std"].number(), s.std);
  const CommandResult quiet = qshape("train " + kTrainSmall + " --quiet --json - --out run2.h5");
  ASSERT_EQ(quiet.exit_code, 0) << quiet.output;
  EXPECT_EQ(JsonParser(quiet.output).parse()["out"].string(), "run2.h5");
  // A --json FILE that cannot be written is refused before the training.
  const CommandResult nowhere = qshape("train --steps 100000000 --json nowhere/t.json --out run3.h5");
  EXPECT_EQ(nowhere.exit_code, 1);
  EXPECT_NE(nowhere.output.find("--json 'nowhere/t.json': directory 'nowhere' does not exist"), npos)
      << nowhere.output;
  EXPECT_FALSE(fs::exists(file("run3.h5")));
}

TEST_F(CliTest, ProgressOnATerminalIsABarRedrawnInPlace) {
  if (run_command("command -v script").exit_code != 0) GTEST_SKIP() << "no script(1) to run under a terminal";
  const std::string command = shell_quote(QSHAPE_CLI_PATH) + " train " + kTrainSmall + " --out run.h5";
  const CommandResult r = run_command("cd " + shell_quote(dir().string()) + " && script -qec " +
                                      shell_quote(command) + " /dev/null");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("\r[====================] 100%  2k/2k steps  "), npos) << r.output;
  EXPECT_NE(r.output.find("\033[K"), npos) << r.output;
  EXPECT_EQ(r.output.find("train 100%"), npos) << r.output;  // no plain lines
}

// ---- The ETA arithmetic (progress.hpp) -------------------------------------------------------

TEST(Progress, WorkRateRecoversSecondsPerStepAndPerUpdate) {
  const double a = 2e-5, b = 3e-4;  // seconds per step, per update
  WorkRate rate;
  EXPECT_FALSE(rate.known());
  EXPECT_EQ(rate.seconds({1000, 10}), 0.0);
  for (const RunWork w : {RunWork{1000, 0}, RunWork{1000, 250}, RunWork{500, 500}}) rate.add(w, a * w.steps + b * w.updates);
  ASSERT_TRUE(rate.known());
  EXPECT_NEAR(rate.per_step(), a, 1e-15);
  EXPECT_NEAR(rate.per_update(), b, 1e-15);
  EXPECT_NEAR(rate.seconds({2000, 100}), a * 2000 + b * 100, 1e-12);
  // Pieces all of one mix cannot tell steps from updates: one rate for both.
  WorkRate one_mix;
  one_mix.add({100, 25}, 1.0);
  one_mix.add({200, 50}, 2.0);
  EXPECT_NEAR(one_mix.per_step(), 3.0 / 375, 1e-15);
  EXPECT_NEAR(one_mix.per_update(), 3.0 / 375, 1e-15);
  EXPECT_NEAR(one_mix.seconds({300, 75}), 3.0, 1e-12);
  // A fit that would make one rate negative falls back to the shared one.
  WorkRate noisy;
  noisy.add({1000, 0}, 2.0);
  noisy.add({1000, 1000}, 1.0);
  EXPECT_GE(noisy.per_step(), 0.0);
  EXPECT_GE(noisy.per_update(), 0.0);
  EXPECT_NEAR(noisy.seconds({2000, 1000}), 3.0, 1e-12);
}

TEST(Progress, GridSecondsLeftSharesTheWorkLeftAmongTheWorkers) {
  const std::vector<double> left = {2, 2, 3};  // predicted seconds of the runs left
  EXPECT_NEAR(grid_seconds_left(left, 0, 1), 7.0, 1e-12);
  EXPECT_NEAR(grid_seconds_left(left, 1, 2), 3.0, 1e-12);  // 1 s of it already run
  EXPECT_NEAR(grid_seconds_left(left, 1, 8), 2.0, 1e-12);  // three runs keep three workers busy
  EXPECT_EQ(grid_seconds_left(left, 10, 2), 0.0);
  EXPECT_EQ(grid_seconds_left({}, 0, 2), 0.0);
  EXPECT_LT(grid_seconds_left({2, -1}, 0, 2), 0.0);  // a run of unknown length
}

TEST(Progress, PlannedUpdatesAreTheUpdatesTheTrainingLoopsTake) {
  EXPECT_EQ(planned_updates(2000, 500, 4, 1, 1), 375.0);          // the paper preset's 2000-step run above
  EXPECT_EQ(planned_updates(131072, 16384, 8, 2, 2048), 14.0);    // ThreadCountDoesNotChangeTheRunFile
  EXPECT_EQ(planned_updates(1000, 2000, 1, 1, 1), 0.0);           // never past learning_starts
  DqnConfig dqn = dqn_preset("zoo");  // gradient_steps = -1: one update per step collected
  dqn.net_arch = {8};
  dqn.total_timesteps = 1202;
  dqn.learning_starts = 101;
  dqn.eval_freq = 0;
  dqn.eval_episodes = 1;
  EXPECT_EQ(planned_work(AlgoConfig(dqn), 1).updates, static_cast<double>(train_dqn(dqn, task_by_name("acrobot"), 1).curves.updates));
  dqn.gradient_steps = 3;
  dqn.train_freq = 5;
  dqn.n_envs = 3;
  EXPECT_EQ(planned_work(AlgoConfig(dqn), 1).updates, static_cast<double>(train_dqn(dqn, task_by_name("acrobot"), 1).curves.updates));
  ActorCriticConfig td3 = actor_critic_preset("td3", "zoo");  // train_freq in episodes
  td3.net_arch_actor = td3.net_arch_critic = {8};
  td3.total_timesteps = 1000;
  td3.learning_starts = 300;
  td3.eval_freq = 0;
  td3.eval_episodes = 1;
  const double planned = planned_work(AlgoConfig(td3), 200).updates;
  EXPECT_GT(planned, 0.0);
  EXPECT_EQ(planned, static_cast<double>(train_actor_critic(td3, task_by_name("pendulum"), 1).curves.updates));
}

// After a resume, the ETA is the work left at the rates the runs done took,
// whatever their number (a count of runs would call the grid nearly done),
// each cell at its own rates (an update of TD3's three networks is not one
// of DQN's one).
TEST(Progress, GridEtaAfterAResumeIsTheWorkLeftAtEachCellsRates) {
  const GridConfig grid = parse_grid_config(R"([grid]
name = "eta"
seeds = 2
[[cell]]
algo = "dqn"
source_task = "acrobot"
target_task = "acrobot-restricted"
preset = "zoo"
source_steps = 30000
target_steps = 10000
[[cell]]
algo = "td3"
source_task = "pendulum"
target_task = "pendulum-restricted"
preset = "rltools"
source_steps = 20000
target_steps = 5000
)", "eta.toml");
  // Seconds per step and per update of each cell's runs.
  const std::map<std::string, std::pair<double, double>> rates = {{"dqn", {1e-4, 2e-3}}, {"td3", {3e-4, 5e-3}}};
  const int jobs = 2;
  GridEta eta(grid, RunShare{}, jobs);
  EXPECT_LT(eta.seconds_left(0), 0.0);  // no rate yet
  EXPECT_EQ(eta.fraction_done(), 0.0);
  // Loaded from checkpoints: the four sources and every dqn target (the runs
  // come in that order). Their actual work varies, so each cell's two rates
  // can be told apart.
  std::vector<RunOutcome> outcomes(grid.runs.size());
  double done = 0, total = 0, expected = 0;
  std::size_t left = 0;
  for (std::size_t i = 0; i < grid.runs.size(); ++i) {
    const RunSpec& run = grid.runs[i];
    const auto [a, b] = rates.at(algo_name(grid.cells[run.cell].algo));
    const RunWork w = planned_work(grid, run);
    total += w.steps + w.updates;
    if (run.role != RunRole::Source && grid.cells[run.cell].algo == Algo::Td3) {
      expected += a * w.steps + b * w.updates;
      ++left;
      continue;
    }
    RunOutcome& o = outcomes[i];
    o.status = RunOutcome::Status::Complete;
    o.resumed = true;
    o.curves.steps = static_cast<std::int64_t>(w.steps);
    o.curves.updates = static_cast<std::int64_t>(w.updates * (run.seed == 0 ? 0.5 : 1.0));
    o.wall_time = a * static_cast<double>(o.curves.steps) + b * static_cast<double>(o.curves.updates);
    done += w.steps + w.updates;
    ExperimentProgress p;
    p.last = &run;
    p.last_outcome = &o;
    eta.finished(p);
  }
  ASSERT_EQ(left, 8u);  // td3's 2 seeds x 4 methods
  EXPECT_NEAR(eta.seconds_left(0), expected / jobs, 1e-9 * expected);
  EXPECT_NEAR(eta.seconds_left(10), (expected - 10) / jobs, 1e-9 * expected);
  EXPECT_NEAR(eta.fraction_done(), done / total, 1e-12);
  EXPECT_EQ(eta.steps_done_here(), 0.0);  // loaded, not run here
}

TEST(Progress, TextOfBarsDurationsAndCounts) {
  EXPECT_EQ(progress_bar(0.5, 10), "[=====>    ]");
  EXPECT_EQ(progress_bar(0, 4), "[>   ]");
  EXPECT_EQ(progress_bar(1, 4), "[====]");
  EXPECT_EQ(progress_bar(std::nan(""), 4), "[>   ]");
  EXPECT_EQ(format_duration(4.24), "4.2 s");
  EXPECT_EQ(format_duration(42), "42 s");
  EXPECT_EQ(format_duration(185), "3 min 05 s");
  EXPECT_EQ(format_duration(7620), "2 h 07 min");
  EXPECT_EQ(format_duration(-1), "?");
  EXPECT_EQ(format_count(950), "950");
  EXPECT_EQ(format_count(1234), "1.23k");
  EXPECT_EQ(format_count(123456), "123k");
  EXPECT_EQ(format_count(35.6e6), "35.6M");
}

}  // namespace
}  // namespace qshape
