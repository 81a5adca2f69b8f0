// Tests of the transfer methods' building blocks: user-defined tasks (task
// files, find_task), the task stored in run files, and the direct method's
// weights (direct_transfer.hpp).
#include "qshape/core/eigen.hpp"

#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <fstream>

#include "qshape/agents/actor_critic.hpp"
#include "qshape/core/algo.hpp"
#include "qshape/agents/dqn.hpp"
#include "qshape/transfer/direct_transfer.hpp"
#include "qshape/transfer/transfer.hpp"
#include "qshape/io/hdf5_io.hpp"
#include "qshape/core/rng.hpp"
#include "qshape/io/run_file.hpp"
#include "qshape/transfer/source_model.hpp"
#include "qshape/envs/task.hpp"
#include "qshape/io/task_file.hpp"
#include "test_support.hpp"

namespace qshape {
namespace {

using testing::expect_error;

// A randomly initialised net of these sizes.
Mlp<float> random_net(std::vector<Eigen::Index> sizes, std::uint64_t seed) {
  RandomStream rng(stream_key(seed, 0, 99));
  return Mlp<float>(std::move(sizes), rng);
}

// Exact (bit-for-bit) equality of two float matrices of the same shape.
template <class A, class B>
bool identical(const A& a, const B& b) {
  if (a.rows() != b.rows() || a.cols() != b.cols()) return false;
  for (Eigen::Index j = 0; j < a.cols(); ++j)
    for (Eigen::Index i = 0; i < a.rows(); ++i)
      if (std::bit_cast<std::uint32_t>(a(i, j)) != std::bit_cast<std::uint32_t>(b(i, j))) return false;
  return true;
}

void expect_hidden_layers_identical(const Mlp<float>& a, const Mlp<float>& b) {
  ASSERT_EQ(a.num_layers(), b.num_layers());
  for (int l = 0; l + 1 < a.num_layers(); ++l) {
    EXPECT_TRUE(identical(a.weight(l), b.weight(l))) << "layer " << l;
    EXPECT_TRUE(identical(a.bias(l), b.bias(l))) << "layer " << l;
  }
}

// ---- direct: DQN ------------------------------------------------------------------

TEST(DirectQNetwork, SubsetTargetKeepsTheRowsOfItsTorquesExactly) {
  const Mlp<float> source = random_net({6, 16, 8, 3}, 1);
  const Mlp<float> q = direct_q_network(source, task_by_name("acrobot").action_space,
                                        task_by_name("acrobot-restricted").action_space, 7);
  EXPECT_EQ(q.sizes(), (std::vector<Eigen::Index>{6, 16, 8, 2}));
  expect_hidden_layers_identical(q, source);
  // acrobot {-1, 0, 1} -> restricted {-1, 1}: source rows 0 and 2.
  EXPECT_TRUE(identical(q.weight(2).row(0), source.weight(2).row(0)));
  EXPECT_TRUE(identical(q.weight(2).row(1), source.weight(2).row(2)));
  EXPECT_EQ(std::bit_cast<std::uint32_t>(q.bias(2)(0)), std::bit_cast<std::uint32_t>(source.bias(2)(0)));
  EXPECT_EQ(std::bit_cast<std::uint32_t>(q.bias(2)(1)), std::bit_cast<std::uint32_t>(source.bias(2)(2)));
  EXPECT_EQ(direct_row_map(task_by_name("acrobot").action_space, task_by_name("acrobot-restricted").action_space),
            (std::vector<long long>{0, 2}));
}

TEST(DirectQNetwork, RowsAreMatchedByTorqueValueNotByIndex) {
  const Mlp<float> source = random_net({6, 8, 3}, 2);
  const Mlp<float> q =
      direct_q_network(source, ActionSpace::discrete({-1, 0, 1}), ActionSpace::discrete({1, -1, 0}), 3);
  EXPECT_TRUE(identical(q.weight(1).row(0), source.weight(1).row(2)));
  EXPECT_TRUE(identical(q.weight(1).row(1), source.weight(1).row(0)));
  EXPECT_TRUE(identical(q.weight(1).row(2), source.weight(1).row(1)));
  EXPECT_TRUE(identical(q.bias(1), (Eigen::Vector3f{source.bias(1)(2), source.bias(1)(0), source.bias(1)(1)})));
}

TEST(DirectQNetwork, SupersetTargetCopiesMatchingRowsAndDrawsFreshOnesWithinTheInitBound) {
  const Mlp<float> source = random_net({6, 16, 8, 3}, 4);
  const auto& from = task_by_name("acrobot").action_space;
  const auto& to = task_by_name("acrobot-expanded").action_space;  // {-1, -0.5, 0, 0.5, 1}
  const Mlp<float> q = direct_q_network(source, from, to, 11);
  ASSERT_EQ(q.output_size(), 5);
  expect_hidden_layers_identical(q, source);
  EXPECT_EQ(direct_row_map(from, to), (std::vector<long long>{0, -1, 1, -1, 2}));
  for (const auto& [target_row, source_row] : {std::pair{0, 0}, std::pair{2, 1}, std::pair{4, 2}}) {
    EXPECT_TRUE(identical(q.weight(2).row(target_row), source.weight(2).row(source_row)));
    EXPECT_EQ(q.bias(2)(target_row), source.bias(2)(source_row));
  }
  // Fresh rows -0.5 and 0.5: nn.Linear init, uniform in +-1/sqrt(8).
  const double bound = 1.0 / std::sqrt(8.0);
  for (const int k : {1, 3}) {
    EXPECT_LE(q.weight(2).row(k).cwiseAbs().maxCoeff(), static_cast<float>(bound));
    EXPECT_LE(std::abs(q.bias(2)(k)), static_cast<float>(bound));
    EXPECT_GT(q.weight(2).row(k).cwiseAbs().maxCoeff(), 0.0f);
    // The documented stream: stream_key(seed, k, kDirectInitDomain), weights in column order, then the bias.
    RandomStream rng(stream_key(11, static_cast<std::uint64_t>(k), kDirectInitDomain));
    for (Eigen::Index c = 0; c < 8; ++c) EXPECT_EQ(q.weight(2)(k, c), static_cast<float>(rng.next_uniform(-bound, bound)));
    EXPECT_EQ(q.bias(2)(k), static_cast<float>(rng.next_uniform(-bound, bound)));
  }
  EXPECT_FALSE(identical(q.weight(2).row(1), q.weight(2).row(3)));
  // Deterministic in the seed, and another seed gives other fresh rows (and the same copied ones).
  const Mlp<float> again = direct_q_network(source, from, to, 11);
  EXPECT_TRUE(identical(again.parameters(), q.parameters()));
  const Mlp<float> other = direct_q_network(source, from, to, 12);
  EXPECT_FALSE(identical(other.weight(2).row(1), q.weight(2).row(1)));
  EXPECT_TRUE(identical(other.weight(2).row(0), q.weight(2).row(0)));
}

TEST(DirectQNetwork, TorquesMatchWithinARelativeTolerance) {
  EXPECT_TRUE(torques_match(0.5, 0.5));
  EXPECT_TRUE(torques_match(0.1 + 0.2, 0.3));  // 5.5e-17 apart
  EXPECT_TRUE(torques_match(1e6, 1e6 + 1e-4));
  EXPECT_FALSE(torques_match(0.5, 0.5 + 1e-8));
  EXPECT_FALSE(torques_match(-1, 1));
}

TEST(DirectQNetwork, RefusesATargetThatSharesNoTorqueNamingBothSpaces) {
  const Mlp<float> source = random_net({6, 8, 3}, 5);
  expect_error<std::invalid_argument>(
      [&] { direct_q_network(source, ActionSpace::discrete({-1, 0, 1}), ActionSpace::discrete({-2, 2}), 1); },
      {"shares no torque", "Discrete{-1, 0, 1}", "Discrete{-2, 2}"});
}

TEST(DirectQNetwork, RefusesContinuousSpacesAndMismatchedNetworks) {
  const Mlp<float> source = random_net({6, 8, 3}, 6);
  const auto& acrobot = task_by_name("acrobot");
  expect_error<std::invalid_argument>(
      [&] { direct_q_network(source, acrobot.action_space, task_by_name("pendulum").action_space, 1); },
      {"discrete", "Discrete{-1, 0, 1}", "Box[-2, 2]"});
  expect_error<std::invalid_argument>(
      [&] { direct_q_network(source, task_by_name("pendulum").action_space, acrobot.action_space, 1); },
      {"Box[-2, 2]", "Discrete{-1, 0, 1}"});
  expect_error<std::invalid_argument>(
      [&] { direct_q_network(random_net({6, 8, 5}, 1), acrobot.action_space, acrobot.action_space, 1); },
      {"[6, 8, 5]", "5 outputs", "Discrete{-1, 0, 1}", "3 actions"});
  expect_error<std::invalid_argument>(
      [&] { direct_q_network(random_net({6, 3}, 1), acrobot.action_space, acrobot.action_space, 1); },
      {"no hidden layer"});
  // Between tasks, the observation size and the family are checked too.
  expect_error<std::invalid_argument>(
      [&] { direct_q_network(random_net({5, 8, 3}, 1), acrobot, task_by_name("acrobot-restricted"), 1); },
      {"reads 5 observations", "acrobot-restricted", "6"});
  expect_error<std::invalid_argument>(
      [&] { direct_q_network(source, task_by_name("pendulum"), acrobot, 1); }, {"pendulum", "acrobot"});
  EXPECT_EQ(direct_q_network(source, acrobot, task_by_name("acrobot-restricted"), 1).output_size(), 2);
}

TEST(DirectQNetwork, NetArchCheckNamesBothSides) {
  const Mlp<float> source = random_net({6, 64, 64, 3}, 6);
  EXPECT_NO_THROW(check_direct_net_arch(source, {64, 64}, "q_network"));
  expect_error<std::invalid_argument>([&] { check_direct_net_arch(source, {256, 256}, "q_network"); },
                                      {"q_network", "[64, 64]", "net_arch is [256, 256]"});
  expect_error<std::invalid_argument>([&] { check_direct_net_arch(source, {64}, "q_network"); }, {"[64]"});
}

// ---- direct: actor-critic -----------------------------------------------------

struct ActorCriticSource {
  Mlp<float> actor = random_net({3, 16, 8, 1}, 21);
  std::vector<Mlp<float>> critics{random_net({4, 16, 8, 1}, 22), random_net({4, 16, 8, 1}, 23)};
};

TEST(DirectActorCritic, CopiesActorAndCriticsAsTheyAre) {
  const ActorCriticSource s;
  const auto& source_space = task_by_name("pendulum").action_space;
  for (const char* target : {"pendulum-restricted", "pendulum-disjoint", "pendulum"}) {
    EXPECT_NO_THROW(check_direct_actor_critic(s.actor, s.critics, task_by_name(target)));
    const auto nets = direct_actor_critic(s.actor, s.critics, source_space, task_by_name(target), {16, 8}, {16, 8}, 2);
    EXPECT_TRUE(identical(nets.actor.parameters(), s.actor.parameters()));
    ASSERT_EQ(nets.critics.size(), 2u);
    for (std::size_t i = 0; i < 2; ++i) EXPECT_TRUE(identical(nets.critics[i].parameters(), s.critics[i].parameters()));
  }
}

TEST(DirectActorCritic, Td3SourceForADdpgTargetKeepsCritic0AndTheReverseIsRefused) {
  const ActorCriticSource s;
  const auto& space = task_by_name("pendulum").action_space;
  const Task target = task_by_name("pendulum-restricted");
  const auto nets = direct_actor_critic(s.actor, s.critics, space, target, {16, 8}, {16, 8}, 1);
  ASSERT_EQ(nets.critics.size(), 1u);
  EXPECT_TRUE(identical(nets.critics[0].parameters(), s.critics[0].parameters()));
  expect_error<std::invalid_argument>(
      [&] { direct_actor_critic(s.actor, {s.critics[0]}, space, target, {16, 8}, {16, 8}, 2); },
      {"source has 1 critic", "needs 2", "td3 source"});
}

TEST(DirectActorCritic, RefusesMismatchesNamingBothSides) {
  const ActorCriticSource s;
  const auto& space = task_by_name("pendulum").action_space;
  const Task target = task_by_name("pendulum-restricted");
  expect_error<std::invalid_argument>([&] { check_direct_actor_critic(s.actor, s.critics, task_by_name("acrobot")); },
                                      {"continuous target", "acrobot", "Discrete{-1, 0, 1}"});
  expect_error<std::invalid_argument>(
      [&] { check_direct_actor_critic(random_net({6, 16, 1}, 1), s.critics, target); },
      {"source actor [6, 16, 1]", "pendulum-restricted", "3 -> 1"});
  expect_error<std::invalid_argument>(
      [&] { check_direct_actor_critic(s.actor, {random_net({3, 16, 1}, 1)}, target); },
      {"critic_0 [3, 16, 1]", "pendulum-restricted", "4 -> 1"});
  expect_error<std::invalid_argument>(
      [&] { check_direct_actor_critic(s.actor, {s.critics[0], random_net({4, 32, 1}, 1)}, target); },
      {"critic_0 [4, 16, 8, 1]", "critic_1 [4, 32, 1]"});
  expect_error<std::invalid_argument>([&] { check_direct_actor_critic(s.actor, {}, target); }, {"no source critic"});
  expect_error<std::invalid_argument>(
      [&] { direct_actor_critic(s.actor, s.critics, task_by_name("acrobot").action_space, target, {16, 8}, {16, 8}, 2); },
      {"Discrete{-1, 0, 1}", "DQN source", "pendulum-restricted"});
  expect_error<std::invalid_argument>(
      [&] { direct_actor_critic(s.actor, s.critics, space, target, {400, 300}, {16, 8}, 2); },
      {"source actor has hidden layers [16, 8]", "net_arch_actor is [400, 300]"});
  expect_error<std::invalid_argument>(
      [&] { direct_actor_critic(s.actor, s.critics, space, target, {16, 8}, {16}, 2); },
      {"critic_0 has hidden layers [16, 8]", "net_arch_critic is [16]"});
}

// ---- Task files ---------------------------------------------------------------

class TaskFileTest : public testing::TempDirTest {
 protected:
  std::string write(const std::string& name, const std::string& text) const {
    const auto path = file(name).string();
    std::ofstream(path) << text;
    return path;
  }
};

TEST_F(TaskFileTest, ReadsTheTasksInFileOrder) {
  const auto path = write("tasks.toml",
                          "# two user tasks\n"
                          "[task.pendulum-positive]\n"
                          "env = \"pendulum\"\n"
                          "intervals = [[0.5, 2.0]]\n"
                          "\n"
                          "[task.acrobot-strong]\n"
                          "env = \"acrobot\"\n"
                          "torques = [-2.0, 0, 2.0]\n"
                          "[task.pendulum-gaps]\n"
                          "env = \"pendulum\"\n"
                          "intervals = [[-2, -1.5], [-0.5, 0.5], [1.5, 2]]\n");
  const auto tasks = read_task_file(path);
  ASSERT_EQ(tasks.size(), 3u);
  EXPECT_EQ(tasks[0].name, "pendulum-positive");
  EXPECT_EQ(tasks[0].family, EnvFamily::Pendulum);
  ASSERT_EQ(tasks[0].action_space.intervals().size(), 1u);
  EXPECT_EQ(tasks[0].action_space.intervals()[0].low, 0.5);
  EXPECT_EQ(tasks[0].action_space.intervals()[0].high, 2.0);
  EXPECT_EQ(tasks[1].name, "acrobot-strong");
  EXPECT_EQ(tasks[1].family, EnvFamily::Acrobot);
  EXPECT_TRUE(tasks[1].action_space.is_discrete());
  EXPECT_EQ(tasks[1].action_space.torques(), (std::vector<double>{-2, 0, 2}));
  EXPECT_EQ(tasks[1].obs_dim(), 6u);
  EXPECT_EQ(tasks[2].action_space.describe(), "Box[-2, -1.5] U [-0.5, 0.5] U [1.5, 2]");
  EXPECT_EQ(parse_task_toml("[task.a]\nenv = \"acrobot\"\ntorques = [1]\n", "inline").front(),
            make_task("a", EnvFamily::Acrobot, ActionSpace::discrete({1})));
}

TEST_F(TaskFileTest, ShippedExampleParses) {
  const auto tasks = read_task_file(std::string(QSHAPE_DATA_DIR) + "/tasks/example.toml");
  ASSERT_GE(tasks.size(), 2u);
  for (const auto& task : tasks) EXPECT_NO_THROW(find_task(task.name, tasks));
}

TEST_F(TaskFileTest, EveryErrorNamesFileAndLine) {
  struct Case {
    std::string text;
    int line;
    std::vector<std::string> parts;
  };
  const std::string head = "# user tasks\n[task.t]\n";  // the table header is line 2
  const std::vector<Case> cases = {
      {head + "env = \"acrobot\"\ntorques = [1.0]\ncolour = \"red\"\n", 5, {"unknown key 'colour'", "env, torques, intervals"}},
      {head + "env = \"acrobot\"\ntorques = [1.0]\nintervals = [[0, 1]]\n", 5, {"both torques", "intervals"}},
      {head + "env = \"acrobot\"\n", 2, {"needs torques", "intervals"}},
      {head + "torques = [1.0]\n", 2, {"needs env"}},
      {head + "env = \"cartpole\"\ntorques = [1.0]\n", 3, {"unknown environment 'cartpole'", "acrobot, pendulum"}},
      {head + "env = 3\ntorques = [1.0]\n", 3, {"env must be a string", "an integer"}},
      {head + "env = \"pendulum\"\ntorques = [-1.0, 2.5]\n", 4, {"torque 2.5 leaves the pendulum's torque range [-2, 2]"}},
      {head + "env = \"acrobot\"\nintervals = [[0, 1]]\n", 4, {"acrobot is discrete", "not intervals"}},
      {head + "env = \"acrobot\"\ntorques = []\n", 4, {"torques must not be empty"}},
      {head + "env = \"pendulum\"\nintervals = []\n", 4, {"intervals must not be empty"}},
      {head + "env = \"acrobot\"\ntorques = [1.0, \"two\"]\n", 4, {"torque 1 must be a number", "a string"}},
      {head + "env = \"acrobot\"\ntorques = 1.0\n", 4, {"torques must be a list", "a float"}},
      {head + "env = \"acrobot\"\ntorques = [\n  -1.0,\n  true,\n]\n", 6, {"torque 1 must be a number", "a boolean"}},
      {head + "env = \"acrobot\"\ntorques = [-1.0, 0.0, -1.0]\n", 4, {"torque -1 appears twice", "actions 0 and 2"}},
      {head + "env = \"acrobot\"\ntorques = [nan]\n", 4, {"torque 0 is nan"}},
      {head + "env = \"pendulum\"\nintervals = [[0.5, 2.5]]\n", 4, {"[0.5, 2.5]", "torque range [-2, 2]", "clip"}},
      {head + "env = \"pendulum\"\nintervals = [[-3, 0]]\n", 4, {"[-3, 0]", "[-2, 2]"}},
      {head + "env = \"pendulum\"\nintervals = [[1, 1]]\n", 4, {"[1, 1]", "low must be below high"}},
      {head + "env = \"pendulum\"\nintervals = [[1, 0]]\n", 4, {"[1, 0]", "low <= high"}},
      {head + "env = \"pendulum\"\nintervals = [[0, 1], [0.5, 2]]\n", 4, {"increasing and disjoint"}},
      {head + "env = \"pendulum\"\nintervals = [[0, 1, 2]]\n", 4, {"interval 0 must be a [low, high] pair", "list of 3"}},
      {head + "env = \"pendulum\"\nintervals = [0.5, 2.0]\n", 4, {"interval 0 must be a [low, high] pair", "a float"}},
      {head + "env = \"pendulum\"\nintervals = [[0, \"x\"]]\n", 4, {"interval 0 high must be a number"}},
      {"\n[task.acrobot]\nenv = \"acrobot\"\ntorques = [-2.0, 2.0]\n", 2, {"'acrobot' shadows the built-in task"}},
      {"\n\n[task.\"two words\"]\nenv = \"acrobot\"\ntorques = [1.0]\n", 3, {"'two words'", "letters, digits"}},
      {"[task.a]\nenv = \"acrobot\"\ntorques = [1.0]\n[other]\nx = 1\n", 4, {"unknown key 'other'", "[task.<name>]"}},
      {"[task.a]\nenv = \"acrobot\"\ntorques = [1.0]\n[task.a]\nenv = \"acrobot\"\n", 4, {}},  // TOML: redefined table
      {"task = 3\n", 1, {"'task' must hold tables"}},
      {"[task]\na = 1\n", 2, {"task 'a' must be a table"}},
      {"# nothing\n", 1, {"defines no task"}},
      {"[task.a\n", 1, {}},  // TOML syntax error
  };
  for (std::size_t i = 0; i < cases.size(); ++i) {
    const auto& c = cases[i];
    const auto path = write("bad_" + std::to_string(i) + ".toml", c.text);
    SCOPED_TRACE("case " + std::to_string(i) + ":\n" + c.text);
    try {
      read_task_file(path);
      ADD_FAILURE() << "no exception";
    } catch (const std::invalid_argument& e) {
      const std::string message = e.what();
      EXPECT_EQ(message.rfind(path + ":" + std::to_string(c.line) + ": ", 0), 0u) << message;
      for (const auto& part : c.parts) EXPECT_NE(message.find(part), std::string::npos) << message;
    }
    // The same text through parse_task_toml names its origin.
    expect_error<std::invalid_argument>([&] { parse_task_toml(c.text, "grid.toml"); },
                                        {"grid.toml:" + std::to_string(c.line) + ": "});
  }
  expect_error<std::invalid_argument>([&] { read_task_file(file("missing.toml").string()); },
                                      {"cannot open task file", "missing.toml"});
}

TEST(FindTask, BuiltInsFirstThenUserTasksAndUnknownListsEveryName) {
  const std::vector<Task> user{make_task("acrobot-strong", EnvFamily::Acrobot, ActionSpace::discrete({-2, 0, 2})),
                               {"acrobot", EnvFamily::Acrobot, ActionSpace::discrete({-5, 5})}};
  EXPECT_EQ(find_task("acrobot-strong", user), user[0]);
  EXPECT_EQ(find_task("acrobot", user), task_by_name("acrobot"));  // a built-in wins
  EXPECT_EQ(find_task("pendulum-restricted"), task_by_name("pendulum-restricted"));
  expect_error<std::invalid_argument>([&] { find_task("cartpole", user); },
                                      {"unknown task 'cartpole'", "acrobot-restricted", "pendulum-disjoint",
                                       "acrobot-strong"});
}

TEST(MakeTask, ValidatesTheSpaceAgainstTheFamily) {
  EXPECT_NO_THROW(make_task("big", EnvFamily::Acrobot, ActionSpace::discrete({-100, 100})));
  EXPECT_NO_THROW(make_task("full", EnvFamily::Pendulum, ActionSpace::continuous({{-2, 2}})));
  EXPECT_NO_THROW(make_task("table", EnvFamily::Pendulum, ActionSpace::discrete({-2, 0.5, 2})));
  expect_error<std::invalid_argument>([] { make_task("p", EnvFamily::Pendulum, ActionSpace::discrete({1, 2.5})); },
                                      {"task 'p'", "torque 2.5 leaves the pendulum's torque range [-2, 2]"});
  expect_error<std::invalid_argument>([] { make_task("a", EnvFamily::Acrobot, ActionSpace::continuous({{0, 1}})); },
                                      {"task 'a'", "needs a torque table"});
  expect_error<std::invalid_argument>([] { make_task("", EnvFamily::Acrobot, ActionSpace::discrete({1})); },
                                      {"non-empty"});
  EXPECT_DOUBLE_EQ(pendulum_torque_limit(), 2.0);
}

// ---- The algorithms' table ---------------------------------------------------------

TEST(AlgoTraits, OneRowPerAlgorithmAndNamesRoundTrip) {
  EXPECT_EQ(algo_names(), (std::vector<std::string>{"dqn", "td3", "ddpg"}));
  for (const auto& name : algo_names()) EXPECT_EQ(algo_traits(algo_by_name(name)).name, name);
  const AlgoTraits& dqn = algo_traits(Algo::Dqn);
  EXPECT_TRUE(dqn.discrete);
  EXPECT_EQ(dqn.networks, std::vector<std::string>{"q_network"});
  EXPECT_EQ(dqn.embedding_network, "q_network");
  EXPECT_EQ(algo_traits(Algo::Td3).num_critics, 2u);
  EXPECT_EQ(algo_traits(Algo::Ddpg).networks, (std::vector<std::string>{"actor", "critic_0"}));
  EXPECT_EQ(actor_critic_defaults("ddpg").num_critics(), 1u);
  expect_error<std::invalid_argument>([] { algo_by_name("ppo"); }, {"unknown algo 'ppo'", "dqn, td3, ddpg"});
}

// ---- direct:carry: the source's optimiser state ------------------------------------

// An Adam state of net's shape with distinct entries (v >= 0).
AdamState<float> distinct_state(const Mlp<float>& net, std::int64_t step) {
  const Eigen::Index n = net.parameter_count();
  AdamState<float> state{Eigen::VectorXf(n), Eigen::VectorXf(n), step};
  for (Eigen::Index i = 0; i < n; ++i) {
    state.first_moment[i] = 0.001f * static_cast<float>(i) - 0.5f;
    state.second_moment[i] = 0.0001f * static_cast<float>(i + 1);
  }
  return state;
}

TEST(DirectOptimizer, DqnMomentsFollowTheOutputRowsAndFreshRowsStartAtZero) {
  const Mlp<float> source = random_net({6, 8, 3}, 41);
  const AdamState<float> state = distinct_state(source, 1234);
  const ActionSpace from = ActionSpace::discrete({-1, 0, 1}), to = ActionSpace::discrete({1, 0.5, -1});
  const AdamState<float> mapped = direct_q_optimizer(source, state, from, to);
  EXPECT_EQ(mapped.step_count, 1234);
  const Mlp<float> m_source(source.sizes(), state.first_moment), v_source(source.sizes(), state.second_moment);
  const Mlp<float> m(source.sizes(), mapped.first_moment), v(source.sizes(), mapped.second_moment);
  expect_hidden_layers_identical(m, m_source);
  expect_hidden_layers_identical(v, v_source);
  // Target row 0 is torque 1 (source row 2), row 2 is torque -1 (source row 0), row 1 (0.5) is fresh.
  EXPECT_TRUE(identical(m.weight(1).row(0), m_source.weight(1).row(2)));
  EXPECT_TRUE(identical(v.weight(1).row(2), v_source.weight(1).row(0)));
  EXPECT_EQ(m.bias(1)(0), m_source.bias(1)(2));
  EXPECT_EQ(v.bias(1)(2), v_source.bias(1)(0));
  EXPECT_TRUE(m.weight(1).row(1).isZero(0) && v.weight(1).row(1).isZero(0));
  EXPECT_EQ(m.bias(1)(1), 0.0f);
  EXPECT_EQ(v.bias(1)(1), 0.0f);
  expect_error<std::invalid_argument>([&] { direct_q_optimizer(random_net({6, 4, 3}, 1), state, from, to); },
                                      {"the source optimiser state has"});
}

// A trained source carries its Adam state into the target: the target's
// step counts continue the source's, and the run differs from a fresh one.
TEST(DirectOptimizer, CarriedStateContinuesTheSourcesStepCountsInTraining) {
  DqnConfig c;
  c.total_timesteps = 1200;
  c.learning_starts = 200;
  c.buffer_size = 1200;
  c.batch_size = 16;
  c.net_arch = {16};
  c.target_update_interval = 100;
  c.eval_freq = 0;
  c.eval_episodes = 1;
  const DqnRun source_run = train_dqn(c, task_by_name("acrobot"), 5);
  const std::int64_t source_steps = source_run.agent->optimizer().step_count();
  ASSERT_EQ(source_steps, source_run.curves.updates);
  ASSERT_GT(source_steps, 0);
  RunInfo info;
  info.task = "acrobot";
  info.algo = Algo::Dqn;
  const SourceModel source = SourceModel::from_networks("src", info, task_by_name("acrobot"),
                                                        {&source_run.agent->q_network()},
                                                        {source_run.agent->optimizer().state()});
  const Task target = task_by_name("acrobot-expanded");
  Transfer carry = make_transfer("direct:carry", target_learner(c), target, &source, nullptr, 6);
  Transfer fresh = make_transfer("direct", target_learner(c), target, &source, nullptr, 6);
  const DqnRun carried = train_dqn(c, target, 6, {}, &carry);
  const DqnRun restarted = train_dqn(c, target, 6, {}, &fresh);
  EXPECT_EQ(carried.agent->optimizer().step_count(), source_steps + carried.curves.updates);
  EXPECT_EQ(restarted.agent->optimizer().step_count(), restarted.curves.updates);
  EXPECT_NE(carried.agent->q_network().parameters(), restarted.agent->q_network().parameters());

  ActorCriticConfig ac = actor_critic_defaults("td3");
  ac.total_timesteps = 400;
  ac.buffer_size = 400;
  ac.learning_starts = 100;
  ac.batch_size = 16;
  ac.train_freq = 1;
  ac.train_freq_unit = "step";
  ac.gradient_steps = 1;
  ac.net_arch_actor = {16};
  ac.net_arch_critic = {16};
  ac.eval_freq = 0;
  ac.eval_episodes = 1;
  const ActorCriticRun td3 = train_actor_critic(ac, task_by_name("pendulum"), 7);
  info.task = "pendulum";
  info.algo = Algo::Td3;
  const auto& a = *td3.agent;
  const SourceModel ac_source = SourceModel::from_networks(
      "src", info, task_by_name("pendulum"), {&a.actor(), &a.critic(0), &a.critic(1)},
      {a.actor_optimizer().state(), a.critic_optimizer(0).state(), a.critic_optimizer(1).state()});
  Transfer ac_carry = make_transfer("direct:carry", target_learner(ac), task_by_name("pendulum-restricted"),
                                    &ac_source, nullptr, 8);
  const ActorCriticRun target_run = train_actor_critic(ac, task_by_name("pendulum-restricted"), 8, {}, &ac_carry);
  const auto& t = *target_run.agent;
  for (std::size_t i = 0; i < 2; ++i)
    EXPECT_EQ(t.critic_optimizer(i).step_count(), a.critic_optimizer(i).step_count() + target_run.curves.updates);
  EXPECT_EQ(t.actor_optimizer().step_count(), a.actor_optimizer().step_count() + target_run.curves.updates / 2);
}

// ---- The task in run files ------------------------------------------------------

class RunTaskTest : public testing::TempDirTest {
 protected:
  static TrainCurves curves() {
    TrainCurves c;
    c.steps = 1;
    c.evals.push_back({1, {-1.0}});
    return c;
  }
};

TEST_F(RunTaskTest, UserTasksRoundTrip) {
  const auto tasks = parse_task_toml(
      "[task.acrobot-strong]\nenv = \"acrobot\"\ntorques = [-2.0, 0.1, 2.0]\n"
      "[task.pendulum-gaps]\nenv = \"pendulum\"\nintervals = [[-2, -0.7], [0.3, 1.9]]\n",
      "tasks.toml");
  const Mlp<float> q = random_net({6, 8, 3}, 31);
  const auto dqn_path = file("dqn.h5").string();
  RunInfo info;
  info.task = "acrobot-strong";
  info.algo = Algo::Dqn;
  write_run_file(dqn_path, info, tasks[0], curves(), {{"q_network", &q}}, nullptr);
  EXPECT_EQ(read_run_task(dqn_path), tasks[0]);
  const LoadedModel model = load_run_model(dqn_path, "q_network");
  EXPECT_EQ(model.task, tasks[0]);
  EXPECT_EQ(model.task.action_space.torques()[1], 0.1);  // float64, exactly
  // The source model of a transfer reads the stored task too.
  EXPECT_EQ(load_source_model(dqn_path).task, tasks[0]);

  const Mlp<float> actor = random_net({3, 8, 1}, 32), critic = random_net({4, 8, 1}, 33);
  const auto td3_path = file("td3.h5").string();
  info.task = "pendulum-gaps";
  info.algo = Algo::Td3;
  write_run_file(td3_path, info, tasks[1], curves(), {{"actor", &actor}, {"critic_0", &critic}}, nullptr);
  EXPECT_EQ(read_run_task(td3_path), tasks[1]);
  EXPECT_EQ(load_run_model(td3_path, "actor").task.action_space.describe(), "Box[-2, -0.7] U [0.3, 1.9]");

  // The layout: /task with attributes name, env, kind and the torque data.
  const auto td3_file = h5::File::open(td3_path);
  const auto group = td3_file.root().open_group("task");
  EXPECT_EQ(group.attr_string("name"), "pendulum-gaps");
  EXPECT_EQ(group.attr_string("env"), "pendulum");
  EXPECT_EQ(group.attr_string("kind"), "continuous");
  const auto intervals = group.read_2d<double>("intervals");
  EXPECT_EQ(intervals.rows, 2u);
  EXPECT_EQ(intervals.values, (std::vector<double>{-2, -0.7, 0.3, 1.9}));
  EXPECT_EQ(h5::File::open(dqn_path).root().open_group("task").read_1d<double>("torques"),
            (std::vector<double>{-2, 0.1, 2}));

  // h5py alone reads the same definitions (tools/check_run_file.py's check_task).
  const std::string python = testing::python_with_h5py();
  if (python.empty()) GTEST_SKIP() << "no Python with h5py";
  const std::string script =
      "import sys, json, h5py; sys.path.insert(0, sys.argv[1]); import check_run_file as c\n"
      "for p, t in ((sys.argv[2], 'acrobot-strong'), (sys.argv[3], 'pendulum-gaps')):\n"
      "    print(json.dumps(c.check_task(h5py.File(p, 'r')['task'], t), sort_keys=True))\n";
  const auto r = testing::run_command(python + " -c " + testing::shell_quote(script) + " " +
                                      testing::shell_quote(QSHAPE_TOOLS_DIR) + " " + testing::shell_quote(dqn_path) +
                                      " " + testing::shell_quote(td3_path));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(r.output,
            "{\"env\": \"acrobot\", \"kind\": \"discrete\", \"name\": \"acrobot-strong\", \"torques\": [-2.0, 0.1, 2.0]}\n"
            "{\"env\": \"pendulum\", \"intervals\": [[-2.0, -0.7], [0.3, 1.9]], \"kind\": \"continuous\", "
            "\"name\": \"pendulum-gaps\"}\n");
}

TEST_F(RunTaskTest, BuiltInTasksAreStoredToo) {
  const Mlp<float> q = random_net({6, 8, 2}, 34);
  RunInfo info;
  info.task = "acrobot-restricted";
  info.algo = Algo::Dqn;
  write_run_file(file("run.h5").string(), info, curves(), {{"q_network", &q}}, nullptr);  // the built-in overload
  EXPECT_TRUE(h5::File::open(file("run.h5")).root().is_group("task"));
  EXPECT_EQ(read_run_task(file("run.h5").string()), task_by_name("acrobot-restricted"));
}

TEST_F(RunTaskTest, WritingRefusesAMismatchedOrUnknownTask) {
  const Mlp<float> q = random_net({6, 8, 3}, 35);
  RunInfo info;
  info.task = "acrobot";
  info.algo = Algo::Dqn;
  expect_error<std::invalid_argument>(
      [&] { write_run_file(file("a.h5").string(), info, task_by_name("acrobot-expanded"), curves(), {{"q_network", &q}}, nullptr); },
      {"'acrobot'", "'acrobot-expanded'"});
  info.task = "my-task";
  expect_error<std::invalid_argument>(
      [&] { write_run_file(file("b.h5").string(), info, curves(), {{"q_network", &q}}, nullptr); },
      {"unknown task 'my-task'"});
  EXPECT_EQ(entries(), std::vector<std::string>{});
}

TEST_F(RunTaskTest, OptimiserStatesRoundTripAndCarryNeedsThem) {
  const Mlp<float> actor = random_net({3, 8, 1}, 42), c0 = random_net({4, 8, 1}, 43), c1 = random_net({4, 8, 1}, 44);
  RunInfo info;
  info.task = "pendulum";
  info.algo = Algo::Td3;
  info.method = "scratch";
  const std::vector<AdamState<float>> states{distinct_state(actor, 7), distinct_state(c0, 8), distinct_state(c1, 9)};
  const std::vector<std::pair<std::string, const Mlp<float>*>> nets{
      {"actor", &actor}, {"critic_0", &c0}, {"critic_1", &c1}};
  write_run_file(file("with.h5").string(), info, curves(), nets, nullptr, states);
  const SourceModel source = load_source_model(file("with.h5").string());
  ASSERT_EQ(source.optimizers.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_TRUE(identical(source.optimizers[i].first_moment, states[i].first_moment)) << i;
    EXPECT_TRUE(identical(source.optimizers[i].second_moment, states[i].second_moment)) << i;
    EXPECT_EQ(source.optimizers[i].step_count, states[i].step_count) << i;
  }
  {  // The layout: /optimizer/<network> with attribute step and exp_avg, exp_avg_sq laid out like /model/<network>.
    const auto f = h5::File::open(file("with.h5"));
    EXPECT_EQ(f.root().open_group("optimizer/critic_1").attr_int("step"), 9);
    const auto w = f.root().open_group("optimizer/critic_1/exp_avg_sq").read_2d<float>("layer_0/weight");
    EXPECT_EQ(w.rows, 8u);
    EXPECT_EQ(w.cols, 4u);
  }
  // A TD3 source for a DDPG target carries the actor's state and critic_0's.
  const TargetLearner ddpg{.algo = Algo::Ddpg, .net_arch = {8}, .net_arch_critic = {8}, .num_critics = 1};
  const Task target = task_by_name("pendulum-restricted");
  const Transfer carry = make_transfer("direct:carry", ddpg, target, &source, nullptr, 1);
  ASSERT_EQ(carry.initial_optimizers.size(), 2u);
  EXPECT_EQ(carry.initial_optimizers[0].step_count, 7);
  EXPECT_EQ(carry.initial_optimizers[1].step_count, 8);
  EXPECT_TRUE(make_transfer("direct", ddpg, target, &source, nullptr, 1).initial_optimizers.empty());

  // Without /optimizer: a fresh optimiser works, carry is refused naming the file.
  write_run_file(file("without.h5").string(), info, curves(), nets, nullptr);
  const SourceModel old = load_source_model(file("without.h5").string());
  EXPECT_TRUE(old.optimizers.empty());
  EXPECT_NO_THROW(make_transfer("direct", ddpg, target, &old, nullptr, 1));
  expect_error<std::invalid_argument>([&] { make_transfer("direct:carry", ddpg, target, &old, nullptr, 1); },
                                      {"without.h5", "holds no optimiser state", "drop ':carry'"});

  // The method attributes name the optimiser.
  info.method = "direct+shaping:keep:carry";
  write_run_file(file("carried.h5").string(), info, curves(), nets, nullptr);
  const auto f = h5::File::open(file("carried.h5"));
  EXPECT_EQ(f.root().attr_string("direct_optimizer"), "carry");
  EXPECT_EQ(f.root().attr_string("terminal_potential"), "keep");
  EXPECT_EQ(h5::File::open(file("without.h5")).root().attr_string("direct_optimizer"), "");
}

// A run file as written before /task existed: root attributes and /model only.
void write_old_run_file(const std::string& path, const std::string& task, const Mlp<float>& q) {
  h5::AtomicFileWriter writer(path);
  const auto root = writer.root();
  h5::write_format(root, kRunFormat, 1);
  root.set_attr_string("task", task);
  root.set_attr_string("algo", "dqn");
  root.set_attr_string("method", "scratch");
  root.set_attr_int("seed", 3);
  root.set_attr_string("config", "");
  save_mlp(root.create_group("model/q_network"), q);
  writer.commit();
}

TEST_F(RunTaskTest, FilesWithoutTaskFallBackToTheBuiltInTask) {
  const Mlp<float> q = random_net({6, 8, 2}, 36);
  write_old_run_file(file("old.h5").string(), "acrobot-restricted", q);
  EXPECT_EQ(read_run_task(file("old.h5").string()), task_by_name("acrobot-restricted"));
  EXPECT_EQ(load_run_model(file("old.h5").string(), "q_network").task, task_by_name("acrobot-restricted"));
  EXPECT_EQ(load_source_model(file("old.h5").string()).task, task_by_name("acrobot-restricted"));
  write_old_run_file(file("old_user.h5").string(), "acrobot-strong", q);
  expect_error<std::runtime_error>([&] { read_run_task(file("old_user.h5").string()); },
                                   {"old_user.h5", "no /task", "unknown task 'acrobot-strong'"});
}

}  // namespace
}  // namespace qshape
