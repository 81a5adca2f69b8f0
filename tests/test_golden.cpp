// Golden replay: the double reference path against Gymnasium 1.3.0, and the
// CSV reader's errors.
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <string>

#include <unistd.h>

#include "qshape/envs/golden.hpp"

namespace qshape {
namespace {

const std::string kDataDir = QSHAPE_DATA_DIR "/reference/";

struct GoldenCase {
  const char* file;
  bool numpy2;
  GoldenEnv env;
  std::size_t steps;
};

void PrintTo(const GoldenCase& c, std::ostream* os) { *os << c.file << (c.numpy2 ? " --numpy2" : ""); }

class GoldenReplay : public ::testing::TestWithParam<GoldenCase> {};

TEST_P(GoldenReplay, DoubleReferenceIsBitExact) {
  const auto& c = GetParam();
  const GoldenFile file = read_golden_csv(kDataDir + c.file);
  EXPECT_EQ(file.env, c.env);
  EXPECT_EQ(file.episodes.size(), 5u);
  const GoldenReport report = replay_golden(file, GoldenPrecision::Double, c.numpy2);
  SCOPED_TRACE(report.summary());
  EXPECT_EQ(report.steps, c.steps);
  EXPECT_EQ(report.flag_mismatches, 0u);
  // Bit-exact: the 17-digit CSV values round-trip doubles exactly.
  EXPECT_EQ(report.max_state_error, 0.0);
  EXPECT_EQ(report.max_obs_error, 0.0);
  EXPECT_EQ(report.max_reward_error, 0.0);
  EXPECT_TRUE(report.passed());
}

TEST_P(GoldenReplay, FloatFastPathAgreesStepByStep) {
  const auto& c = GetParam();
  const GoldenReport report = replay_golden(read_golden_csv(kDataDir + c.file), GoldenPrecision::Float, c.numpy2);
  SCOPED_TRACE(report.summary());
  EXPECT_EQ(report.steps, c.steps);
  EXPECT_TRUE(report.passed());
}

INSTANTIATE_TEST_SUITE_P(Shipped, GoldenReplay,
                         ::testing::Values(GoldenCase{"pendulum_v1.csv", false, GoldenEnv::Pendulum, 1000},
                                           GoldenCase{"pendulum_v1_numpy2.csv", true, GoldenEnv::Pendulum, 1000},
                                           GoldenCase{"acrobot_v1.csv", false, GoldenEnv::Acrobot, 2500}),
                         [](const ::testing::TestParamInfo<GoldenCase>& info) {
                           std::string name = info.param.file;
                           name = name.substr(0, name.find('.'));  // e.g. pendulum_v1_numpy2
                           return name;
                         });

TEST(GoldenReplay, PromotionRuleMatters) {
  // Each Pendulum file is exact only under its own promotion rule.
  const GoldenReport wrong =
      replay_golden(read_golden_csv(kDataDir + "pendulum_v1_numpy2.csv"), GoldenPrecision::Double, false);
  EXPECT_FALSE(wrong.passed()) << wrong.summary();
}

TEST(GoldenReplay, AcrobotFileCoversTerminationAndTruncation) {
  const GoldenFile file = read_golden_csv(kDataDir + "acrobot_v1.csv");
  std::size_t terminated = 0, truncated = 0;
  for (const auto& e : file.episodes) {
    terminated += e.rows.back().terminated;
    truncated += e.rows.back().truncated;
  }
  EXPECT_GT(terminated + truncated, 0u);
}

// Writes `text` to a temporary CSV and returns its path.
std::string write_temp(const std::string& name, const std::string& text) {
  const std::string path = ::testing::TempDir() + "qshape_golden_" + std::to_string(::getpid()) + "_" + name;
  std::ofstream(path) << text;
  return path;
}

void expect_read_error(const std::string& text, const std::string& fragment) {
  const std::string path = write_temp("bad.csv", text);
  try {
    read_golden_csv(path);
    FAIL() << "expected an error containing '" << fragment << "'";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

const char* kHeader = "seed,episode,t,action,th,thdot,obs0,obs1,obs2,reward,terminated,truncated\n";
const char* kRow0 = "0,0,0,nan,0.5,0.1,0.8,0.4,0.1,nan,0,0\n";

TEST(GoldenCsv, MalformedFilesNameTheProblem) {
  expect_read_error("", "empty file");
  expect_read_error("a,b,c\n1,2,3\n", "unknown header");
  expect_read_error(std::string(kHeader), "no rows");
  expect_read_error(std::string(kHeader) + "0,0,0,nan,0.5\n", ":2: expected 12 fields, found 5");
  expect_read_error(std::string(kHeader) + kRow0 + "0,0,1,zero,0.5,0.1,0.8,0.4,0.1,-1,0,0\n",
                    ":3: column 'action': 'zero' is not a number");
  expect_read_error(std::string(kHeader) + kRow0 + "0,0,2,0.1,0.5,0.1,0.8,0.4,0.1,-1,0,0\n", "t = 2 follows t = 0");
  expect_read_error(std::string(kHeader) + "0,0,1,0.1,0.5,0.1,0.8,0.4,0.1,-1,0,0\n", "starts at t = 1");
  expect_read_error(std::string(kHeader) + kRow0 + "0,0,1,0.1,0.5,0.1,0.8,0.4,0.1,-1,2,0\n", "'2' is not 0 or 1");
  expect_read_error(std::string(kHeader) + kRow0, "has no steps");
  expect_read_error(std::string(kHeader) + "0,0,0,nan,inf,0.1,0.8,0.4,0.1,nan,0,0\n", ":2: state values must be finite");
}

const char* kAcrobotHeader =
    "seed,episode,t,action,torque,theta1,theta2,dtheta1,dtheta2,obs0,obs1,obs2,obs3,obs4,obs5,reward,terminated,"
    "truncated\n";

// An Acrobot row: state (theta1, theta2, dtheta1, dtheta2), the other values plausible.
std::string acrobot_row(int t, const std::string& action, const std::string& state) {
  return "0,0," + std::to_string(t) + "," + action + ",0," + state + ",1,0,1,0,0,0," + (t == 0 ? "nan" : "-1") +
         ",0,0\n";
}

// What the replay could not survive: Acrobot's angle wrap loops 2 pi at a
// time (a state far outside its space hangs it), and an action index is
// converted to an int32 and looked up in the torque table.
TEST(GoldenCsv, AcrobotStatesAndActionsOutsideTheirSpacesAreRefused) {
  const std::string row0 = acrobot_row(0, "nan", "0.01,-0.02,0.03,-0.04");
  expect_read_error(std::string(kAcrobotHeader) + acrobot_row(0, "nan", "0.01,-0.02,0.03,-52440.1"),
                    ":2: column 'dtheta2': -52440.1 is outside Acrobot's state space [-9 pi, 9 pi]");
  expect_read_error(std::string(kAcrobotHeader) + row0 + acrobot_row(1, "0", "3.2,-0.02,0.03,-0.04"),
                    ":3: column 'theta1': 3.2 is outside Acrobot's state space [-pi, pi]");
  expect_read_error(std::string(kAcrobotHeader) + row0 + acrobot_row(1, "0", "0.01,-0.02,12.6,-0.04"),
                    ":3: column 'dtheta1': 12.6 is outside Acrobot's state space [-4 pi, 4 pi]");
  for (const std::string action : {"3", "3e10", "-1", "0.5"})
    expect_read_error(std::string(kAcrobotHeader) + row0 + acrobot_row(1, action, "0.01,-0.02,0.03,-0.04"),
                      ":3: Acrobot action must be an action index 0..2, found " + action);
  // The bounds themselves are in the space.
  const std::string path = write_temp(
      "edge.csv", std::string(kAcrobotHeader) + row0 +
                      acrobot_row(1, "2", "3.141592653589793,-3.141592653589793,12.566370614359172,-28.274333882308138"));
  EXPECT_EQ(read_golden_csv(path).episodes.at(0).rows.size(), 2u);
}

TEST(GoldenCsv, MissingFile) {
  EXPECT_THROW(read_golden_csv("/nonexistent/golden.csv"), std::runtime_error);
}

TEST(GoldenCsv, AcceptsAnyFileInTheFormat) {
  // A hand-made one-step Pendulum episode from th = 0, thdot = 0, u = 0: the
  // pendulum stays upright, cost 0.
  const std::string path =
      write_temp("one.csv", std::string(kHeader) + "7,3,0,nan,0,0,1,0,0,nan,0,0\n7,3,1,0,0,0,1,0,0,-0,0,0\n");
  const GoldenReport report = replay_golden(read_golden_csv(path), GoldenPrecision::Double, false);
  EXPECT_TRUE(report.passed()) << report.summary();
  EXPECT_EQ(report.steps, 1u);
}

}  // namespace
}  // namespace qshape
