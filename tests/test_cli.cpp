// Tests of the `qshape` program's train and eval commands (src/cli/train.cpp),
// run as a user would, and of its run files read back with h5py
// (tools/check_run_file.py) and with qshape's own loader.
#include <gtest/gtest.h>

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
#include <variant>
#include <vector>

#include "qshape/dqn.hpp"
#include "qshape/hdf5_io.hpp"
#include "qshape/run_file.hpp"
#include "qshape/task.hpp"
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
    "--steps 2000 --set learning_starts=500 --set eval_episodes=3 --set eval_freq=1000 --quiet";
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
  info.algo = "dqn";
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
        BadTrain{"ZeroSteps", "--steps 0", {"--steps", "not in range 1 to"}}),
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

}  // namespace
}  // namespace qshape
