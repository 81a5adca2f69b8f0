// Tests of DQN (src/agents/dqn.cpp) against Stable-Baselines3's semantics, of
// its presets and settings (src/core/settings.cpp), and of its determinism.
#include "qshape/agents/dqn.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <limits>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "qshape/core/settings.hpp"
#include "qshape/envs/task.hpp"
#include "test_support.hpp"

namespace qshape {
namespace {

using testing::expect_error;
using testing::TempDirTest;
using testing::ThreadCount;
using testing::threads_in_a_parallel_region;

// ---- Exploration schedule (SB3 get_linear_fn) ----------------------------------

TEST(DqnExploration, LinearDecayThenConstant) {
  DqnConfig c;  // 1.0 -> 0.05 over the first 10%
  EXPECT_EQ(dqn_exploration_rate(c, 0.0), 1.0);
  EXPECT_DOUBLE_EQ(dqn_exploration_rate(c, 0.05), 0.525);   // half way
  EXPECT_DOUBLE_EQ(dqn_exploration_rate(c, 0.025), 0.7625); // a quarter of the way
  EXPECT_NEAR(dqn_exploration_rate(c, 0.1), 0.05, 1e-15);   // at the fraction: final (SB3's formula)
  EXPECT_EQ(dqn_exploration_rate(c, 0.1000001), 0.05);      // past it: exactly final
  EXPECT_EQ(dqn_exploration_rate(c, 0.5), 0.05);
  EXPECT_EQ(dqn_exploration_rate(c, 1.0), 0.05);
}

TEST(DqnExploration, ZooScheduleAndOtherEndpoints) {
  DqnConfig c = dqn_preset("zoo");  // 1.0 -> 0.1 over the first 12%
  EXPECT_EQ(dqn_exploration_rate(c, 0.0), 1.0);
  EXPECT_DOUBLE_EQ(dqn_exploration_rate(c, 0.06), 0.55);
  EXPECT_DOUBLE_EQ(dqn_exploration_rate(c, 0.12), 0.1);
  EXPECT_EQ(dqn_exploration_rate(c, 0.3), 0.1);
  c.exploration_initial_eps = 0.5;
  c.exploration_final_eps = 0.5;
  EXPECT_EQ(dqn_exploration_rate(c, 0.03), 0.5);
  // Increasing schedules are allowed too (SB3 does not forbid them).
  c.exploration_initial_eps = 0.0;
  c.exploration_final_eps = 0.2;
  c.exploration_fraction = 1.0;
  EXPECT_DOUBLE_EQ(dqn_exploration_rate(c, 0.25), 0.05);
  EXPECT_DOUBLE_EQ(dqn_exploration_rate(c, 1.0), 0.2);
}

TEST(DqnExploration, FractionZeroIsFinalEpsilonThroughout) {
  DqnConfig c;
  c.exploration_fraction = 0.0;
  c.exploration_final_eps = 0.07;
  for (double p : {0.0, 1e-9, 0.5, 1.0}) {
    const double eps = dqn_exploration_rate(c, p);
    EXPECT_FALSE(std::isnan(eps)) << "progress " << p;  // no 0 / 0
    EXPECT_EQ(eps, 0.07) << "progress " << p;
  }
}

// ---- Presets and settings --------------------------------------------------------

TEST(DqnPresets, ZooHasTheRlZooAcrobotHyperparameters) {
  const DqnConfig z = dqn_preset("zoo");
  const DqnConfig d;  // SB3 defaults for everything the zoo does not set
  EXPECT_EQ(z.total_timesteps, 100'000);
  EXPECT_EQ(z.learning_rate, 6.3e-4);
  EXPECT_EQ(z.batch_size, 128);
  EXPECT_EQ(z.buffer_size, 50'000);
  EXPECT_EQ(z.learning_starts, 0);
  EXPECT_EQ(z.gamma, 0.99);
  EXPECT_EQ(z.target_update_interval, 250);
  EXPECT_EQ(z.train_freq, 4);
  EXPECT_EQ(z.gradient_steps, -1);
  EXPECT_EQ(z.exploration_fraction, 0.12);
  EXPECT_EQ(z.exploration_final_eps, 0.1);
  EXPECT_EQ(z.net_arch, (std::vector<std::int64_t>{256, 256}));
  EXPECT_EQ(z.exploration_initial_eps, d.exploration_initial_eps);
  EXPECT_EQ(z.tau, d.tau);
  EXPECT_EQ(z.max_grad_norm, d.max_grad_norm);
  EXPECT_EQ(z.n_envs, 1);
  EXPECT_EQ(z.loss, "huber");
}

TEST(DqnPresets, PaperIsSb3DefaultsWithItsBudget) {
  DqnConfig p = dqn_preset("paper");
  EXPECT_EQ(p.total_timesteps, 200'000);
  // SB3 1.2 DQN defaults, spelled out (not only "equal to DqnConfig{}").
  EXPECT_EQ(p.learning_rate, 1e-4);
  EXPECT_EQ(p.buffer_size, 1'000'000);
  EXPECT_EQ(p.learning_starts, 50'000);
  EXPECT_EQ(p.batch_size, 32);
  EXPECT_EQ(p.tau, 1.0);
  EXPECT_EQ(p.gamma, 0.99);
  EXPECT_EQ(p.train_freq, 4);
  EXPECT_EQ(p.gradient_steps, 1);
  EXPECT_EQ(p.target_update_interval, 10'000);
  EXPECT_EQ(p.exploration_fraction, 0.1);
  EXPECT_EQ(p.exploration_initial_eps, 1.0);
  EXPECT_EQ(p.exploration_final_eps, 0.05);
  EXPECT_EQ(p.max_grad_norm, 10.0);
  EXPECT_EQ(p.net_arch, (std::vector<std::int64_t>{64, 64}));
  EXPECT_EQ(p.loss, "huber");
  // And nothing else differs from the struct defaults.
  p.total_timesteps = DqnConfig{}.total_timesteps;
  EXPECT_EQ(DqnConfig::schema().to_toml(p), DqnConfig::schema().to_toml(DqnConfig{}));
}

TEST(DqnPresets, UnknownPresetListsTheKnownOnes) {
  expect_error<std::invalid_argument>([] { dqn_preset("nope"); },
                                      {"unknown dqn preset 'nope'", "known presets:", "paper", "zoo"});
}

class DqnSettingsTest : public TempDirTest {
 protected:
  // Writes `text` to settings.toml and returns its path.
  std::string write_toml(const std::string& text) {
    const auto path = file("settings.toml");
    std::ofstream(path) << text;
    return path.string();
  }
  static void apply_override(DqnConfig& c, const std::string& text) {
    DqnConfig::schema().apply(c, {parse_setting_override(text)});
  }
};

TEST_F(DqnSettingsTest, UnknownKeyNamesItAndListsTheKnownOnes) {
  DqnConfig c;
  expect_error<std::invalid_argument>([&] { apply_override(c, "foo=1"); },
                                      {"command line", "unknown dqn setting 'foo'", "known settings:",
                                       "learning_rate", "net_arch", "gradient_steps", "eval_episodes"});
  const std::string path = write_toml("gamma = 0.9\n\nlearnin_rate = 0.1\n");
  expect_error<std::invalid_argument>([&] { DqnConfig::schema().apply(c, read_settings_file(path)); },
                                      {path + ":3", "'learnin_rate'", "known settings:", "learning_rate"});
}

TEST_F(DqnSettingsTest, OutOfRangeNamesKeyValueBoundsAndLine) {
  DqnConfig c;
  const std::string path = write_toml("# comment\nbatch_size = 64\ngamma = 2\n");
  expect_error<std::invalid_argument>([&] { DqnConfig::schema().apply(c, read_settings_file(path)); },
                                      {path + ":3", "gamma = 2", "must be in [0.0, 1.0]"});
  expect_error<std::invalid_argument>([&] { apply_override(c, "gamma=1.5"); },
                                      {"command line", "gamma = 1.5", "[0.0, 1.0]"});
  expect_error<std::invalid_argument>([&] { apply_override(c, "batch_size=0"); },
                                      {"batch_size = 0", "[1, 1048576]"});
  expect_error<std::invalid_argument>([&] { apply_override(c, "gradient_steps=-2"); },
                                      {"gradient_steps = -2", "[-1, "});
  expect_error<std::invalid_argument>([&] { apply_override(c, "learning_rate=-1e-3"); },
                                      {"learning_rate = -0.001", "[0.0, 1.0]"});
  expect_error<std::invalid_argument>([&] { apply_override(c, "exploration_final_eps=nan"); },
                                      {"exploration_final_eps = nan"});
  EXPECT_EQ(c.gamma, 0.99);      // a failed setting leaves its value alone
  EXPECT_EQ(c.batch_size, 64);   // the file's entries before the bad one were applied, in order
}

TEST_F(DqnSettingsTest, WrongTypesAreRejected) {
  DqnConfig c;
  expect_error<std::invalid_argument>([&] { apply_override(c, "batch_size=1.5"); },
                                      {"batch_size = 1.5", "must be an integer"});
  expect_error<std::invalid_argument>([&] { apply_override(c, "batch_size=\"big\""); },
                                      {"batch_size = \"big\"", "must be an integer"});
  expect_error<std::invalid_argument>([&] { apply_override(c, "learning_rate=fast"); },
                                      {"learning_rate = \"fast\"", "must be a number"});
  expect_error<std::invalid_argument>([&] { apply_override(c, "loss=l1"); },
                                      {"loss = \"l1\"", "must be one of huber, mse"});
  expect_error<std::invalid_argument>([&] { apply_override(c, "loss=3"); }, {"loss = 3", "must be one of"});
  expect_error<std::invalid_argument>([&] { apply_override(c, "net_arch=64"); },
                                      {"net_arch = 64", "non-empty list of integers"});
  expect_error<std::invalid_argument>([&] { apply_override(c, "net_arch=[64, 1.5]"); },
                                      {"net_arch", "list of integers"});
  const std::string path = write_toml("total_timesteps = 1000\ntrain_freq = true\n");
  expect_error<std::invalid_argument>([&] { DqnConfig::schema().apply(c, read_settings_file(path)); },
                                      {path + ":2", "train_freq = true", "must be an integer"});
  // An integer is a fine real.
  apply_override(c, "learning_rate=1");
  EXPECT_EQ(c.learning_rate, 1.0);
}

TEST_F(DqnSettingsTest, NetArchMustBeANonEmptyListOfPositiveWidths) {
  DqnConfig c;
  expect_error<std::invalid_argument>([&] { apply_override(c, "net_arch=[]"); },
                                      {"net_arch = []", "non-empty list"});
  expect_error<std::invalid_argument>([&] { apply_override(c, "net_arch=[64, 0]"); },
                                      {"net_arch = [64, 0]", "entries must be in [1, 65536]"});
  const std::string path = write_toml("net_arch = []\n");
  expect_error<std::invalid_argument>([&] { DqnConfig::schema().apply(c, read_settings_file(path)); },
                                      {path + ":1", "net_arch = []", "non-empty"});
  EXPECT_EQ(c.net_arch, (std::vector<std::int64_t>{64, 64}));
  apply_override(c, "net_arch=[32]");
  EXPECT_EQ(c.net_arch, (std::vector<std::int64_t>{32}));
}

TEST_F(DqnSettingsTest, SyntaxErrorsNameFileAndLine) {
  const std::string path = write_toml("gamma = 0.9\nbatch_size = = 3\n");
  expect_error<std::runtime_error>([&] { read_settings_file(path); }, {path + ":2"});
  expect_error<std::invalid_argument>([] { parse_setting_override("gamma"); }, {"'gamma'", "key=value"});
}

TEST_F(DqnSettingsTest, ToTomlRoundTripsEveryValueExactly) {
  DqnConfig c = dqn_preset("zoo");
  c.learning_rate = 1.0 / 3.0;  // needs all 17 digits
  c.tau = 0.005;
  c.loss = "mse";
  c.net_arch = {7, 11, 13};
  const std::string toml = DqnConfig::schema().to_toml(c);
  DqnConfig back;
  DqnConfig::schema().apply(back, read_settings_file(write_toml(toml)));
  EXPECT_EQ(DqnConfig::schema().to_toml(back), toml);
  EXPECT_EQ(back.learning_rate, c.learning_rate);
  EXPECT_EQ(back.net_arch, c.net_arch);
  EXPECT_EQ(back.gradient_steps, -1);
  EXPECT_EQ(back.loss, "mse");
}

// ---- train_step against a hand computation ----------------------------------------

// A 2 -> 2 -> 2 net (one hidden ReLU layer) with known weights.
struct TinyNet {
  double w0[2][2], b0[2], w1[2][2], b1[2];

  void store(Mlp<float>& net) const {
    for (int r = 0; r < 2; ++r) {
      for (int c = 0; c < 2; ++c) {
        net.weight(0)(r, c) = static_cast<float>(w0[r][c]);
        net.weight(1)(r, c) = static_cast<float>(w1[r][c]);
      }
      net.bias(0)(r) = static_cast<float>(b0[r]);
      net.bias(1)(r) = static_cast<float>(b1[r]);
    }
  }
  std::array<double, 2> q(double x0, double x1) const {
    const double h0 = std::max(0.0, w0[0][0] * x0 + w0[0][1] * x1 + b0[0]);
    const double h1 = std::max(0.0, w0[1][0] * x0 + w0[1][1] * x1 + b0[1]);
    return {w1[0][0] * h0 + w1[0][1] * h1 + b1[0], w1[1][0] * h0 + w1[1][1] * h1 + b1[1]};
  }
};

// The online net: Q(s) = [h0 + 0.5 h1, -h0 + 2 h1 + 0.3], h = relu([s0 - s1 + 0.1, 0.5 s0 + 2 s1 - 0.2]).
constexpr TinyNet kOnline{{{1, -1}, {0.5, 2}}, {0.1, -0.2}, {{1, 0.5}, {-1, 2}}, {0.0, 0.3}};
// The target net: Q_target(s') = [relu(2 s'0) + 0.25, relu(s'1) - 0.5].
constexpr TinyNet kTarget{{{2, 0}, {0, 1}}, {0, 0}, {{1, 0}, {0, 1}}, {0.25, -0.5}};

struct Sample {
  double s0, s1;
  int action;
  double reward;
  double n0, n1;  // s'
  bool terminated;
};

DqnConfig hand_config(const std::string& loss) {
  DqnConfig c;
  c.net_arch = {2};
  c.gamma = 0.9;
  c.learning_rate = 1e-3;
  c.loss = loss;
  c.max_grad_norm = 1e9;
  return c;
}

// An agent whose target net is kTarget and online net kOnline.
DqnAgent hand_agent(const DqnConfig& c) {
  DqnAgent agent(c, 2, 2, 123);
  kTarget.store(agent.q_network());
  agent.update_target();  // tau = 1: copy
  kOnline.store(agent.q_network());
  return agent;
}

Minibatch make_batch(const std::vector<Sample>& samples) {
  const auto b = static_cast<Eigen::Index>(samples.size());
  Minibatch m;
  m.obs.resize(2, b);
  m.next_obs.resize(2, b);
  m.discrete_actions.resize(1, b);
  m.rewards.resize(b);
  m.terminated.resize(b);
  for (Eigen::Index j = 0; j < b; ++j) {
    const Sample& s = samples[static_cast<std::size_t>(j)];
    m.obs.col(j) << static_cast<float>(s.s0), static_cast<float>(s.s1);
    m.next_obs.col(j) << static_cast<float>(s.n0), static_cast<float>(s.n1);
    m.discrete_actions(j) = s.action;
    m.rewards(j) = static_cast<float>(s.reward);
    m.terminated(j) = s.terminated ? 1.0f : 0.0f;
  }
  return m;
}

// The TD error Q(s, a) - (r + gamma (1 - terminated) max_a' Q_target(s', a')).
double td_error(const Sample& s, double gamma) {
  const auto next = kTarget.q(s.n0, s.n1);
  const double target = s.reward + (s.terminated ? 0.0 : gamma * std::max(next[0], next[1]));
  return kOnline.q(s.s0, s.s1)[static_cast<std::size_t>(s.action)] - target;
}

// Samples chosen so that the usual DQN mistakes give other numbers. At
// s' = (0.5, 0.4): h_target = (1, 0.4), Q_target = (1.25, -0.1), max 1.25 at
// action 0; the online net there has h = (0.2, 0.85), Q = (0.625, 1.8),
// argmax 1 (so double DQN, or bootstrapping from the online net, differs).
// 1) s = (1, 0): h = (1.1, 0.3), Q = (1.25, -0.2); a = 0, r = -1:
//    y = -1 + 0.9 * 1.25 = 0.125, d = Q(s, 0) - y = 1.125.
const Sample kBootstrapped{1, 0, 0, -1, 0.5, 0.4, false};
// 2) The same transition, terminated: y = r = -1, d = 2.25.
const Sample kTerminal{1, 0, 0, -1, 0.5, 0.4, true};
// 3) s = (0, 0.5): h = (0, 0.8), Q = (0.4, 1.9); a = 1, r = 0 (the taken
//    action is not the target's argmax, so Q_target(s', a) would differ):
//    y = 0.9 * 1.25 = 1.125, d = 1.9 - 1.125 = 0.775.
const Sample kSecondAction{0, 0.5, 1, 0, 0.5, 0.4, false};

TEST(DqnTrainStep, HandComputedSamplesMatchTheFormula) {
  // The hand computations in the comments above, checked against the helpers.
  EXPECT_NEAR(td_error(kBootstrapped, 0.9), 1.125, 1e-12);
  EXPECT_NEAR(td_error(kTerminal, 0.9), 2.25, 1e-12);
  EXPECT_NEAR(td_error(kSecondAction, 0.9), 0.775, 1e-12);
}

TEST(DqnTrainStep, MseLossUsesTheTargetNetMaxAndTerminatedZeroesTheBootstrap) {
  for (const Sample& s : {kBootstrapped, kTerminal, kSecondAction}) {
    DqnAgent agent = hand_agent(hand_config("mse"));
    const double d = td_error(s, 0.9);
    EXPECT_NEAR(agent.train_step(make_batch({s})), d * d, 1e-6 * d * d) << "action " << s.action;
  }
  DqnAgent agent = hand_agent(hand_config("mse"));
  const double d1 = 1.125, d2 = 2.25, d3 = 0.775;
  EXPECT_NEAR(agent.train_step(make_batch({kBootstrapped, kTerminal, kSecondAction})),
              (d1 * d1 + d2 * d2 + d3 * d3) / 3, 1e-6);
}

TEST(DqnTrainStep, HuberLossIsSmoothL1OfTheTdError) {
  DqnAgent agent = hand_agent(hand_config("huber"));
  // |d| = 1.125 and 2.25 are in the linear part, 0.775 in the quadratic one.
  const double expected = ((1.125 - 0.5) + (2.25 - 0.5) + 0.5 * 0.775 * 0.775) / 3;
  EXPECT_NEAR(agent.train_step(make_batch({kBootstrapped, kTerminal, kSecondAction})), expected, 1e-6);
}

TEST(DqnTrainStep, GradientFlowsOnlyIntoTheTakenActionAndTheTargetStays) {
  DqnAgent agent = hand_agent(hand_config("mse"));
  const Mlp<float> before = agent.q_network();
  const Eigen::VectorXf target_before = agent.target_network().parameters();
  agent.train_step(make_batch({kBootstrapped, kTerminal}));  // both take action 0, d > 0
  const Mlp<float>& after = agent.q_network();
  // Output row 1 (action 1, not taken) keeps its weights and bias exactly.
  EXPECT_EQ(after.bias(1)(1), before.bias(1)(1));
  EXPECT_EQ(after.weight(1).row(1), before.weight(1).row(1));
  // Adam's first step moves each parameter by lr * g / (|g| + eps), i.e. by
  // -lr * sign(g) here; d > 0, so Q(s, 0) is pushed down.
  const float lr = 1e-3f;
  EXPECT_NEAR(after.bias(1)(0), before.bias(1)(0) - lr, 3e-7);
  EXPECT_NEAR(after.weight(1)(0, 0), before.weight(1)(0, 0) - lr, 3e-7);  // h0 = 1.1 > 0
  EXPECT_NEAR(after.weight(1)(0, 1), before.weight(1)(0, 1) - lr, 3e-7);  // h1 = 0.3 > 0
  // Input weight w0[r][1] multiplies s1 = 0: zero gradient, no move.
  EXPECT_EQ(after.weight(0)(0, 1), before.weight(0)(0, 1));
  EXPECT_EQ(after.weight(0)(1, 1), before.weight(0)(1, 1));
  EXPECT_EQ(agent.optimizer().step_count(), 1);
  EXPECT_EQ(agent.target_network().parameters(), target_before);
}

TEST(DqnTrainStep, TruncatedTransitionsFromTheBufferBootstrap) {
  // Through the replay buffer: a time-limit truncation (terminated 0,
  // truncated 1) bootstraps like any other transition.
  ReplayBuffer buffer(ReplaySpec{.capacity = 4, .obs_dim = 2});
  const float obs[2] = {1, 0}, next[2] = {0.5f, 0.4f};
  buffer.add({.obs = obs, .next_obs = next, .discrete_action = 0, .reward = -1, .terminated = false, .truncated = true});
  RandomStream rng(1);
  Minibatch m;
  buffer.sample(1, rng, m);
  EXPECT_EQ(m.terminated(0), 0.0f);
  DqnAgent agent = hand_agent(hand_config("mse"));
  EXPECT_NEAR(agent.train_step(m), 1.125 * 1.125, 1e-6);

  ReplayBuffer terminal(ReplaySpec{.capacity = 4, .obs_dim = 2});
  terminal.add({.obs = obs, .next_obs = next, .discrete_action = 0, .reward = -1, .terminated = true, .truncated = true});
  terminal.sample(1, rng, m);
  EXPECT_EQ(m.terminated(0), 1.0f);
  DqnAgent agent2 = hand_agent(hand_config("mse"));
  EXPECT_NEAR(agent2.train_step(m), 2.25 * 2.25, 1e-5);
}

TEST(DqnAgentTest, TargetUpdateIsPolyakWithTau) {
  DqnConfig c = hand_config("mse");
  c.tau = 0.25;
  DqnAgent agent(c, 2, 2, 5);
  kTarget.store(agent.q_network());
  agent.update_target();  // 0.25 * target-weights + 0.75 * init
  DqnAgent init(c, 2, 2, 5);
  const Eigen::VectorXf expected =
      0.25f * agent.q_network().parameters() + 0.75f * init.target_network().parameters();
  EXPECT_TRUE(agent.target_network().parameters().isApprox(expected, 1e-6f));
  EXPECT_NE(agent.target_network().parameters(), agent.q_network().parameters());
}

TEST(DqnAgentTest, GreedyActionsTakeTheArgmaxLowestIndexOnTies) {
  DqnAgent agent = hand_agent(hand_config("mse"));
  // Feature-major: obs[k * n + i]. Q(1, 0) = (1.25, -0.2) -> 0; Q(0, 0.5) =
  // (0.4, 1.9) -> 1; Q(-1, -1) = relu(0.1, -1.7) -> h = (0.1, 0) -> (0.1, 0.2) -> 1.
  const float obs[] = {1, 0, -1, 0, 0.5f, -1};
  std::int32_t actions[3] = {-1, -1, -1};
  agent.greedy_actions(obs, 3, actions);
  EXPECT_EQ(actions[0], 0);
  EXPECT_EQ(actions[1], 1);
  EXPECT_EQ(actions[2], 1);
  // All-zero network: every Q equal, action 0.
  agent.q_network().parameters().setZero();
  agent.greedy_actions(obs, 3, actions);
  EXPECT_EQ(actions[0], 0);
  EXPECT_EQ(actions[1], 0);
  EXPECT_EQ(actions[2], 0);
}

// ---- Training runs ----------------------------------------------------------------

const Task& acrobot() {
  static const Task task = task_by_name("acrobot");
  return task;
}

// 64 env steps on 2 envs, 4 vector steps (8 env steps) per collection phase.
DqnConfig tiny_config() {
  DqnConfig c;
  c.total_timesteps = 64;
  c.n_envs = 2;
  c.train_freq = 4;
  c.gradient_steps = -1;
  c.learning_starts = 0;
  c.batch_size = 8;
  c.buffer_size = 1000;
  c.net_arch = {8};
  c.target_update_interval = 8;
  c.eval_freq = 0;
  c.eval_episodes = 2;
  return c;
}

struct UpdateCase {
  std::int64_t gradient_steps;
  std::int64_t learning_starts;
  std::int64_t expected_updates;
};

void PrintTo(const UpdateCase& u, std::ostream* os) {
  *os << "gradient_steps " << u.gradient_steps << ", learning_starts " << u.learning_starts << " -> "
      << u.expected_updates << " updates";
}

class DqnGradientSteps : public ::testing::TestWithParam<UpdateCase> {};

// SB3 trains after every collection phase once num_timesteps > learning_starts
// (strictly), gradient_steps times, or with -1 as many times as env steps were
// collected (vector steps x n_envs). Phases end at 8, 16, ..., 64 steps.
TEST_P(DqnGradientSteps, CountsAsSb3) {
  const UpdateCase u = GetParam();
  DqnConfig c = tiny_config();
  c.gradient_steps = u.gradient_steps;
  c.learning_starts = u.learning_starts;
  const DqnRun run = train_dqn(c, acrobot(), 3);
  EXPECT_EQ(run.curves.steps, 64);
  EXPECT_EQ(run.curves.updates, u.expected_updates);
  EXPECT_EQ(run.agent->optimizer().step_count(), u.expected_updates);  // the steps were really taken
  EXPECT_EQ(run.buffer->size(), 64u);
  if (u.expected_updates == 0) {  // learning_starts respected: the net is still its initialisation
    const DqnAgent fresh(c, acrobot().obs_dim(), 3, 3);
    EXPECT_EQ(run.agent->q_network().parameters(), fresh.q_network().parameters());
  }
}

INSTANTIATE_TEST_SUITE_P(
    Cases, DqnGradientSteps,
    ::testing::Values(UpdateCase{-1, 0, 64},    // 8 phases x 8 collected steps
                      UpdateCase{-1, 16, 48},   // the phase ending at 16 does not train (16 > 16 is false)
                      UpdateCase{-1, 15, 56},   // ... but with learning_starts 15 it does
                      UpdateCase{1, 0, 8},      // one per phase
                      UpdateCase{3, 40, 9},     // phases ending at 48, 56, 64
                      UpdateCase{2, 63, 2},     // only the last phase
                      UpdateCase{-1, 64, 0},    // learning_starts = total: never
                      UpdateCase{1, 1000, 0}),  // learning_starts past the run
    [](const auto& info) {
      return "gs" + std::string(info.param.gradient_steps < 0 ? "m1" : std::to_string(info.param.gradient_steps)) +
             "_ls" + std::to_string(info.param.learning_starts);
    });

TEST(DqnTraining, GradientStepsMinusOneUsesTheShortLastPhase) {
  // 60 steps: phases of 8 env steps end at 8..56, then a last phase of 2
  // vector steps (4 env steps) at the budget: 7 x 8 + 4.
  DqnConfig c = tiny_config();
  c.total_timesteps = 60;
  const DqnRun run = train_dqn(c, acrobot(), 3);
  EXPECT_EQ(run.curves.steps, 60);
  EXPECT_EQ(run.curves.updates, 60);
  c.gradient_steps = 1;
  EXPECT_EQ(train_dqn(c, acrobot(), 3).curves.updates, 8);
}

TEST(DqnTraining, TargetUpdatesEveryIntervalOverNEnvsCalls) {
  // target_update_interval 24 with 2 envs: every 12 vector steps (SB3 2.x:
  // max(interval // n_envs, 1)), i.e. at the end of phases 3 and 6 (after
  // their collection, before their training). So at the end of a 64-step run
  // the target holds the online net as it was after phase 5's training: the
  // final online net of the same run stopped at 40 steps. A constant epsilon
  // (fraction 0) keeps both runs identical up to there.
  DqnConfig c = tiny_config();
  c.exploration_fraction = 0;
  c.target_update_interval = 24;
  const DqnRun full = train_dqn(c, acrobot(), 9);
  c.total_timesteps = 40;
  const DqnRun part = train_dqn(c, acrobot(), 9);
  EXPECT_EQ(full.agent->target_network().parameters(), part.agent->q_network().parameters());
  EXPECT_NE(full.agent->target_network().parameters(), full.agent->q_network().parameters());

  // An interval longer than the run never updates: the target is the initialisation.
  c.total_timesteps = 64;
  c.target_update_interval = 1000;
  const DqnRun never = train_dqn(c, acrobot(), 9);
  const DqnAgent fresh(c, acrobot().obs_dim(), 3, 9);
  EXPECT_EQ(never.agent->target_network().parameters(), fresh.q_network().parameters());
  EXPECT_GT(never.curves.updates, 0);
}

TEST(DqnTraining, EvaluatesEveryEvalFreqStepsAndAtTheEnd) {
  DqnConfig c = tiny_config();
  c.n_envs = 4;
  c.total_timesteps = 50;  // 13 vector steps (52 env steps, the last one passes the budget)
  c.eval_freq = 10;
  c.eval_episodes = 3;
  const DqnRun run = train_dqn(c, acrobot(), 4);
  std::vector<std::int64_t> steps;
  for (const auto& e : run.curves.evals) {
    steps.push_back(e.step);
    EXPECT_EQ(e.returns.size(), 3u);
  }
  EXPECT_EQ(steps, (std::vector<std::int64_t>{12, 20, 32, 40, 52}));
  EXPECT_EQ(run.curves.steps, 52);
}

TEST(DqnTraining, FinalEvaluationIsOfTheFinalNetwork) {
  // The runs end on an eval_freq multiple, after which their last phase
  // still trains (4 gradient steps); the final evaluation must be of the
  // network after them, the one the run returns and a run file stores. Those
  // 4 steps change the greedy returns of these runs (seed 2: -117 -113 -170
  // before, -101 -106 -114 after, when written), so an evaluation taken
  // before them shows.
  DqnConfig c = dqn_preset("zoo");
  c.total_timesteps = 4000;
  c.eval_freq = 4000;
  c.net_arch = {16, 16};
  c.batch_size = 32;
  c.eval_episodes = 3;
  for (const std::uint64_t seed : {2, 6}) {
    const DqnRun run = train_dqn(c, acrobot(), seed);
    ASSERT_EQ(run.curves.evals.size(), 1u);
    EXPECT_EQ(run.curves.evals.back().step, 4000);
    // Evaluation k is seeded with stream_key(seed, 0, kEvalSeedDomain = 13) + k (src/agents/dqn.cpp).
    EXPECT_EQ(run.curves.evals.back().returns,
              evaluate_dqn(run.agent->q_network(), acrobot(), 3, stream_key(seed, 0, 13) + 0))
        << "seed " << seed;
  }
}

// Replays the buffer of a run without wrap-around (slot t * n + i is vector
// step t of env i) and checks it against the environment's semantics and the
// recorded learning curve.
TEST(DqnTraining, TruncationsKeepTheFinalObservationAndAreNotTerminal) {
  DqnConfig c = tiny_config();
  const std::size_t n = 16, steps_per_env = 1100;
  c.n_envs = n;
  c.total_timesteps = static_cast<std::int64_t>(n * steps_per_env);
  c.learning_starts = c.total_timesteps;  // uniform random actions, no training: fast
  c.buffer_size = c.total_timesteps;
  const DqnRun run = train_dqn(c, acrobot(), 21);
  const ReplayBuffer& b = *run.buffer;
  ASSERT_EQ(b.size(), n * steps_per_env);
  const std::size_t d = 6;
  const auto obs = [&](std::size_t slot, std::size_t k) { return b.obs()[slot * d + k]; };
  const auto next = [&](std::size_t slot, std::size_t k) { return b.next_obs()[slot * d + k]; };
  // -cos(t1) - cos(t1 + t2) of an observation (cos t1, sin t1, cos t2, sin t2, ...).
  const auto height = [&](auto get, std::size_t slot) {
    const float c1 = get(slot, 0), s1 = get(slot, 1), c2 = get(slot, 2), s2 = get(slot, 3);
    return -c1 - (c1 * c2 - s1 * s2);
  };

  std::vector<EpisodeRecord> expected;
  std::vector<std::int64_t> length(n, 0);
  std::vector<double> ret(n, 0.0);
  std::size_t truncations = 0, terminations = 0;
  for (std::size_t t = 0; t < steps_per_env; ++t)
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t slot = t * n + i;
      ++length[i];
      ret[i] += b.rewards()[slot];
      const bool terminated = b.terminated()[slot] != 0, truncated = b.truncated()[slot] != 0;
      EXPECT_EQ(b.rewards()[slot], terminated ? 0.0f : -1.0f) << "slot " << slot;
      EXPECT_EQ(truncated, length[i] == 500) << "slot " << slot;  // Acrobot's time limit
      if (terminated) EXPECT_GT(height(next, slot), 1.0f - 1e-4f) << "slot " << slot;
      else EXPECT_LE(height(next, slot), 1.0f + 1e-4f) << "slot " << slot;
      if (t + 1 == steps_per_env) continue;
      const std::size_t following = slot + n;  // the same env's next transition
      bool continues = true;
      for (std::size_t k = 0; k < d; ++k) continues &= next(slot, k) == obs(following, k);
      if (terminated || truncated) {
        // s' is the episode's final observation, not the reset one that starts the next transition.
        EXPECT_FALSE(continues) << "slot " << slot << ": next_obs is the reset observation";
        // A reset state: |theta|, |dtheta| <= 0.1.
        EXPECT_GT(obs(following, 0), std::cos(0.1f) - 1e-6f);
        EXPECT_LE(std::abs(obs(following, 4)), 0.1f + 1e-6f);
        EXPECT_LE(std::abs(obs(following, 5)), 0.1f + 1e-6f);
      } else {
        EXPECT_TRUE(continues) << "slot " << slot << ": s' of a running episode is the next s";
      }
      if (terminated || truncated) {
        expected.push_back({ret[i], length[i], static_cast<std::int64_t>((t + 1) * n), 0.0});
        truncations += truncated && !terminated;
        terminations += terminated;
        length[i] = 0;
        ret[i] = 0;
      }
    }
  // The last vector step's episodes are recorded too.
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t slot = (steps_per_env - 1) * n + i;
    if (b.terminated()[slot] || b.truncated()[slot])
      expected.push_back({ret[i], length[i], c.total_timesteps, 0.0});
  }
  EXPECT_GT(truncations, 0u) << "no truncated episode: the test checks nothing";
  EXPECT_GT(terminations, 0u) << "no terminated episode: the test checks nothing";

  const auto& episodes = run.curves.episodes;
  ASSERT_EQ(episodes.size(), expected.size());
  std::int64_t total_length = 0;
  for (std::size_t e = 0; e < episodes.size(); ++e) {
    EXPECT_EQ(episodes[e].episode_return, expected[e].episode_return) << "episode " << e;
    EXPECT_EQ(episodes[e].length, expected[e].length) << "episode " << e;
    EXPECT_EQ(episodes[e].end_step, expected[e].end_step) << "episode " << e;
    if (e > 0) {
      EXPECT_GE(episodes[e].end_step, episodes[e - 1].end_step);
      EXPECT_GE(episodes[e].wall_time, episodes[e - 1].wall_time);
    }
    total_length += episodes[e].length;
  }
  EXPECT_LE(total_length, run.curves.steps);
  EXPECT_EQ(run.curves.steps, c.total_timesteps);
}

// ---- Determinism ---------------------------------------------------------------------

bool same_bits(const Eigen::VectorXf& a, const Eigen::VectorXf& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), sizeof(float) * a.size()) == 0;
}

template <class T>
bool same_bits(std::span<const T> a, std::span<const T> b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), sizeof(T) * a.size()) == 0;
}

// Everything a run produced, compared exactly (wall times excepted).
void expect_identical(const DqnRun& a, const DqnRun& b) {
  EXPECT_TRUE(same_bits(a.agent->q_network().parameters(), b.agent->q_network().parameters()));
  EXPECT_TRUE(same_bits(a.agent->target_network().parameters(), b.agent->target_network().parameters()));
  EXPECT_TRUE(same_bits(a.agent->optimizer().first_moment(), b.agent->optimizer().first_moment()));
  EXPECT_TRUE(same_bits(a.agent->optimizer().second_moment(), b.agent->optimizer().second_moment()));
  EXPECT_EQ(a.curves.steps, b.curves.steps);
  EXPECT_EQ(a.curves.updates, b.curves.updates);
  ASSERT_EQ(a.curves.episodes.size(), b.curves.episodes.size());
  for (std::size_t e = 0; e < a.curves.episodes.size(); ++e) {
    EXPECT_EQ(a.curves.episodes[e].episode_return, b.curves.episodes[e].episode_return) << "episode " << e;
    EXPECT_EQ(a.curves.episodes[e].length, b.curves.episodes[e].length) << "episode " << e;
    EXPECT_EQ(a.curves.episodes[e].end_step, b.curves.episodes[e].end_step) << "episode " << e;
  }
  ASSERT_EQ(a.curves.evals.size(), b.curves.evals.size());
  for (std::size_t e = 0; e < a.curves.evals.size(); ++e) {
    EXPECT_EQ(a.curves.evals[e].step, b.curves.evals[e].step);
    EXPECT_EQ(a.curves.evals[e].returns, b.curves.evals[e].returns) << "evaluation " << e;
  }
  const ReplayBuffer &x = *a.buffer, &y = *b.buffer;
  ASSERT_EQ(x.size(), y.size());
  EXPECT_EQ(x.position(), y.position());
  EXPECT_TRUE(same_bits(x.obs(), y.obs()));
  EXPECT_TRUE(same_bits(x.next_obs(), y.next_obs()));
  EXPECT_TRUE(same_bits(x.discrete_actions(), y.discrete_actions()));
  EXPECT_TRUE(same_bits(x.rewards(), y.rewards()));
  EXPECT_TRUE(same_bits(x.terminated(), y.terminated()));
  EXPECT_TRUE(same_bits(x.truncated(), y.truncated()));
}

// A run with episodes ending, evaluations during training and training under way.
DqnConfig small_config() {
  DqnConfig c = tiny_config();
  c.n_envs = 4;
  c.total_timesteps = 4 * 600;
  c.learning_starts = 400;
  c.gradient_steps = 1;
  c.batch_size = 16;
  c.buffer_size = 1500;  // wraps around
  c.target_update_interval = 100;
  c.eval_freq = 1000;
  c.eval_episodes = 2;
  c.net_arch = {16, 16};
  return c;
}

TEST(DqnDeterminism, SameConfigAndSeedGiveIdenticalRuns) {
  const DqnConfig c = small_config();
  const DqnRun a = train_dqn(c, acrobot(), 17);
  const DqnRun b = train_dqn(c, acrobot(), 17);
  ASSERT_FALSE(a.curves.episodes.empty());
  ASSERT_EQ(a.curves.evals.size(), 3u);  // at 1000, 2000 and the end
  EXPECT_TRUE(a.buffer->full());
  expect_identical(a, b);
}

TEST(DqnDeterminism, AnotherSeedGivesAnotherRun) {
  const DqnConfig c = small_config();
  const DqnRun a = train_dqn(c, acrobot(), 17);
  const DqnRun b = train_dqn(c, acrobot(), 18);
  EXPECT_FALSE(same_bits(a.agent->q_network().parameters(), b.agent->q_network().parameters()));
  EXPECT_FALSE(same_bits(a.buffer->obs(), b.buffer->obs()));
  EXPECT_FALSE(same_bits(a.buffer->discrete_actions(), b.buffer->discrete_actions()));
  // The initial networks already differ.
  EXPECT_FALSE(same_bits(DqnAgent(c, 6, 3, 17).q_network().parameters(), DqnAgent(c, 6, 3, 18).q_network().parameters()));
}

TEST(DqnDeterminism, OneAndTwoThreadsGiveBitIdenticalRuns) {
  // 2048 envs: two chunks of 1024 (kMinChunk in src/envs/acrobot.cpp), so with
  // two threads each thread steps half of the batch. 512 steps per env, past
  // Acrobot's 500-step limit, so every env finishes an episode.
  DqnConfig c;
  c.n_envs = 2048;
  c.total_timesteps = 2048 * 512;
  c.learning_starts = 2048 * 64;
  c.train_freq = 16;
  c.gradient_steps = 2;
  c.batch_size = 64;
  c.buffer_size = 100'000;
  c.target_update_interval = 2048 * 32;
  c.net_arch = {8};
  c.eval_freq = 2048 * 256;
  c.eval_episodes = 4;
  const auto run_with = [&](int threads) {
    ThreadCount scope(threads);
    if (threads_in_a_parallel_region() != threads) return DqnRun{};
    return train_dqn(c, acrobot(), 5);
  };
  const DqnRun one = run_with(1);
  const DqnRun two = run_with(2);
  if (!two.agent) GTEST_SKIP() << "OpenMP does not give this process two threads";
  ASSERT_TRUE(one.agent);
  EXPECT_GE(one.curves.episodes.size(), 2048u);
  EXPECT_EQ(one.curves.evals.size(), 2u);
  expect_identical(one, two);
}

// ---- Evaluation ------------------------------------------------------------------------

TEST(DqnEvaluate, GreedyBatchIsDeterministicAndChecksTheNet) {
  const DqnAgent agent(tiny_config(), 6, 3, 2);
  const auto a = evaluate_dqn(agent.q_network(), acrobot(), 5, 77);
  EXPECT_EQ(a, evaluate_dqn(agent.q_network(), acrobot(), 5, 77));
  ASSERT_EQ(a.size(), 5u);
  for (double r : a) {
    EXPECT_LE(r, 0.0);
    EXPECT_GE(r, -500.0);
    EXPECT_EQ(r, std::floor(r));  // -1 per step
  }
  expect_error<std::invalid_argument>([&] { evaluate_dqn(agent.q_network(), acrobot(), 0, 1); }, {"episodes"});
  const DqnAgent wrong(tiny_config(), 6, 2, 2);
  expect_error<std::invalid_argument>([&] { evaluate_dqn(wrong.q_network(), acrobot(), 3, 1); },
                                      {"does not fit task 'acrobot'", "3 actions"});
  expect_error<std::invalid_argument>(
      [&] { evaluate_dqn(agent.q_network(), task_by_name("pendulum"), 3, 1); }, {"dqn needs a discrete task"});
  expect_error<std::invalid_argument>([&] { train_dqn(tiny_config(), task_by_name("pendulum"), 1); },
                                      {"dqn needs a discrete task", "'pendulum'"});
  // Other discrete tasks work, with their own action counts.
  DqnConfig c = tiny_config();
  EXPECT_EQ(train_dqn(c, task_by_name("acrobot-expanded"), 1).agent->q_network().output_size(), 5);
}

}  // namespace
}  // namespace qshape
