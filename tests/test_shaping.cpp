// Tests of potential-based reward shaping inside the learners
// (include/qshape/transfer/transfer.hpp): the shaping term, its place in the DQN and
// TD3 TD targets, the potentials cached in the replay buffer, and the raw
// returns the curves record.
#include "qshape/transfer/transfer.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <span>
#include <vector>

#include "qshape/agents/actor_critic.hpp"
#include "qshape/agents/dqn.hpp"
#include "qshape/transfer/source_model.hpp"
#include "test_support.hpp"

namespace qshape {
namespace {

using testing::expect_error;

// The RunInfo of a source that exists only in memory.
RunInfo identity_of(const std::string& task, const std::string& algo) {
  RunInfo info;
  info.task = task;
  info.algo = algo_by_name(algo);
  return info;
}

// A source model around `net` (no file behind it).
SourceModel in_memory_source(const std::string& algo, const std::string& task, Mlp<float> net,
                             std::optional<Mlp<float>> actor = std::nullopt) {
  SourceModel source{.path = "in-memory " + algo + " source",
                     .info = identity_of(task, algo),
                     .task = task_by_name(task),
                     .network_name = actor ? "critic_0" : "q_network",
                     .embedding_net = std::move(net),
                     .actor = std::move(actor),
                     .critics = {},
                     .model_hash = {},
                     .unit_map = std::nullopt,
                     .optimizers = {}};
  source.model_hash = network_hash(source.embedding_net);
  if (source.actor) source.unit_map.emplace(source.task);
  return source;
}

// Z with random embeddings and values, stamped with the source's hash.
ZSet random_z(const SourceModel& source, Eigen::Index size, std::uint64_t seed) {
  RandomStream rng(seed);
  ZSet z;
  z.embeddings.resize(source.embedding_dim(), size);
  for (Eigen::Index i = 0; i < z.embeddings.size(); ++i) z.embeddings.data()[i] = static_cast<float>(rng.next_unit());
  z.values.resize(size);
  for (Eigen::Index i = 0; i < size; ++i) z.values(i) = static_cast<float>(rng.next_uniform(-50, 0));
  z.model_hash = source.model_hash;
  z.network_name = source.network_name;
  z.source_task = source.task.name;
  return z;
}

// A DQN source net whose embedding is the same for every state (the first
// layer's weights are zero and its biases positive), so Phi is a constant.
Mlp<float> constant_embedding_q_net() {
  RandomStream rng(7);
  Mlp<float> net({6, 8, 3}, rng);
  net.weight(0).setZero();
  net.bias(0) = net.bias(0).cwiseAbs().array() + 0.1f;
  return net;
}

// A replay buffer column of `size` rows of `dim` floats (slot-major) as a
// (dim x size) matrix, one stored transition per column.
Eigen::MatrixXf columns_of(std::span<const float> rows, Eigen::Index size, Eigen::Index dim) {
  return Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(rows.data(), size, dim)
      .transpose();
}

Minibatch acrobot_minibatch(Eigen::Index b, std::uint64_t seed) {
  RandomStream rng(seed);
  Minibatch m;
  m.obs.resize(6, b);
  m.next_obs.resize(6, b);
  for (Eigen::Index i = 0; i < m.obs.size(); ++i) {
    m.obs.data()[i] = static_cast<float>(rng.next_uniform(-1, 1));
    m.next_obs.data()[i] = static_cast<float>(rng.next_uniform(-1, 1));
  }
  m.discrete_actions.resize(1, b);
  for (Eigen::Index j = 0; j < b; ++j) m.discrete_actions(j) = static_cast<std::int32_t>(rng.next_below(2));
  m.rewards = Eigen::RowVectorXf::Constant(b, -1.0f);
  m.terminated = Eigen::RowVectorXf::Zero(b);
  return m;
}

// ---- The shaping term ------------------------------------------------------------

TEST(ShapingTerm, ThreeTransitionsByHand) {
  // gamma 0.9, scale 2. Transitions (phi, phi_next, terminated, target before):
  //   0: (1.0, 2.0, no,  -1.0): -1 + 2 * (0.9 * 2.0 - 1.0) = -1 + 1.6   =  0.6
  //   1: (0.5, 4.0, yes,  3.0):  3 + 2 * (0 - 0.5)          =  3 - 1.0   =  2.0
  //   2: (-2., 0.0, no,   0.0):  0 + 2 * (0.9 * 0 + 2.0)    =  4.0
  Eigen::MatrixXd target(1, 3), terminated(1, 3), phi(1, 3), phi_next(1, 3);
  target << -1.0, 3.0, 0.0;
  terminated << 0, 1, 0;
  phi << 1.0, 0.5, -2.0;
  phi_next << 2.0, 4.0, 0.0;
  add_shaping_term<double>(target, terminated, phi, phi_next, 0.9, 2.0);
  EXPECT_DOUBLE_EQ(target(0, 0), 0.6);
  EXPECT_DOUBLE_EQ(target(0, 1), 2.0);
  EXPECT_DOUBLE_EQ(target(0, 2), 4.0);
}

TEST(ShapingTerm, RefusesRowsOfOtherShapes) {
  Eigen::MatrixXf target(1, 3), row(1, 3), short_row(1, 2);
  target.setZero();
  row.setZero();
  short_row.setZero();
  expect_error<std::invalid_argument>([&] { add_shaping_term<float>(target, row, short_row, row, 0.9, 1); },
                                      {"every row must be 1 x 3"});
}

// ---- The potential of a constant-embedding source -----------------------------------

TEST(ShapingPotential, ConstantEmbeddingGivesOneValueEverywhere) {
  const SourceModel source = in_memory_source("dqn", "acrobot", constant_embedding_q_net());
  ShapingPotential potential(source, random_z(source, 9, 1), task_by_name("acrobot-restricted"));
  const Minibatch m = acrobot_minibatch(33, 2);
  Eigen::VectorXf phi(33);
  potential.evaluate(m.obs, Eigen::MatrixXf(0, 33), phi);
  EXPECT_NE(phi(0), 0.0f);
  for (Eigen::Index j = 0; j < phi.size(); ++j) EXPECT_EQ(phi(j), phi(0)) << j;
}

TEST(ShapingPotential, RefusesAZFromAnotherModelAndATaskOfAnotherFamily) {
  const SourceModel source = in_memory_source("dqn", "acrobot", constant_embedding_q_net());
  ZSet z = random_z(source, 4, 1);
  z.model_hash = "fnv1a64:0000000000000000";
  expect_error<std::invalid_argument>(
      [&] { ShapingPotential(source, z, task_by_name("acrobot")); },
      {"Z was produced by model fnv1a64:0000000000000000 (q_network)", "in-memory dqn source is " + source.model_hash});
  expect_error<std::invalid_argument>([&] { ShapingPotential(source, random_z(source, 4, 1), task_by_name("pendulum")); },
                                      {"target task 'pendulum' (pendulum, 3 observations) does not fit"});
}

// ---- DQN ---------------------------------------------------------------------------

// With Phi constant (= c) and gamma = 1 the shaping term is gamma c - c = 0
// on every non-terminal transition and -c on a terminal one: shaping changes
// no TD target except at terminals.
TEST(DqnShaping, ConstantPotentialChangesOnlyTerminalTargets) {
  const SourceModel source = in_memory_source("dqn", "acrobot", constant_embedding_q_net());
  ShapingPotential potential(source, random_z(source, 9, 1), task_by_name("acrobot-restricted"));
  DqnConfig config;
  config.gamma = 1.0;
  config.batch_size = 16;
  Minibatch m = acrobot_minibatch(16, 3);
  m.terminated(3) = 1.0f;
  m.terminated(11) = 1.0f;
  Eigen::VectorXf phi(16), phi_next(16);
  potential.evaluate(m.obs, Eigen::MatrixXf(0, 16), phi);
  potential.evaluate(m.next_obs, Eigen::MatrixXf(0, 16), phi_next);
  m.phi = phi.transpose();
  m.phi_next = phi_next.transpose();
  const float c = phi(0);

  DqnAgent plain(config, 6, 2, 5), shaped(config, 6, 2, 5);
  shaped.enable_shaping(1.0);
  plain.train_step(m);
  shaped.train_step(m);
  for (Eigen::Index j = 0; j < 16; ++j) {
    if (m.terminated(j) != 0)
      EXPECT_FLOAT_EQ(shaped.last_td_target()(0, j), plain.last_td_target()(0, j) - c) << j;
    else
      EXPECT_EQ(shaped.last_td_target()(0, j), plain.last_td_target()(0, j)) << j;
  }
}

TEST(DqnShaping, TargetIsTheRawTargetPlusTheShapingTerm) {
  RandomStream rng(11);
  const SourceModel source = in_memory_source("dqn", "acrobot", Mlp<float>({6, 8, 3}, rng));
  ShapingPotential potential(source, random_z(source, 20, 4), task_by_name("acrobot-restricted"));
  DqnConfig config;  // gamma 0.99
  Minibatch m = acrobot_minibatch(7, 5);
  m.terminated(2) = 1.0f;
  Eigen::VectorXf phi(7), phi_next(7);
  potential.evaluate(m.obs, Eigen::MatrixXf(0, 7), phi);
  potential.evaluate(m.next_obs, Eigen::MatrixXf(0, 7), phi_next);
  m.phi = phi.transpose();
  m.phi_next = phi_next.transpose();
  DqnAgent plain(config, 6, 2, 5), shaped(config, 6, 2, 5);
  shaped.enable_shaping(0.5);
  plain.train_step(m);
  shaped.train_step(m);
  for (Eigen::Index j = 0; j < 7; ++j) {
    const double f = 0.5 * (0.99 * (1 - m.terminated(j)) * phi_next(j) - phi(j));
    EXPECT_NEAR(shaped.last_td_target()(0, j), plain.last_td_target()(0, j) + f, 1e-5) << j;
  }
  Minibatch without = acrobot_minibatch(7, 5);
  expect_error<std::logic_error>([&] { shaped.train_step(without); }, {"shaping needs the minibatch's cached potentials"});
}

DqnConfig tiny_dqn(std::int64_t steps) {
  DqnConfig c;
  c.total_timesteps = steps;
  c.learning_starts = 200;
  c.buffer_size = steps;
  c.batch_size = 16;
  c.net_arch = {16, 16};
  c.n_envs = 3;
  c.target_update_interval = 100;
  c.eval_freq = 0;
  c.eval_episodes = 2;
  return c;
}

// Every Phi(s) and Phi(s') cached in an acrobot-restricted DQN buffer
// equals a fresh batched evaluation of the stored s and s'.
void expect_cached_potentials_are_fresh(const ReplayBuffer& buffer, const SourceModel& source, const ZSet& z) {
  ShapingPotential fresh(source, z, task_by_name("acrobot-restricted"));
  const auto size = static_cast<Eigen::Index>(buffer.size());
  Eigen::MatrixXf obs = columns_of(buffer.obs(), size, 6);
  Eigen::MatrixXf next_obs = columns_of(buffer.next_obs(), size, 6);
  Eigen::VectorXf phi(size), phi_next(size);
  fresh.evaluate(obs, Eigen::MatrixXf(0, size), phi);
  fresh.evaluate(next_obs, Eigen::MatrixXf(0, size), phi_next);
  for (Eigen::Index i = 0; i < size; ++i) {
    EXPECT_EQ(buffer.phi()[i], phi(i)) << "slot " << i;
    EXPECT_EQ(buffer.phi_next()[i], phi_next(i)) << "slot " << i;
  }
}

// Phi(s) and Phi(s') are computed as transitions enter the buffer; the
// carried-over Phi(s) must equal a fresh evaluation of every stored s,
// across resets, and Phi(s') of every stored s' (final observations kept).
TEST(DqnShaping, BufferCachesThePotentialsOfEveryStoredTransition) {
  RandomStream rng(13);
  const SourceModel source = in_memory_source("dqn", "acrobot", Mlp<float>({6, 16, 3}, rng));
  const ZSet z = random_z(source, 30, 6);
  Transfer transfer;
  transfer.spec = parse_method("shaping");
  transfer.potential.emplace(source, z, task_by_name("acrobot-restricted"));
  const DqnRun run = train_dqn(tiny_dqn(1500), task_by_name("acrobot-restricted"), 3, {}, &transfer);
  const ReplayBuffer& buffer = *run.buffer;
  ASSERT_TRUE(buffer.spec().potentials);
  ASSERT_GT(run.curves.episodes.size(), 2u) << "the test needs resets inside the buffer";
  expect_cached_potentials_are_fresh(buffer, source, z);
}

// The same when a collection phase (train_freq 4 x 3 envs) is longer than
// the buffer (5 slots): the potentials are then written step by step.
TEST(DqnShaping, PotentialsStayRightWhenAPhaseOutgrowsTheBuffer) {
  RandomStream rng(29);
  const SourceModel source = in_memory_source("dqn", "acrobot", Mlp<float>({6, 16, 3}, rng));
  const ZSet z = random_z(source, 30, 6);
  Transfer transfer;
  transfer.spec = parse_method("shaping");
  transfer.potential.emplace(source, z, task_by_name("acrobot-restricted"));
  DqnConfig c = tiny_dqn(1500);
  c.buffer_size = 5;
  c.batch_size = 4;
  const DqnRun run = train_dqn(c, task_by_name("acrobot-restricted"), 3, {}, &transfer);
  const ReplayBuffer& buffer = *run.buffer;
  ASSERT_EQ(buffer.size(), 5u);
  expect_cached_potentials_are_fresh(buffer, source, z);
}

TEST(ReplayPotentials, SetPotentialsChecksTheBufferAndTheSlot) {
  ReplayBuffer plain(ReplaySpec{.capacity = 4, .obs_dim = 1});
  expect_error<std::logic_error>([&] { plain.set_potentials(0, 1, 2); }, {"keeps no potentials"});
  ReplayBuffer cached(ReplaySpec{.capacity = 4, .obs_dim = 1, .potentials = true});
  const float o[1] = {0.5f};
  cached.add({.obs = o, .next_obs = o, .phi = 0, .phi_next = 0});
  cached.set_potentials(0, 1.5f, -2.5f);
  EXPECT_EQ(cached.phi()[0], 1.5f);
  EXPECT_EQ(cached.phi_next()[0], -2.5f);
  expect_error<std::out_of_range>([&] { cached.set_potentials(1, 1, 2); }, {"slot 1 is not filled (size 1)"});
}

// Acrobot pays -1 per step that does not reach the goal: a raw return is
// -length (truncated) or -(length - 1) (terminated), whatever the shaping.
TEST(DqnShaping, CurvesRecordRawReturnsAndTheBufferRawRewards) {
  RandomStream rng(17);
  const SourceModel source = in_memory_source("dqn", "acrobot", Mlp<float>({6, 16, 3}, rng));
  Transfer transfer;
  transfer.spec = parse_method("shaping");
  transfer.shaping_scale = 10;  // large, so that shaped returns could not pass for raw ones
  transfer.potential.emplace(source, random_z(source, 30, 6), task_by_name("acrobot-restricted"));
  const DqnRun run = train_dqn(tiny_dqn(3000), task_by_name("acrobot-restricted"), 4, {}, &transfer);
  for (const auto& e : run.curves.episodes)
    EXPECT_TRUE(e.episode_return == -e.length || e.episode_return == -(e.length - 1)) << e.episode_return;
  for (std::size_t i = 0; i < run.buffer->size(); ++i) {
    const float r = run.buffer->rewards()[i];
    ASSERT_TRUE(r == -1.0f || r == 0.0f) << r;
  }
}

TEST(DqnShaping, ARunIsAPureFunctionOfItsInputs) {
  RandomStream rng(19);
  const SourceModel source = in_memory_source("dqn", "acrobot", Mlp<float>({6, 16, 3}, rng));
  const ZSet z = random_z(source, 30, 6);
  const auto train = [&] {
    Transfer transfer;
    transfer.spec = parse_method("shaping");
    transfer.potential.emplace(source, z, task_by_name("acrobot-restricted"));
    return train_dqn(tiny_dqn(1200), task_by_name("acrobot-restricted"), 5, {}, &transfer);
  };
  const DqnRun a = train(), b = train();
  EXPECT_EQ(a.agent->q_network().parameters(), b.agent->q_network().parameters());
  // And shaping changes learning (it is not silently ignored).
  const DqnRun plain = train_dqn(tiny_dqn(1200), task_by_name("acrobot-restricted"), 5);
  EXPECT_NE(a.agent->q_network().parameters(), plain.agent->q_network().parameters());
}

// ---- TD3 / DDPG -----------------------------------------------------------------------

ActorCriticConfig tiny_td3(std::int64_t steps) {
  ActorCriticConfig c = actor_critic_defaults("td3");
  c.total_timesteps = steps;
  c.buffer_size = steps;
  c.learning_starts = 100;
  c.batch_size = 16;
  c.train_freq = 1;
  c.train_freq_unit = "step";
  c.gradient_steps = 1;
  c.net_arch_actor = {16, 16};
  c.net_arch_critic = {16, 16};
  c.eval_freq = 0;
  c.eval_episodes = 2;
  return c;
}

SourceModel pendulum_source(std::uint64_t seed) {
  RandomStream rng(seed);
  Mlp<float> critic({4, 12, 1}, rng), actor({3, 12, 1}, rng);
  return in_memory_source("td3", "pendulum", std::move(critic), std::move(actor));
}

TEST(ActorCriticShaping, TargetIsTheRawTargetPlusTheShapingTermAtTheBootstrappedAction) {
  const SourceModel source = pendulum_source(21);
  ShapingPotential potential(source, random_z(source, 25, 7), task_by_name("pendulum-restricted"));
  ShapingPotential check(source, random_z(source, 25, 7), task_by_name("pendulum-restricted"));
  const ActorCriticConfig config = tiny_td3(100);
  ActorCriticAgent<float> plain(config, 3, task_by_name("pendulum-restricted"), 8);
  ActorCriticAgent<float> shaped(config, 3, task_by_name("pendulum-restricted"), 8);
  shaped.enable_shaping(&potential, 1.0);
  RandomStream data(9);
  Minibatch m;
  const Eigen::Index b = 5;
  m.obs.resize(3, b);
  m.next_obs.resize(3, b);
  m.actions.resize(1, b);
  for (Eigen::Index i = 0; i < m.obs.size(); ++i) {
    m.obs.data()[i] = static_cast<float>(data.next_uniform(-1, 1));
    m.next_obs.data()[i] = static_cast<float>(data.next_uniform(-1, 1));
  }
  for (Eigen::Index j = 0; j < b; ++j) m.actions(j) = static_cast<float>(data.next_uniform(0, 2));
  m.rewards = Eigen::RowVectorXf::Constant(b, -3.0f);
  m.terminated = Eigen::RowVectorXf::Zero(b);
  m.terminated(1) = 1.0f;
  Eigen::VectorXf phi(b);
  check.evaluate(m.obs, m.actions, phi);
  m.phi = phi.transpose();
  m.phi_next = Eigen::RowVectorXf::Zero(b);
  RandomStream rng_plain(10), rng_shaped(10);  // the same smoothing noise
  plain.train_step(m, rng_plain);
  shaped.train_step(m, rng_shaped);
  // The bootstrapped action: the target actor's smoothed output, mapped. Both
  // agents drew the same noise, so recompute it from a third identical agent.
  ActorCriticAgent<float> probe(config, 3, task_by_name("pendulum-restricted"), 8);
  RandomStream rng_probe(10);
  ActorCriticMatrix<float> target;
  probe.td_target(m.next_obs, m.rewards, m.terminated, rng_probe, target);
  // td_target drew the same noise; rebuild the torques the same way.
  RandomStream rng_noise(10);
  ActorCriticMatrix<float> y(1, b);
  MlpScratch<float> scratch;
  infer_tanh<float>(probe.target_actor(), m.next_obs, y, scratch);
  add_target_policy_noise<float>(y, config.target_policy_noise, config.target_noise_clip, rng_noise);
  Eigen::MatrixXf next_torques(1, b);
  for (Eigen::Index j = 0; j < b; ++j) next_torques(0, j) = static_cast<float>(probe.action_map().torque(y(0, j)));
  Eigen::VectorXf phi_next(b);
  check.evaluate(m.next_obs, next_torques, phi_next);
  for (Eigen::Index j = 0; j < b; ++j) {
    EXPECT_EQ(plain.last_td_target()(0, j), target(0, j));
    const double f = 0.99 * (1 - m.terminated(j)) * phi_next(j) - phi(j);
    EXPECT_NEAR(shaped.last_td_target()(0, j), plain.last_td_target()(0, j) + f, 1e-5) << j;
  }
}

TEST(ActorCriticShaping, BufferCachesPhiOfTheCommandedTorqueAndReturnsStayRaw) {
  const SourceModel source = pendulum_source(23);
  const ZSet z = random_z(source, 25, 8);
  Transfer transfer;
  transfer.spec = parse_method("shaping");
  transfer.potential.emplace(source, z, task_by_name("pendulum-restricted"));
  const ActorCriticRun run = train_actor_critic(tiny_td3(600), task_by_name("pendulum-restricted"), 6, {}, &transfer);
  const ReplayBuffer& buffer = *run.buffer;
  ASSERT_TRUE(buffer.spec().potentials);
  const auto size = static_cast<Eigen::Index>(buffer.size());
  Eigen::MatrixXf obs = columns_of(buffer.obs(), size, 3);
  // The buffer holds scaled actions y; the potential reads the torque they command.
  const UnitActionMap map(task_by_name("pendulum-restricted"));
  Eigen::MatrixXf torques(1, size);
  for (Eigen::Index i = 0; i < size; ++i) torques(0, i) = static_cast<float>(map.torque(buffer.actions()[i]));
  ShapingPotential fresh(source, z, task_by_name("pendulum-restricted"));
  Eigen::VectorXf phi(size);
  fresh.evaluate(obs, torques, phi);
  for (Eigen::Index i = 0; i < size; ++i) ASSERT_EQ(buffer.phi()[i], phi(i)) << "slot " << i;
  // Raw returns: the sum of the raw rewards the buffer stored per episode
  // (three 200-step episodes, nothing overwritten).
  ASSERT_EQ(run.curves.episodes.size(), 3u);
  for (std::size_t e = 0; e < 3; ++e) {
    double sum = 0;
    for (std::size_t i = 200 * e; i < 200 * (e + 1); ++i) sum += buffer.rewards()[i];
    EXPECT_NEAR(run.curves.episodes[e].episode_return, sum, 1e-3 * std::abs(sum));
  }
}

// ---- The methods ---------------------------------------------------------------------

TEST(Methods, NamesAndTheirInputs) {
  EXPECT_EQ(method_names(), (std::vector<std::string>{"scratch", "direct", "shaping", "direct+shaping"}));
  expect_error<std::invalid_argument>([] { parse_method("transfer"); },
                                      {"unknown method 'transfer'; known methods: scratch, direct, shaping, direct+shaping"});
  const Task target = task_by_name("acrobot-restricted");
  const TargetLearner dqn = target_learner(DqnConfig{});
  TargetLearner dqn_8 = dqn;
  dqn_8.net_arch = {8};  // the source's hidden widths
  const TargetLearner td3 = target_learner(actor_critic_defaults("td3"));
  expect_error<std::invalid_argument>([&] { make_transfer("shaping", dqn, target, nullptr, nullptr, 0); },
                                      {"method 'shaping' needs a source model (--source)"});
  const SourceModel source = in_memory_source("dqn", "acrobot", constant_embedding_q_net());
  expect_error<std::invalid_argument>([&] { make_transfer("shaping", dqn, target, &source, nullptr, 0); },
                                      {"needs a Z file (--z)"});
  expect_error<std::invalid_argument>([&] { make_transfer("direct", td3, target, &source, nullptr, 0); },
                                      {"the target learns with td3, the source model in-memory dqn source was trained with dqn"});
  EXPECT_FALSE(make_transfer("scratch", dqn, target, nullptr, nullptr, 0).potential);
  const ZSet z = random_z(source, 5, 1);
  const Transfer both = make_transfer("direct+shaping", dqn_8, target, &source, &z, 0);
  EXPECT_TRUE(both.potential);
  ASSERT_TRUE(both.initial_q);
  EXPECT_EQ(both.initial_q->output_size(), 2);
  EXPECT_EQ(both.source_hash, source.model_hash);
}

}  // namespace
}  // namespace qshape
