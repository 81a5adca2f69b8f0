// Tests of DDPG and TD3 (src/agents/actor_critic.cpp) against Stable-Baselines3's
// semantics: the scaled-action map, gradients against finite differences, a
// hand-computed TD3 step, policy delay, noise, presets, the training loop,
// determinism, and the train/eval commands on actor-critic run files.
#include "qshape/agents/actor_critic.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <limits>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "qshape/io/run_file.hpp"
#include "qshape/core/settings.hpp"
#include "qshape/envs/task.hpp"
#include "test_support.hpp"

namespace qshape {
namespace {

using testing::expect_error;
using testing::TempDirTest;
using testing::ThreadCount;
using testing::threads_in_a_parallel_region;
using MatrixD = ActorCriticMatrix<double>;

Task pendulum() { return task_by_name("pendulum"); }
Task restricted() { return task_by_name("pendulum-restricted-rescale"); }
Task disjoint() { return task_by_name("pendulum-disjoint-rescale"); }

bool inside(const ActionSpace& space, double u) {
  for (const auto& in : space.intervals())
    if (u >= in.low && u <= in.high) return true;
  return false;
}

template <class T>
bool same_bits(std::span<const T> a, std::span<const T> b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size_bytes()) == 0;
}
template <class Vector>
bool same_bits(const Vector& a, const Vector& b) {
  return same_bits(std::span(a.data(), static_cast<std::size_t>(a.size())),
                   std::span(b.data(), static_cast<std::size_t>(b.size())));
}

MatrixD random_matrix(Eigen::Index rows, Eigen::Index cols, std::uint64_t seed, double low, double high) {
  RandomStream rng(stream_key(seed, 3));
  MatrixD m(rows, cols);
  for (Eigen::Index j = 0; j < cols; ++j)
    for (Eigen::Index i = 0; i < rows; ++i) m(i, j) = rng.next_uniform(low, high);
  return m;
}

// Small, fast settings for training-loop tests.
ActorCriticConfig tiny_config(const std::string& algo = "td3") {
  ActorCriticConfig c = actor_critic_defaults(algo);
  c.total_timesteps = 600;
  c.learning_starts = 200;
  c.buffer_size = 1000;
  c.batch_size = 16;
  c.train_freq = 1;
  c.train_freq_unit = "step";
  c.gradient_steps = 1;
  c.net_arch_actor = {8};
  c.net_arch_critic = {8};
  c.eval_freq = 0;
  c.eval_episodes = 2;
  return c;
}

// ---- The scaled-action map ----------------------------------------------------------

TEST(UnitActionMap, OneIntervalIsAffineWithExactEndpoints) {
  const UnitActionMap full(pendulum());
  EXPECT_EQ(full.torque(-1), -2.0);
  EXPECT_EQ(full.torque(1), 2.0);
  EXPECT_EQ(full.torque(0), 0.0);
  EXPECT_EQ(full.torque(0.25), 0.5);
  EXPECT_EQ(full.slope(), 2.0);
  const UnitActionMap half(restricted());  // [0, 2]
  EXPECT_EQ(half.torque(-1), 0.0);
  EXPECT_EQ(half.torque(1), 2.0);
  EXPECT_EQ(half.torque(0), 1.0);
  EXPECT_EQ(half.torque(-0.5), 0.5);
  EXPECT_EQ(half.slope(), 1.0);
  // Outside [-1, 1]: clamped first.
  EXPECT_EQ(full.torque(-7), -2.0);
  EXPECT_EQ(half.torque(3), 2.0);
}

TEST(UnitActionMap, DisjointSpaceIsTheConcatenatedLine) {
  const UnitActionMap map(disjoint());  // [-2, -1] U [1, 2], L = 2
  EXPECT_EQ(map.total_length(), 2.0);
  EXPECT_EQ(map.slope(), 1.0);
  EXPECT_EQ(map.torque(-1), -2.0);
  EXPECT_EQ(map.torque(1), 2.0);
  EXPECT_EQ(map.torque(-0.5), -1.5);
  EXPECT_EQ(map.torque(0.5), 1.5);
  EXPECT_EQ(map.torque(0), -1.0);  // where the pieces meet: the lower interval's top
  EXPECT_NEAR(map.torque(1e-9), 1.0, 1e-8);
  EXPECT_GE(map.torque(1e-9), 1.0);
  EXPECT_THROW(UnitActionMap(task_by_name("acrobot")), std::invalid_argument);
}

TEST(UnitActionMap, MonotoneAndInsideTheSpaceOnAFineGrid) {
  for (const Task& task : {pendulum(), restricted(), disjoint(),
                           Task{"three", EnvFamily::Pendulum, ActionSpace::continuous({{-2, -1.5}, {0, 0.5}, {1, 2}}),
                                ActionMapKind::Rescale}}) {
    const UnitActionMap map(task);
    double previous = -std::numeric_limits<double>::infinity();
    for (int i = 0; i <= 20000; ++i) {
      const double y = -1.0 + i / 10000.0;
      const double u = map.torque(y);
      EXPECT_TRUE(inside(task.action_space, u)) << task.name << ": y " << y << " -> " << u;
      EXPECT_GE(u, previous) << task.name << ": y " << y;
      previous = u;
      // Same slope on every piece.
      if (i > 0 && i < 20000) {
        const double h = 1e-7, up = map.torque(y + h), down = map.torque(y - h);
        const bool same_piece = std::abs(up - down - 2 * h * map.slope()) < 1e-9;
        const bool at_a_gap = up - down > 2 * h * map.slope() + 1e-9;
        EXPECT_TRUE(same_piece || at_a_gap) << task.name << ": y " << y;
      }
    }
    EXPECT_EQ(map.torque(-1), task.action_space.low());
    EXPECT_EQ(map.torque(1), task.action_space.high());
  }
}

TEST(UnitActionMap, UnitInvertsTorqueOnEveryPiece) {
  for (const Task& task : {pendulum(), restricted(), disjoint(), task_by_name("pendulum-restricted")}) {
    const UnitActionMap map(task);
    for (int i = 0; i <= 200; ++i) {
      const double y = -1.0 + i / 100.0;
      if (task.name == "pendulum-disjoint-rescale" && std::abs(y) < 1e-12) continue;  // the meeting point
      EXPECT_NEAR(map.unit(map.torque(y)), y, 1e-12) << task.name << ": y " << y;
    }
  }
  // Rescale projects a torque outside the space first: 0.2 in [-2, -1] U [1, 2] is 1, y = 0+.
  EXPECT_NEAR(UnitActionMap(disjoint()).unit(0.2), 0.0, 1e-12);
  EXPECT_EQ(UnitActionMap(restricted()).unit(-1.5), -1.0);  // [0, 2]: projected to 0
}

TEST(UnitActionMap, ClipKeepsThePendulumBoxAndLeavesTheClippingToTheEnvironment) {
  // The paper's restricted Box: the learner commands 2 y in [-2, 2]; the task's
  // space [0, 2] is where the environment projects the command.
  const Task task = task_by_name("pendulum-restricted");
  EXPECT_EQ(task.action_map, ActionMapKind::Clip);
  const UnitActionMap map(task);
  EXPECT_EQ(map.torque(-1), -2.0);
  EXPECT_EQ(map.torque(-0.25), -0.5);
  EXPECT_EQ(map.torque(0), 0.0);  // the source's "0 N m" stays 0 N m
  EXPECT_EQ(map.torque(0.5), 1.0);
  EXPECT_EQ(map.slope(), 2.0);
  EXPECT_EQ(map.unit(-0.5), -0.25);
  EXPECT_EQ(task.action_space.project(map.torque(-0.25)), 0.0);  // the dead zone of the clip
}

// ---- Target policy smoothing -----------------------------------------------------------

TEST(TargetPolicyNoise, AlwaysWithinItsClipAndTheUnitBox) {
  const double std = 0.2, clip = 0.5;
  MatrixD zero = MatrixD::Zero(1, 20000);
  RandomStream rng(stream_key(1, 0));
  add_target_policy_noise<double>(zero, std, clip, rng);
  EXPECT_EQ(rng.counter(), 2u * 20000u);  // one next_normal (two draws) per entry
  std::size_t clipped = 0;
  double sum_sq = 0;
  for (Eigen::Index j = 0; j < zero.cols(); ++j) {
    const double e = zero(0, j);
    EXPECT_LE(std::abs(e), clip);
    clipped += std::abs(e) == clip;
    sum_sq += e * e;
  }
  // P(|N(0, 0.2^2)| > 0.5) = 1.24 %: the clip is active, and the std is right.
  EXPECT_GT(clipped, 150u);
  EXPECT_LT(clipped, 350u);
  EXPECT_NEAR(std::sqrt(sum_sq / zero.cols()), 0.197, 0.01);

  MatrixD edge = MatrixD::Constant(2, 5000, 0.9);
  edge.row(1).setConstant(-0.95);
  add_target_policy_noise<double>(edge, std, clip, rng);
  EXPECT_LE(edge.maxCoeff(), 1.0);
  EXPECT_GE(edge.minCoeff(), -1.0);
  EXPECT_EQ(edge.row(0).maxCoeff(), 1.0);   // clipped to the box
  EXPECT_EQ(edge.row(1).minCoeff(), -1.0);
  EXPECT_GE(edge.row(0).minCoeff(), 0.9 - clip);
  EXPECT_LE(edge.row(1).maxCoeff(), -0.95 + clip);

  // DDPG: no smoothing and no draws.
  MatrixD same = MatrixD::Constant(1, 10, 0.3);
  const auto before = rng.counter();
  add_target_policy_noise<double>(same, 0.0, 0.5, rng);
  add_target_policy_noise<double>(same, 0.2, 0.0, rng);
  EXPECT_EQ(rng.counter(), before);
  EXPECT_TRUE((same.array() == 0.3).all());
}

// ---- Gradients against finite differences (double) ----------------------------------

ActorCriticConfig gradient_config() {
  ActorCriticConfig c = actor_critic_defaults("td3");
  c.net_arch_actor = {7, 5};
  c.net_arch_critic = {6, 5};
  return c;
}

// Central differences of loss() over every entry of params, against grads.
template <class Loss>
void expect_gradient_matches(Eigen::Map<Eigen::VectorXd> params, const Eigen::VectorXd& grads, Loss loss,
                             const std::string& what) {
  const double h = 1e-6;
  double worst = 0;
  for (Eigen::Index p = 0; p < params.size(); ++p) {
    const double saved = params[p];
    params[p] = saved + h;
    const double up = loss();
    params[p] = saved - h;
    const double down = loss();
    params[p] = saved;
    const double numeric = (up - down) / (2 * h);
    const double error = std::abs(numeric - grads[p]) / std::max(1e-3, std::abs(numeric) + std::abs(grads[p]));
    worst = std::max(worst, error);
    EXPECT_LT(error, 1e-5) << what << " parameter " << p << ": analytic " << grads[p] << ", numeric " << numeric;
  }
  EXPECT_GT(grads.cwiseAbs().maxCoeff(), 1e-4) << what << ": gradients vanish, the test checks nothing";
}

TEST(ActorCriticGradients, ActorLossThroughCriticAndTanh) {
  for (const Task& task : {pendulum(), restricted(), disjoint()}) {
    ActorCriticAgent<double> agent(gradient_config(), 3, task, 4);
    const MatrixD obs = random_matrix(3, 9, 5, -1.5, 1.5);
    MatrixD y(1, obs.cols());
    MlpScratch<double> scratch;
    infer_tanh<double>(agent.actor(), obs, y, scratch);
    ASSERT_GT(y.cwiseAbs().minCoeff(), 1e-3) << task.name;
    ASSERT_LT(y.cwiseAbs().maxCoeff(), 0.999) << task.name;  // tanh not saturated

    const Eigen::VectorXd critic_before = agent.critic(0).parameters();
    agent.critic(0).gradients().setConstant(42);
    agent.actor_loss_gradient(obs);
    const Eigen::VectorXd grads = agent.actor().gradients();
    EXPECT_TRUE((agent.critic(0).gradients().array() == 42).all()) << "critic 1 gradients were touched";
    EXPECT_EQ(agent.critic(0).parameters(), critic_before);
    expect_gradient_matches(agent.actor().parameters(), grads, [&] { return agent.actor_loss_gradient(obs); },
                            "actor on " + task.name);
  }
}

TEST(ActorCriticGradients, CriticLossOfEveryCritic) {
  for (const std::string algo : {"td3", "ddpg"}) {
    ActorCriticConfig c = gradient_config();
    c.algo = algo;
    ActorCriticAgent<double> agent(c, 3, pendulum(), 6);
    ASSERT_EQ(agent.num_critics(), algo == "td3" ? 2u : 1u);
    const MatrixD obs = random_matrix(3, 8, 7, -1, 1);
    const MatrixD torques = random_matrix(1, 8, 8, -2, 2);
    const MatrixD target = random_matrix(1, 8, 9, -3, 3);
    agent.critic_loss_gradient(obs, torques, target);
    for (std::size_t i = 0; i < agent.num_critics(); ++i) {
      const Eigen::VectorXd grads = agent.critic(i).gradients();
      expect_gradient_matches(agent.critic(i).parameters(), grads,
                              [&] { return agent.critic_loss_gradient(obs, torques, target); },
                              algo + " critic " + std::to_string(i));
    }
  }
}

TEST(ActorCriticGradients, CriticInputGradientWithRespectToTheAction) {
  ActorCriticAgent<double> agent(gradient_config(), 3, pendulum(), 10);
  Mlp<double>& critic = agent.critic(0);
  const MatrixD obs = random_matrix(3, 6, 11, -1, 1);
  MatrixD torques = random_matrix(1, 6, 12, -2, 2);
  MatrixD x(4, 6);
  stack_critic_input<double>(x, obs, torques);
  EXPECT_EQ(x.topRows(3), obs);
  EXPECT_EQ(x.row(3), torques);
  critic.forward(x);
  critic.backward(MatrixD::Ones(1, 6), BackwardOptions{.param_grads = false, .input_grad = true});
  const MatrixD dq_dx = critic.input_gradient();
  MlpScratch<double> scratch;
  MatrixD q_up(1, 6), q_down(1, 6);
  const double h = 1e-6;
  for (Eigen::Index row = 0; row < 4; ++row) {
    MatrixD up = x, down = x;
    up.row(row).array() += h;
    down.row(row).array() -= h;
    critic.infer(up, q_up, scratch);
    critic.infer(down, q_down, scratch);
    for (Eigen::Index j = 0; j < 6; ++j)
      EXPECT_NEAR((q_up(0, j) - q_down(0, j)) / (2 * h), dq_dx(row, j), 1e-7) << "row " << row << " sample " << j;
  }
  EXPECT_GT(dq_dx.row(3).cwiseAbs().maxCoeff(), 1e-4);
  expect_error<std::invalid_argument>([&] { stack_critic_input<double>(x, obs, MatrixD(2, 6)); },
                                      {"stack_critic_input", "actions 2 x 6"});
}

// ---- One TD3 step by hand ----------------------------------------------------------

// A fixed minibatch of B = 3 transitions, the second terminal.
Minibatch hand_minibatch() {
  Minibatch m;
  m.obs.resize(3, 3);
  m.obs << 0.9f, -0.3f, 0.1f, 0.4f, 0.95f, -1.0f, 1.5f, -2.0f, 0.5f;
  m.next_obs.resize(3, 3);
  m.next_obs << 0.8f, -0.5f, 0.2f, 0.6f, 0.85f, -0.98f, 2.5f, -1.0f, 0.7f;
  m.actions.resize(1, 3);
  m.actions << 0.75f, -0.125f, 1.0f;  // scaled actions
  m.rewards.resize(3);
  m.rewards << -1.25f, -3.5f, -0.5f;
  m.terminated.resize(3);
  m.terminated << 0.0f, 1.0f, 0.0f;
  return m;
}

// torch.optim.Adam's first step from zero moments.
double adam_first_step(double p, double g, double lr) {
  const double m = 0.1 * g, v = 0.001 * g * g;
  return p - (lr / (1 - 0.9)) * m / (std::sqrt(v) / std::sqrt(1 - 0.999) + 1e-8);
}

// No hidden layers: actor y = tanh(w . s + b), critic Q = w . [s; u] + b.
void expect_hand_computed_step(std::int64_t policy_delay) {
  ActorCriticConfig c = actor_critic_defaults("td3");
  c.net_arch_actor = {};
  c.net_arch_critic = {};
  c.policy_delay = policy_delay;
  c.gamma = 0.9;
  c.tau = 0.25;
  c.learning_rate = 0.01;
  ActorCriticAgent<double> agent(c, 3, pendulum(), 3);
  const Minibatch batch = hand_minibatch();
  const int b = 3;
  const auto lin = [](const Mlp<double>& net, const std::vector<double>& x) {
    double sum = net.bias(0)(0);
    for (std::size_t k = 0; k < x.size(); ++k) sum += net.weight(0)(0, static_cast<Eigen::Index>(k)) * x[k];
    return sum;
  };
  const auto column = [](const Eigen::MatrixXf& m, int j) {
    std::vector<double> x;
    for (Eigen::Index k = 0; k < m.rows(); ++k) x.push_back(m(k, j));
    return x;
  };
  const Mlp<double> actor0 = agent.actor(), target_actor0 = agent.target_actor();
  const std::vector<Mlp<double>> critics0{agent.critic(0), agent.critic(1)};
  const std::vector<Mlp<double>> targets0{agent.target_critic(0), agent.target_critic(1)};

  // Target: smoothed target action, clipped double Q.
  RandomStream rng(stream_key(9, 9)), hand_rng = rng;
  std::vector<double> target(b);
  for (int j = 0; j < b; ++j) {
    const double noise = std::clamp(0.2 * hand_rng.next_normal(), -0.5, 0.5);
    const double y = std::clamp(std::tanh(lin(target_actor0, column(batch.next_obs, j))) + noise, -1.0, 1.0);
    std::vector<double> x = column(batch.next_obs, j);
    x.push_back(y);  // critics read the scaled action
    const double q = std::min(lin(targets0[0], x), lin(targets0[1], x));
    target[j] = batch.rewards(j) + (1 - batch.terminated(j)) * 0.9 * q;
  }
  // Critic losses, gradients and Adam steps.
  double critic_loss = 0;
  std::vector<Mlp<double>> critics1 = critics0;
  for (std::size_t i = 0; i < 2; ++i) {
    std::vector<double> grad_w(4, 0.0);
    double grad_b = 0;
    for (int j = 0; j < b; ++j) {
      std::vector<double> x = column(batch.obs, j);
      x.push_back(batch.actions(0, j));
      const double d = lin(critics0[i], x) - target[j];
      critic_loss += d * d / b;
      for (int k = 0; k < 4; ++k) grad_w[k] += 2.0 / b * d * x[k];
      grad_b += 2.0 / b * d;
    }
    for (int k = 0; k < 4; ++k)
      critics1[i].weight(0)(0, k) = adam_first_step(critics0[i].weight(0)(0, k), grad_w[k], 0.01);
    critics1[i].bias(0)(0) = adam_first_step(critics0[i].bias(0)(0), grad_b, 0.01);
  }
  // Actor loss through the updated critic 1 and tanh.
  Mlp<double> actor1 = actor0;
  double actor_loss = 0;
  std::vector<double> grad_w(3, 0.0);
  double grad_b = 0;
  for (int j = 0; j < b; ++j) {
    const std::vector<double> s = column(batch.obs, j);
    const double y = std::tanh(lin(actor0, s));
    std::vector<double> x = s;
    x.push_back(y);
    actor_loss -= lin(critics1[0], x) / b;
    const double d_pre = -1.0 / b * critics1[0].weight(0)(0, 3) * (1 - y * y);
    for (int k = 0; k < 3; ++k) grad_w[k] += d_pre * s[k];
    grad_b += d_pre;
  }
  for (int k = 0; k < 3; ++k) actor1.weight(0)(0, k) = adam_first_step(actor0.weight(0)(0, k), grad_w[k], 0.01);
  actor1.bias(0)(0) = adam_first_step(actor0.bias(0)(0), grad_b, 0.01);

  const ActorCriticStep step = agent.train_step(batch, rng);
  EXPECT_EQ(rng.counter(), hand_rng.counter());
  EXPECT_NEAR(step.critic_loss, critic_loss, 1e-12 * std::abs(critic_loss));
  for (std::size_t i = 0; i < 2; ++i)
    for (Eigen::Index p = 0; p < 5; ++p)
      EXPECT_NEAR(agent.critic(i).parameters()[p], critics1[i].parameters()[p], 1e-12) << "critic " << i << " " << p;
  const bool actor_step = policy_delay == 1;
  EXPECT_EQ(step.actor_updated, actor_step);
  const Mlp<double>& actor_expected = actor_step ? actor1 : actor0;
  for (Eigen::Index p = 0; p < 4; ++p)
    EXPECT_NEAR(agent.actor().parameters()[p], actor_expected.parameters()[p], 1e-12) << "actor " << p;
  if (actor_step) {
    EXPECT_NEAR(step.actor_loss, actor_loss, 1e-12);
    // Polyak: target <- 0.75 target + 0.25 online, for the actor and both critics.
    for (Eigen::Index p = 0; p < 4; ++p)
      EXPECT_NEAR(agent.target_actor().parameters()[p],
                  0.75 * target_actor0.parameters()[p] + 0.25 * actor1.parameters()[p], 1e-12);
    for (std::size_t i = 0; i < 2; ++i)
      for (Eigen::Index p = 0; p < 5; ++p)
        EXPECT_NEAR(agent.target_critic(i).parameters()[p],
                    0.75 * targets0[i].parameters()[p] + 0.25 * critics1[i].parameters()[p], 1e-12);
  } else {
    EXPECT_TRUE(std::isnan(step.actor_loss));
    EXPECT_EQ(agent.target_actor().parameters(), target_actor0.parameters());
    for (std::size_t i = 0; i < 2; ++i) EXPECT_EQ(agent.target_critic(i).parameters(), targets0[i].parameters());
  }
}

TEST(ActorCriticTrainStep, Td3StepMatchesTheHandComputation) { expect_hand_computed_step(1); }

TEST(ActorCriticTrainStep, FirstStepWithPolicyDelayTwoLeavesActorAndTargets) { expect_hand_computed_step(2); }

TEST(ActorCriticTrainStep, ActorAndTargetsMoveExactlyEveryPolicyDelaySteps) {
  for (const std::int64_t delay : {1, 2, 3}) {
    ActorCriticConfig c = tiny_config();
    c.policy_delay = delay;
    ActorCriticAgent<float> agent(c, 3, pendulum(), 1);
    const Minibatch batch = hand_minibatch();
    RandomStream rng(stream_key(2, 2));
    int actor_updates = 0;
    for (int n = 1; n <= 9; ++n) {
      const Eigen::VectorXf actor = agent.actor().parameters(), target = agent.target_actor().parameters();
      const Eigen::VectorXf critic = agent.critic(1).parameters(), target_critic = agent.target_critic(1).parameters();
      const ActorCriticStep step = agent.train_step(batch, rng);
      const bool due = n % delay == 0;
      EXPECT_EQ(agent.num_updates(), n);
      EXPECT_EQ(step.actor_updated, due) << "delay " << delay << " update " << n;
      EXPECT_EQ(agent.actor().parameters() != actor, due) << "delay " << delay << " update " << n;
      EXPECT_EQ(agent.target_actor().parameters() != target, due) << "delay " << delay << " update " << n;
      EXPECT_EQ(agent.target_critic(1).parameters() != target_critic, due) << "delay " << delay << " update " << n;
      EXPECT_NE(agent.critic(1).parameters(), critic) << "critics learn every step";
      actor_updates += step.actor_updated;
    }
    EXPECT_EQ(actor_updates, 9 / delay);
    EXPECT_EQ(agent.actor_optimizer().step_count(), 9 / delay);
    EXPECT_EQ(agent.critic_optimizer(0).step_count(), 9);
  }
}

TEST(ActorCriticTrainStep, DdpgHasOneCriticAndNoSmoothingDraws) {
  ActorCriticAgent<float> agent(tiny_config("ddpg"), 3, pendulum(), 1);
  EXPECT_EQ(agent.num_critics(), 1u);
  EXPECT_THROW(agent.critic(1), std::out_of_range);
  RandomStream rng(stream_key(2, 2));
  const ActorCriticStep step = agent.train_step(hand_minibatch(), rng);
  EXPECT_TRUE(step.actor_updated);  // policy_delay 1
  EXPECT_EQ(rng.counter(), 0u);
  Minibatch discrete = hand_minibatch();
  discrete.actions.resize(0, 3);
  expect_error<std::invalid_argument>([&] { agent.train_step(discrete, rng); }, {"minibatch actions are 0 x 3"});
}

// ---- Settings and presets ----------------------------------------------------------------

TEST(ActorCriticPresets, PaperIsSb3OnePointTwoDefaults) {
  const ActorCriticConfig td3 = actor_critic_preset("td3", "paper");
  EXPECT_EQ(td3.algo, "td3");
  EXPECT_EQ(td3.total_timesteps, 100'000);
  EXPECT_EQ(td3.learning_rate, 1e-3);
  EXPECT_EQ(td3.buffer_size, 1'000'000);
  EXPECT_EQ(td3.learning_starts, 100);
  EXPECT_EQ(td3.batch_size, 100);
  EXPECT_EQ(td3.tau, 0.005);
  EXPECT_EQ(td3.gamma, 0.99);
  EXPECT_EQ(td3.train_freq, 1);
  EXPECT_EQ(td3.train_freq_unit, "episode");
  EXPECT_EQ(td3.gradient_steps, -1);
  EXPECT_EQ(td3.action_noise, "none");
  EXPECT_EQ(td3.policy_delay, 2);
  EXPECT_EQ(td3.target_policy_noise, 0.2);
  EXPECT_EQ(td3.target_noise_clip, 0.5);
  EXPECT_EQ(td3.net_arch_actor, (std::vector<std::int64_t>{400, 300}));
  EXPECT_EQ(td3.net_arch_critic, (std::vector<std::int64_t>{400, 300}));
  EXPECT_EQ(td3.num_critics(), 2u);
  // The preset only restates the defaults.
  EXPECT_EQ(ActorCriticConfig::schema().to_toml(td3), ActorCriticConfig::schema().to_toml(actor_critic_defaults("td3")));
  const ActorCriticConfig ddpg = actor_critic_preset("ddpg", "paper");
  EXPECT_EQ(ActorCriticConfig::schema().to_toml(ddpg), ActorCriticConfig::schema().to_toml(actor_critic_defaults("ddpg")));
  EXPECT_EQ(ddpg.num_critics(), 1u);
  EXPECT_EQ(ddpg.policy_delay, 1);
  EXPECT_EQ(ddpg.target_policy_noise, 0.0);
}

TEST(ActorCriticPresets, ZooAndRltools) {
  for (const std::string algo : {"td3", "ddpg"}) {
    const ActorCriticConfig z = actor_critic_preset(algo, "zoo");
    EXPECT_EQ(z.algo, algo);
    EXPECT_EQ(z.total_timesteps, 20'000);
    EXPECT_EQ(z.gamma, 0.98);
    EXPECT_EQ(z.buffer_size, 200'000);
    EXPECT_EQ(z.learning_starts, 10'000);
    EXPECT_EQ(z.action_noise, "normal");
    EXPECT_EQ(z.action_noise_std, 0.1);
    EXPECT_EQ(z.train_freq, 1);
    EXPECT_EQ(z.train_freq_unit, "step");
    EXPECT_EQ(z.gradient_steps, 1);
    EXPECT_EQ(z.net_arch_critic, (std::vector<std::int64_t>{400, 300}));
    EXPECT_EQ(z.policy_delay, algo == "td3" ? 2 : 1);
  }
  const ActorCriticConfig r = actor_critic_preset("td3", "rltools");
  EXPECT_EQ(r.net_arch_actor, (std::vector<std::int64_t>{64, 64}));
  EXPECT_EQ(r.net_arch_critic, (std::vector<std::int64_t>{64, 64}));
  EXPECT_EQ(r.learning_starts, 100);
  EXPECT_EQ(r.eval_freq, 1000);
  EXPECT_EQ(r.eval_episodes, 10);
  EXPECT_EQ(r.target_policy_noise, 0.2);
  EXPECT_EQ(r.target_noise_clip, 0.5);
  expect_error<std::invalid_argument>([] { actor_critic_preset("td3", "nope"); },
                                      {"unknown td3 preset 'nope'", "paper", "rltools", "zoo"});
  expect_error<std::invalid_argument>([] { actor_critic_defaults("sac"); }, {"'sac'", "td3, ddpg"});
}

class ActorCriticSettingsTest : public TempDirTest {};

TEST_F(ActorCriticSettingsTest, ToTomlRoundTripsAndBadValuesAreNamed) {
  ActorCriticConfig c = actor_critic_preset("td3", "rltools");
  c.tau = 0.125;
  c.action_noise = "ornstein-uhlenbeck";
  const auto path = file("c.toml");
  std::ofstream(path) << ActorCriticConfig::schema().to_toml(c);
  ActorCriticConfig back = actor_critic_defaults("ddpg");
  ActorCriticConfig::schema().apply(back, read_settings_file(path.string()));
  EXPECT_EQ(ActorCriticConfig::schema().to_toml(back), ActorCriticConfig::schema().to_toml(c));
  EXPECT_EQ(back.algo, "td3");
  const auto& schema = ActorCriticConfig::schema();
  expect_error<std::invalid_argument>([&] { schema.apply(back, {parse_setting_override("train_freq_unit=month")}); },
                                      {"train_freq_unit", "\"month\"", "step, episode"});
  expect_error<std::invalid_argument>([&] { schema.apply(back, {parse_setting_override("action_noise=pink")}); },
                                      {"action_noise", "normal, ornstein-uhlenbeck"});
  expect_error<std::invalid_argument>([&] { schema.apply(back, {parse_setting_override("policy_delay=0")}); },
                                      {"policy_delay = 0"});
  expect_error<std::invalid_argument>([&] { schema.apply(back, {parse_setting_override("algo=sac")}); },
                                      {"algo", "td3, ddpg"});
}

// ---- Training loop --------------------------------------------------------------------

// The buffer stores scaled actions; under the rescale map, uniform y is
// uniform over the union of the task's intervals.
TEST(ActorCriticTraining, WarmUpActionsAreUniformInsideTheSpace) {
  for (const std::string noise : {"none", "normal", "ornstein-uhlenbeck"}) {
    ActorCriticConfig c = tiny_config();
    c.n_envs = 4;
    c.total_timesteps = 2000;
    c.learning_starts = 2000;
    c.buffer_size = 2000;
    c.action_noise = noise;
    c.action_noise_std = 0.5;  // large: pushes past the ends, which must clip
    const ActorCriticRun run = train_actor_critic(c, disjoint(), 3);
    EXPECT_EQ(run.curves.updates, 0);
    const auto actions = run.buffer->actions();
    ASSERT_EQ(run.buffer->size(), 2000u);
    const UnitActionMap map(disjoint());
    std::size_t upper = 0, near_ends = 0;
    for (std::size_t s = 0; s < run.buffer->size(); ++s) {
      ASSERT_GE(actions[s], -1.0f) << noise << " slot " << s;
      ASSERT_LE(actions[s], 1.0f) << noise << " slot " << s;
      const double torque = map.torque(actions[s]);
      ASSERT_TRUE(inside(disjoint().action_space, torque)) << noise << " slot " << s << ": " << torque;
      upper += torque > 0;
      near_ends += std::abs(torque) > 1.9;
    }
    EXPECT_NEAR(upper / 2000.0, 0.5, 0.06) << noise;  // uniform over the union: half in each interval
    EXPECT_GT(near_ends, 100u) << noise;
  }
}

TEST(ActorCriticTraining, TruncationsKeepTheFinalObservationAndAreNotTerminal) {
  ActorCriticConfig c = tiny_config();
  c.n_envs = 3;
  c.total_timesteps = 3 * 450;
  c.learning_starts = c.total_timesteps;
  c.buffer_size = c.total_timesteps;
  const ActorCriticRun run = train_actor_critic(c, pendulum(), 8);
  const ReplayBuffer& b = *run.buffer;
  ASSERT_EQ(run.curves.episodes.size(), 6u);  // two 200-step episodes per env
  for (const auto& e : run.curves.episodes) EXPECT_EQ(e.length, 200);
  std::size_t truncations = 0;
  for (std::size_t t = 0; t + 1 < 450; ++t)
    for (std::size_t i = 0; i < 3; ++i) {
      const std::size_t slot = t * 3 + i, following = slot + 3;
      EXPECT_EQ(b.terminated()[slot], 0);
      const bool truncated = b.truncated()[slot] != 0;
      EXPECT_EQ(truncated, (t + 1) % 200 == 0) << "slot " << slot;
      bool continues = true;
      for (std::size_t k = 0; k < 3; ++k) continues &= b.next_obs()[slot * 3 + k] == b.obs()[following * 3 + k];
      EXPECT_EQ(continues, !truncated) << "slot " << slot;
      truncations += truncated;
    }
  EXPECT_EQ(truncations, 6u);
}

TEST(ActorCriticTraining, GradientStepsCountAsSb3InBothUnits) {
  ActorCriticConfig c = tiny_config();
  c.total_timesteps = 1000;
  c.learning_starts = 300;
  EXPECT_EQ(train_actor_critic(c, pendulum(), 1).curves.updates, 700);  // one per step after learning_starts
  c.train_freq_unit = "episode";
  c.gradient_steps = -1;  // SB3 1.2 default: after each 200-step episode, 200 steps
  const ActorCriticRun run = train_actor_critic(c, pendulum(), 1);
  EXPECT_EQ(run.curves.updates, 800);  // phases end at 200 (<= 300: none), 400, ..., 1000
  EXPECT_EQ(run.agent->num_updates(), 800);
  c.n_envs = 2;
  c.total_timesteps = 2000;
  c.train_freq = 3;  // episodes over both envs, 2 per 200 vector steps: phases end at 800, 1600 and 2000
  const ActorCriticRun two = train_actor_critic(c, pendulum(), 1);
  EXPECT_EQ(two.curves.updates, 800 + 800 + 400);  // as many as env steps collected (over both envs)
  EXPECT_EQ(two.curves.episodes.size(), 10u);
}

TEST(ActorCriticTraining, EvaluatesEveryEvalFreqAndAtTheEnd) {
  ActorCriticConfig c = tiny_config();
  c.eval_freq = 250;
  c.eval_episodes = 3;
  const ActorCriticRun run = train_actor_critic(c, restricted(), 2);
  ASSERT_EQ(run.curves.evals.size(), 3u);
  EXPECT_EQ(run.curves.evals[0].step, 250);
  EXPECT_EQ(run.curves.evals[1].step, 500);
  EXPECT_EQ(run.curves.evals[2].step, 600);
  EXPECT_EQ(run.curves.evals[2].returns.size(), 3u);
  // The final evaluation is of the returned actor. Evaluation k is seeded with
  // stream_key(seed, 0, kEvalSeedDomain = 23) + k (src/agents/actor_critic.cpp).
  const auto again = evaluate_actor(run.agent->actor(), restricted(), 3, stream_key(2, 0, 23) + 2);
  EXPECT_EQ(again, run.curves.evals[2].returns);
}

TEST(ActorCriticTraining, WrongTasksAreRejectedNamingTheAlgo) {
  expect_error<std::invalid_argument>([] { train_actor_critic(tiny_config(), task_by_name("acrobot"), 1); },
                                      {"td3 needs a continuous task", "'acrobot'", "Discrete{-1, 0, 1}"});
  expect_error<std::invalid_argument>([] { train_actor_critic(tiny_config("ddpg"), task_by_name("acrobot-restricted"), 1); },
                                      {"ddpg needs a continuous task"});
  expect_error<std::invalid_argument>(
      [] { ActorCriticAgent<float>(tiny_config(), 6, task_by_name("acrobot-restricted"), 1); },
      {"td3 needs a continuous action space", "Discrete{-1, 1}"});
  ActorCriticConfig c = tiny_config();
  c.algo = "sac";
  expect_error<std::invalid_argument>([&] { train_actor_critic(c, pendulum(), 1); }, {"'sac'"});
  c = tiny_config();
  c.action_noise = "pink";
  expect_error<std::invalid_argument>([&] { train_actor_critic(c, pendulum(), 1); }, {"action_noise 'pink'"});
  c = tiny_config();
  c.policy_delay = 0;
  expect_error<std::invalid_argument>([&] { ActorCriticAgent<float>(c, 3, pendulum(), 1); },
                                      {"policy_delay 0"});
}

TEST(ActorCriticEvaluate, DeterministicBatchAndChecksTheNet) {
  const ActorCriticAgent<float> agent(tiny_config(), 3, pendulum(), 2);
  const auto a = evaluate_actor(agent.actor(), disjoint(), 4, 77);
  ASSERT_EQ(a.size(), 4u);
  EXPECT_EQ(a, evaluate_actor(agent.actor(), disjoint(), 4, 77));
  for (double r : a) {
    EXPECT_LE(r, 0.0);
    EXPECT_GE(r, -200 * 16.3);
  }
  expect_error<std::invalid_argument>([&] { evaluate_actor(agent.actor(), pendulum(), 0, 1); }, {"episodes"});
  expect_error<std::invalid_argument>([&] { evaluate_actor(agent.actor(), task_by_name("acrobot"), 2, 1); },
                                      {"evaluate_actor needs a continuous task"});
  const Mlp<float> wrong(std::vector<Eigen::Index>{3, 4, 2});
  expect_error<std::invalid_argument>([&] { evaluate_actor(wrong, pendulum(), 2, 1); },
                                      {"actor 3 -> 2 does not fit task 'pendulum'"});
}

// ---- Determinism ------------------------------------------------------------------------

void expect_identical(const ActorCriticRun& a, const ActorCriticRun& b) {
  EXPECT_TRUE(same_bits(a.agent->actor().parameters(), b.agent->actor().parameters()));
  EXPECT_TRUE(same_bits(a.agent->target_actor().parameters(), b.agent->target_actor().parameters()));
  for (std::size_t i = 0; i < a.agent->num_critics(); ++i) {
    EXPECT_TRUE(same_bits(a.agent->critic(i).parameters(), b.agent->critic(i).parameters()));
    EXPECT_TRUE(same_bits(a.agent->target_critic(i).parameters(), b.agent->target_critic(i).parameters()));
  }
  EXPECT_TRUE(same_bits(a.buffer->obs(), b.buffer->obs()));
  EXPECT_TRUE(same_bits(a.buffer->actions(), b.buffer->actions()));
  EXPECT_TRUE(same_bits(a.buffer->rewards(), b.buffer->rewards()));
  ASSERT_EQ(a.curves.episodes.size(), b.curves.episodes.size());
  for (std::size_t e = 0; e < a.curves.episodes.size(); ++e)
    EXPECT_EQ(a.curves.episodes[e].episode_return, b.curves.episodes[e].episode_return);
  ASSERT_EQ(a.curves.evals.size(), b.curves.evals.size());
  for (std::size_t e = 0; e < a.curves.evals.size(); ++e) EXPECT_EQ(a.curves.evals[e].returns, b.curves.evals[e].returns);
}

TEST(ActorCriticDeterminism, SameSeedSameRunOtherSeedOtherRun) {
  ActorCriticConfig c = tiny_config();
  c.action_noise = "ornstein-uhlenbeck";
  c.eval_freq = 300;
  const ActorCriticRun a = train_actor_critic(c, disjoint(), 17);
  const ActorCriticRun b = train_actor_critic(c, disjoint(), 17);
  expect_identical(a, b);
  const ActorCriticRun other = train_actor_critic(c, disjoint(), 18);
  EXPECT_FALSE(same_bits(a.agent->actor().parameters(), other.agent->actor().parameters()));
  EXPECT_FALSE(same_bits(a.buffer->actions(), other.buffer->actions()));
}

TEST(ActorCriticDeterminism, OneAndTwoThreadsGiveBitIdenticalRuns) {
  // 4160 envs: chunks of 4096 and 64 (kMinChunk = 4096 in src/envs/pendulum.cpp,
  // chunks start on multiples of 64), so with two threads each steps its own
  // part of the batch, in training and in the final 4160-episode evaluation.
  // Few vector steps: on a loaded machine every parallel region can cost a
  // time slice.
  const std::int64_t n = 4160;
  ActorCriticConfig c = tiny_config();
  c.n_envs = n;
  c.total_timesteps = n * 24;
  c.learning_starts = n * 8;
  c.buffer_size = 100'000;
  c.gradient_steps = 2;
  c.action_noise = "normal";
  c.eval_freq = 0;
  c.eval_episodes = n;
  const auto run_with = [&](int threads) {
    ThreadCount scope(threads);
    if (threads_in_a_parallel_region() != threads) return ActorCriticRun{};
    return train_actor_critic(c, disjoint(), 5);
  };
  const ActorCriticRun one = run_with(1);
  const ActorCriticRun two = run_with(2);
  if (!two.agent) GTEST_SKIP() << "OpenMP does not give this process two threads";
  ASSERT_TRUE(one.agent);
  EXPECT_EQ(one.curves.evals.size(), 1u);
  EXPECT_EQ(one.curves.updates, 2 * 16);
  expect_identical(one, two);
}

// ---- Command line -----------------------------------------------------------------------

class ActorCriticCliTest : public TempDirTest {
 protected:
  testing::CommandResult qshape(const std::string& args) const {
    return testing::run_command("cd " + testing::shell_quote(dir().string()) + " && " +
                                testing::shell_quote(QSHAPE_CLI_PATH) + " " + args);
  }
};

TEST_F(ActorCriticCliTest, TrainAndEvalActorCriticRunFiles) {
  const std::string small =
      " --steps 400 --set learning_starts=200 --set net_arch_actor=[8] --set net_arch_critic=[8]"
      " --set eval_episodes=2 --seed 3";
  for (const std::string algo : {"td3", "ddpg"}) {
    const std::string out = algo + ".h5";
    const auto trained = qshape("train --task pendulum-disjoint --algo " + algo + " --preset zoo --out " + out + small);
    ASSERT_EQ(trained.exit_code, 0) << trained.output;
    EXPECT_NE(trained.output.find("400 steps, 2 episodes"), std::string::npos) << trained.output;
    const LoadedModel actor = load_run_model(file(out).string(), "actor");
    EXPECT_EQ(actor.info.algo, algo_by_name(algo));
    EXPECT_EQ(actor.info.task, "pendulum-disjoint");
    EXPECT_EQ(actor.net.sizes(), (std::vector<Eigen::Index>{3, 8, 1}));
    EXPECT_NE(actor.info.config_toml.find("algo = \"" + algo + "\""), std::string::npos);
    EXPECT_EQ(load_run_model(file(out).string(), "critic_0").net.sizes(), (std::vector<Eigen::Index>{4, 8, 1}));
    if (algo == "td3") EXPECT_NO_THROW(load_run_model(file(out).string(), "critic_1"));
    else EXPECT_THROW(load_run_model(file(out).string(), "critic_1"), std::runtime_error);

    const auto evaluated = qshape("eval " + out + " --episodes 3 --seed 5");
    ASSERT_EQ(evaluated.exit_code, 0) << evaluated.output;
    EXPECT_NE(evaluated.output.find("(" + algo + " on pendulum-disjoint, seed 3): 3 greedy episodes"), std::string::npos)
        << evaluated.output;
    const auto s = return_stats(evaluate_actor(actor.net, task_by_name("pendulum-disjoint"), 3, 5));
    char mean[64];
    std::snprintf(mean, sizeof mean, "mean %.2f", s.mean);
    EXPECT_NE(evaluated.output.find(mean), std::string::npos) << evaluated.output;
  }
  const auto wrong = qshape("train --task acrobot --algo td3 --out x.h5" + small);
  EXPECT_EQ(wrong.exit_code, 1);
  EXPECT_NE(wrong.output.find("td3 needs a continuous task, got 'acrobot'"), std::string::npos) << wrong.output;
  const auto contradiction = qshape("train --task pendulum --algo td3 --out x.h5 --set algo=ddpg" + small);
  EXPECT_EQ(contradiction.exit_code, 1);
  EXPECT_NE(contradiction.output.find("contradicts --algo td3"), std::string::npos) << contradiction.output;
  const auto unknown = qshape("train --task pendulum --algo sac --out x.h5" + small);
  EXPECT_NE(unknown.output.find("known algos: dqn, td3, ddpg"), std::string::npos) << unknown.output;
}

}  // namespace
}  // namespace qshape
