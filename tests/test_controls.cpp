// Tests of the study's controls (include/qshape/transfer/method.hpp,
// source_model.hpp): method labels, each control potential against a plain
// double-loop reference, the terminal-potential conventions, and the
// paper's clipped Box (actions stored, torques applied, Phi in the source's
// units) against a hand-replayed episode.
#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <cmath>
#include <numeric>
#include <vector>

#include "qshape/agents/actor_critic.hpp"
#include "qshape/transfer/method.hpp"
#include "qshape/envs/pendulum.hpp"
#include "qshape/core/rng.hpp"
#include "qshape/io/run_file.hpp"
#include "qshape/io/task_file.hpp"
#include "qshape/transfer/source_model.hpp"
#include "qshape/transfer/transfer.hpp"
#include "test_support.hpp"

namespace qshape {
namespace {

using testing::expect_error;

SourceModel in_memory_source(const std::string& algo, const std::string& task, Mlp<float> net,
                             std::optional<Mlp<float>> actor = std::nullopt) {
  RunInfo info;
  info.task = task;
  info.algo = algo_by_name(algo);
  std::vector<const Mlp<float>*> nets;
  if (actor) nets.push_back(&*actor);
  nets.push_back(&net);
  return SourceModel::from_networks("in-memory " + algo + " source", info, task_by_name(task), nets);
}

SourceModel dqn_source(std::uint64_t seed) {
  RandomStream rng(seed);
  return in_memory_source("dqn", "acrobot", Mlp<float>({6, 12, 9, 3}, rng));
}

SourceModel td3_source(std::uint64_t seed) {
  RandomStream rng(seed);
  Mlp<float> critic({4, 10, 7, 1}, rng);
  Mlp<float> actor({3, 8, 1}, rng);
  return in_memory_source("td3", "pendulum", std::move(critic), std::move(actor));
}

Eigen::MatrixXf random_matrix(Eigen::Index rows, Eigen::Index cols, double low, double high, std::uint64_t seed) {
  RandomStream rng(seed);
  Eigen::MatrixXf m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = static_cast<float>(rng.next_uniform(low, high));
  return m;
}

// A Z built from random states (and scaled actions) through the source's own network, as sample_z builds it.
ZSet z_of(const SourceModel& source, Eigen::Index size, std::uint64_t seed) {
  ZSet z;
  z.states = random_matrix(source.obs_dim(), size, -1, 1, seed);
  z.actions = source.takes_action() ? random_matrix(1, size, -1, 1, seed + 1) : Eigen::MatrixXf(0, size);
  Eigen::MatrixXf out;
  MlpScratch<float> scratch;
  source.embed(z.states, z.actions, z.embeddings, out, scratch);
  z.values = random_matrix(size, 1, -60, -10, seed + 2);
  z.model_hash = source.model_hash;
  z.network_name = source.network_name;
  z.source_task = source.task.name;
  return z;
}

// Phi by the definition, in double: (1/|Z|) sum_i cos(z_j, e_i) q_i.
std::vector<double> reference_phi(const Eigen::MatrixXf& queries, const Eigen::MatrixXf& embeddings,
                                  const std::vector<double>& values) {
  std::vector<double> phi(static_cast<std::size_t>(queries.cols()));
  for (Eigen::Index j = 0; j < queries.cols(); ++j) {
    double sum = 0;
    for (Eigen::Index i = 0; i < embeddings.cols(); ++i) {
      double dot = 0, nq = 0, ne = 0;
      for (Eigen::Index k = 0; k < queries.rows(); ++k) {
        dot += double(queries(k, j)) * embeddings(k, i);
        nq += double(queries(k, j)) * queries(k, j);
        ne += double(embeddings(k, i)) * embeddings(k, i);
      }
      sum += (nq > 0 && ne > 0 ? dot / std::sqrt(nq * ne) : 0.0) * values[static_cast<std::size_t>(i)];
    }
    phi[static_cast<std::size_t>(j)] = sum / static_cast<double>(embeddings.cols());
  }
  return phi;
}

std::vector<double> values_of(const ZSet& z) { return {z.values.data(), z.values.data() + z.values.size()}; }

// z(s) (or z(s, a)) of queries through `net`, in the source's layout.
Eigen::MatrixXf embed_through(const Mlp<float>& net, const Eigen::MatrixXf& obs, const Eigen::MatrixXf& units) {
  Eigen::MatrixXf input(obs.rows() + units.rows(), obs.cols());
  input.topRows(obs.rows()) = obs;
  if (units.rows() > 0) input.bottomRows(units.rows()) = units;
  Eigen::MatrixXf out(net.output_size(), obs.cols()), z(net.embedding_size(), obs.cols());
  MlpScratch<float> scratch;
  net.infer(input, out, z, scratch);
  return z;
}

void expect_close(const Eigen::VectorXf& phi, const std::vector<double>& reference, double tolerance) {
  ASSERT_EQ(static_cast<std::size_t>(phi.size()), reference.size());
  for (std::size_t j = 0; j < reference.size(); ++j)
    EXPECT_NEAR(phi(static_cast<Eigen::Index>(j)), reference[j], tolerance) << "query " << j;
}

// ---- Stream domains ----------------------------------------------------------------------

TEST(StreamDomains, AllDiffer) {
  std::vector<std::uint64_t> domains(std::begin(kStreamDomains), std::end(kStreamDomains));
  std::sort(domains.begin(), domains.end());
  EXPECT_EQ(std::adjacent_find(domains.begin(), domains.end()), domains.end());
}

// ---- Method labels -----------------------------------------------------------------------

TEST(MethodLabels, CanonicalLabelsRoundTripInAnyOptionOrder) {
  EXPECT_EQ(parse_method("shaping").label(), "shaping");
  EXPECT_EQ(parse_method("shaping:z:zero").label(), "shaping");  // defaults are left out
  EXPECT_EQ(parse_method("shaping:keep:shuffled").label(), "shaping:shuffled:keep");
  EXPECT_EQ(parse_method("direct+shaping:source-value").label(), "direct+shaping:source-value");
  EXPECT_EQ(parse_method("direct:fresh").label(), "direct");
  EXPECT_EQ(parse_method("direct+shaping:carry:keep:constant").label(), "direct+shaping:constant:keep:carry");
  EXPECT_EQ(parse_method("direct:carry").optimizer, DirectOptimizer::Carry);
  EXPECT_EQ(parse_method("direct").optimizer, DirectOptimizer::Fresh);
  const MethodSpec spec = parse_method("shaping:random-embedding:keep");
  EXPECT_EQ(spec.method, Method::Shaping);
  EXPECT_EQ(spec.potential, PotentialKind::RandomEmbedding);
  EXPECT_EQ(spec.terminal, TerminalPotential::Keep);
  for (const auto& name : potential_names()) EXPECT_EQ(potential_name(potential_by_name(name)), name);
}

TEST(MethodLabels, RefuseOptionsThatDoNotApplyOrRepeat) {
  expect_error<std::invalid_argument>([] { parse_method("scratch:shuffled"); },
                                      {"'shuffled' is a potential; only shaping methods take one"});
  expect_error<std::invalid_argument>([] { parse_method("direct:keep"); }, {"only shaping methods"});
  expect_error<std::invalid_argument>([] { parse_method("shaping:carry"); },
                                      {"'carry' is a direct optimiser", "start from the source weights"});
  expect_error<std::invalid_argument>([] { parse_method("direct:carry:fresh"); }, {"gives the direct optimiser twice"});
  expect_error<std::invalid_argument>([] { parse_method("shaping:constant:shuffled"); }, {"gives the potential twice"});
  expect_error<std::invalid_argument>([] { parse_method("shaping:shufled"); },
                                      {"unknown option 'shufled'", "constant, shuffled, random-embedding"});
  expect_error<std::invalid_argument>([] { parse_method("shapin:keep"); },
                                      {"unknown method 'shapin'", "known methods: scratch"});
}

// ---- Control potentials against references -----------------------------------------------

TEST(ControlPotentials, ZIsThePaperPotential) {
  const SourceModel source = dqn_source(3);
  const ZSet z = z_of(source, 40, 5);
  ShapingPotential phi(source, &z, task_by_name("acrobot-restricted"), PotentialKind::Z, 0);
  const Eigen::MatrixXf obs = random_matrix(6, 13, -1, 1, 9);
  Eigen::VectorXf out(13);
  phi.evaluate(obs, Eigen::MatrixXf(0, 13), out);
  expect_close(out, reference_phi(embed_through(source.embedding_net, obs, Eigen::MatrixXf(0, 13)), z.embeddings,
                                  values_of(z)),
               1e-4);
}

TEST(ControlPotentials, ConstantIsTheMeanQEverywhere) {
  const SourceModel source = dqn_source(3);
  const ZSet z = z_of(source, 40, 5);
  ShapingPotential phi(source, &z, task_by_name("acrobot-restricted"), PotentialKind::Constant, 0);
  const auto values = values_of(z);
  const double mean = std::accumulate(values.begin(), values.end(), 0.0) / static_cast<double>(values.size());
  Eigen::VectorXf out(7);
  phi.evaluate(random_matrix(6, 7, -1, 1, 2), Eigen::MatrixXf(0, 7), out);
  for (Eigen::Index j = 0; j < 7; ++j) EXPECT_EQ(out(j), static_cast<float>(mean));
}

TEST(ControlPotentials, ShuffledPermutesQByTheDocumentedStream) {
  const SourceModel source = dqn_source(4);
  const ZSet z = z_of(source, 30, 6);
  // The documented permutation: Fisher-Yates from the last index down, j = next_below(i + 1).
  std::vector<double> shuffled = values_of(z);
  RandomStream rng(stream_key(17, 0, kShuffledPotentialDomain));
  for (std::size_t i = shuffled.size() - 1; i > 0; --i) std::swap(shuffled[i], shuffled[rng.next_below(i + 1)]);
  EXPECT_NE(shuffled, values_of(z));
  auto sorted_a = shuffled, sorted_b = values_of(z);
  std::sort(sorted_a.begin(), sorted_a.end());
  std::sort(sorted_b.begin(), sorted_b.end());
  EXPECT_EQ(sorted_a, sorted_b);

  ShapingPotential phi(source, &z, task_by_name("acrobot-restricted"), PotentialKind::Shuffled, 17);
  const Eigen::MatrixXf obs = random_matrix(6, 11, -1, 1, 8);
  Eigen::VectorXf out(11);
  phi.evaluate(obs, Eigen::MatrixXf(0, 11), out);
  expect_close(out, reference_phi(embed_through(source.embedding_net, obs, Eigen::MatrixXf(0, 11)), z.embeddings,
                                  shuffled),
               1e-4);
  // Another seed, another permutation (so another Phi somewhere).
  ShapingPotential other(source, &z, task_by_name("acrobot-restricted"), PotentialKind::Shuffled, 18);
  Eigen::VectorXf out_other(11);
  other.evaluate(obs, Eigen::MatrixXf(0, 11), out_other);
  EXPECT_FALSE(out.isApprox(out_other, 1e-6f));
}

TEST(ControlPotentials, RandomEmbeddingUsesAnUntrainedNetworkForZAndQueries) {
  for (const bool actor_critic : {false, true}) {
    const SourceModel source = actor_critic ? td3_source(5) : dqn_source(5);
    const ZSet z = z_of(source, 35, 7);
    const Task target = task_by_name(actor_critic ? "pendulum-restricted" : "acrobot-restricted");
    ShapingPotential phi(source, &z, target, PotentialKind::RandomEmbedding, 23);
    // The documented network: the embedding network's shape, PyTorch init from stream_key(seed, 0, domain).
    RandomStream init(stream_key(23, 0, kRandomEmbeddingDomain));
    const Mlp<float> random_net(source.embedding_net.sizes(), init);
    EXPECT_NE(random_net.parameters(), source.embedding_net.parameters());
    const Eigen::MatrixXf obs = random_matrix(source.obs_dim(), 9, -1, 1, 3);
    // Torques the target commands; the source critic reads them as torque / 2.
    const Eigen::MatrixXf torques = actor_critic ? random_matrix(1, 9, -2, 2, 4) : Eigen::MatrixXf(0, 9);
    const Eigen::MatrixXf units = actor_critic ? Eigen::MatrixXf(torques / 2) : Eigen::MatrixXf(0, 9);
    Eigen::VectorXf out(9);
    phi.evaluate(obs, actor_critic ? torques : Eigen::MatrixXf(1, 9), out);
    expect_close(out, reference_phi(embed_through(random_net, obs, units), embed_through(random_net, z.states, z.actions),
                                    values_of(z)),
                 1e-4);
  }
}

TEST(ControlPotentials, RandomEmbeddingNeedsZsStates) {
  const SourceModel source = dqn_source(5);
  ZSet z = z_of(source, 10, 7);
  z.states.resize(0, 0);
  expect_error<std::invalid_argument>(
      [&] { ShapingPotential(source, &z, task_by_name("acrobot-restricted"), PotentialKind::RandomEmbedding, 1); },
      {"random-embedding needs Z's states"});
}

TEST(ControlPotentials, SourceValueIsTheMaxOverSharedTorquesForDqn) {
  const SourceModel source = dqn_source(6);  // acrobot {-1, 0, 1}
  // Target {-1, 1}: source rows 0 and 2. No Z needed.
  ShapingPotential phi(source, nullptr, task_by_name("acrobot-restricted"), PotentialKind::SourceValue, 0);
  const Eigen::MatrixXf obs = random_matrix(6, 10, -1, 1, 1);
  Eigen::MatrixXf q(3, 10);
  MlpScratch<float> scratch;
  source.embedding_net.infer(obs, q, scratch);
  Eigen::VectorXf out(10);
  phi.evaluate(obs, Eigen::MatrixXf(0, 10), out);
  for (Eigen::Index j = 0; j < 10; ++j) EXPECT_EQ(out(j), std::max(q(0, j), q(2, j))) << j;
  // A target that shares no torque with the source is refused.
  const Task strong = make_task("strong", EnvFamily::Acrobot, ActionSpace::discrete({-2, 2}));
  expect_error<std::invalid_argument>([&] { ShapingPotential(source, nullptr, strong, PotentialKind::SourceValue, 0); },
                                      {"shares no torque"});
  expect_error<std::invalid_argument>(
      [&] { ShapingPotential(source, nullptr, task_by_name("acrobot-restricted"), PotentialKind::Z, 0); },
      {"needs a Z"});
}

TEST(ControlPotentials, SourceValueIsTheFirstCriticInTheSourcesUnitsForActorCritic) {
  const SourceModel source = td3_source(8);  // pendulum [-2, 2]: unit = torque / 2
  for (const char* target : {"pendulum-restricted", "pendulum-restricted-rescale"}) {
    ShapingPotential phi(source, nullptr, task_by_name(target), PotentialKind::SourceValue, 0);
    const Eigen::MatrixXf obs = random_matrix(3, 6, -1, 1, 2);
    Eigen::MatrixXf torques(1, 6);
    torques << -2.0f, -0.5f, 0.0f, 0.5f, 1.0f, 2.0f;
    Eigen::MatrixXf input(4, 6);
    input.topRows(3) = obs;
    input.bottomRows(1) = torques / 2;
    Eigen::MatrixXf q(1, 6);
    MlpScratch<float> scratch;
    source.embedding_net.infer(input, q, scratch);
    Eigen::VectorXf out(6);
    phi.evaluate(obs, torques, out);
    for (Eigen::Index j = 0; j < 6; ++j) EXPECT_EQ(out(j), q(0, j)) << target << " " << j;
  }
}

TEST(ControlPotentials, AreAPureFunctionOfSourceZAndSeed) {
  const SourceModel source = td3_source(9);
  const ZSet z = z_of(source, 25, 1);
  const Eigen::MatrixXf obs = random_matrix(3, 5, -1, 1, 6), torques = random_matrix(1, 5, 0, 2, 7);
  for (const auto kind : {PotentialKind::Shuffled, PotentialKind::RandomEmbedding}) {
    ShapingPotential a(source, &z, task_by_name("pendulum-restricted"), kind, 42);
    ShapingPotential b(source, &z, task_by_name("pendulum-restricted"), kind, 42);
    Eigen::VectorXf pa(5), pb(5);
    a.evaluate(obs, torques, pa);
    b.evaluate(obs, torques, pb);
    EXPECT_EQ(pa, pb) << potential_name(kind);
  }
}

// ---- Terminal potential ------------------------------------------------------------------

TEST(TerminalPotential, KeepKeepsGammaPhiNextOnTerminalTransitions) {
  // gamma 0.9, scale 2; transition 1 is terminal: zero gives 3 + 2 (0 - 0.5) = 2,
  // keep gives 3 + 2 (0.9 * 4 - 0.5) = 9.2; the others are the same under both.
  Eigen::MatrixXd terminated(1, 3), phi(1, 3), phi_next(1, 3), base(1, 3);
  terminated << 0, 1, 0;
  phi << 1.0, 0.5, -2.0;
  phi_next << 2.0, 4.0, 0.0;
  base << -1.0, 3.0, 0.0;
  Eigen::MatrixXd zero = base, keep = base;
  add_shaping_term<double>(zero, terminated, phi, phi_next, 0.9, 2.0, TerminalPotential::Zero);
  add_shaping_term<double>(keep, terminated, phi, phi_next, 0.9, 2.0, TerminalPotential::Keep);
  EXPECT_NEAR(zero(0, 1), 2.0, 1e-12);
  EXPECT_NEAR(keep(0, 1), 9.2, 1e-12);
  for (const Eigen::Index j : {0, 2}) EXPECT_EQ(zero(0, j), keep(0, j));
}

// ---- Action maps in task files ------------------------------------------------------------

TEST(ActionMaps, TaskFilesChooseThemAndRefuseThemWhereTheyDoNotApply) {
  const auto tasks = parse_task_toml(
      "[task.a]\nenv = \"pendulum\"\nintervals = [[0.0, 2.0]]\n"
      "[task.b]\nenv = \"pendulum\"\nintervals = [[0.0, 2.0]]\naction_map = \"rescale\"\n",
      "t.toml");
  ASSERT_EQ(tasks.size(), 2u);
  EXPECT_EQ(tasks[0].action_map, ActionMapKind::Clip);  // the default: the paper's
  EXPECT_EQ(tasks[1].action_map, ActionMapKind::Rescale);
  Task clipped = tasks[1];
  clipped.action_map = ActionMapKind::Clip;
  EXPECT_FALSE(clipped == tasks[1]);  // equality sees the map
  expect_error<std::invalid_argument>(
      [] { parse_task_toml("[task.c]\nenv = \"pendulum\"\nintervals = [[0.0, 2.0]]\naction_map = \"stretch\"\n", "t.toml"); },
      {"t.toml:4", "unknown action map 'stretch'; known action maps: clip, rescale"});
  expect_error<std::invalid_argument>(
      [] { parse_task_toml("[task.d]\nenv = \"acrobot\"\ntorques = [0.0, 1.0]\naction_map = \"clip\"\n", "t.toml"); },
      {"t.toml:4", "action_map applies to continuous tasks"});
}

// ---- The paper's clipped Box, against a hand-replayed episode ----------------------------

// TD3 on pendulum-restricted (clip) with shaping, all steps in the warm-up
// (uniform scaled actions): the buffer holds the learner's scaled actions,
// the environment applied the torque 2y clipped into [0, 2], and the cached
// Phi(s, a) read the source critic at a = y, the source's own units.
TEST(ClipMap, StoresScaledActionsAppliesClippedTorquesAndShapesInSourceUnits) {
  const Task task = task_by_name("pendulum-restricted");
  ASSERT_EQ(task.action_map, ActionMapKind::Clip);
  const SourceModel source = td3_source(11);
  const ZSet z = z_of(source, 20, 3);
  Transfer transfer;
  transfer.spec = parse_method("shaping");
  transfer.potential.emplace(source, &z, task, PotentialKind::Z, 0);
  ActorCriticConfig c = actor_critic_defaults("td3");
  c.total_timesteps = 150;
  c.learning_starts = 1000;  // every action is a warm-up draw
  c.net_arch_actor = {8};
  c.net_arch_critic = {8};
  c.eval_freq = 0;
  c.eval_episodes = 1;
  const ActorCriticRun run = train_actor_critic(c, task, 5, {}, &transfer);
  const ReplayBuffer& buffer = *run.buffer;
  ASSERT_EQ(buffer.size(), 150u);

  // Replay: the same env batch, torque = project(2y).
  PendulumBatch<float> env(1, 5, PendulumParams{}, task.action_space);
  const auto obs_dim = static_cast<Eigen::Index>(PendulumSpec::kObsDim);
  std::size_t below_zero = 0;
  Eigen::MatrixXf states(obs_dim, 150), units(1, 150), torques(1, 150);
  for (std::size_t i = 0; i < 150; ++i) {
    const float y = buffer.actions()[i];
    ASSERT_GE(y, -1.0f);
    ASSERT_LE(y, 1.0f);
    below_zero += y < 0;
    for (Eigen::Index k = 0; k < obs_dim; ++k) {
      states(k, static_cast<Eigen::Index>(i)) = buffer.obs()[i * PendulumSpec::kObsDim + static_cast<std::size_t>(k)];
      ASSERT_EQ(states(k, static_cast<Eigen::Index>(i)), env.out.obs[static_cast<std::size_t>(k)]) << "step " << i;
    }
    const float torque = 2.0f * y;
    env.step(&torque);
    for (Eigen::Index k = 0; k < obs_dim; ++k)
      ASSERT_EQ(buffer.next_obs()[i * PendulumSpec::kObsDim + static_cast<std::size_t>(k)],
                env.out.obs[static_cast<std::size_t>(k)])
          << "step " << i;
    units(0, static_cast<Eigen::Index>(i)) = y;
    torques(0, static_cast<Eigen::Index>(i)) = torque;
  }
  EXPECT_GT(below_zero, 30u) << "the dead zone (torques clipped to 0) must be exercised";
  const auto reference = reference_phi(embed_through(source.embedding_net, states, units), z.embeddings, values_of(z));
  for (std::size_t i = 0; i < 150; ++i) EXPECT_NEAR(buffer.phi()[i], reference[i], 1e-4) << "step " << i;
}

// ---- Files of the previous format versions ------------------------------------------------

// Run files of version 1 still read; an actor-critic one is refused as a
// source (its critics read torques), a DQN one still serves.
TEST(OldFormats, VersionOneRunFilesReadAndActorCriticSourcesAreRefusedByName) {
  const std::string python = testing::python_with_h5py();
  if (python.empty()) GTEST_SKIP() << "needs python3 with h5py to rewrite a format version";
  const std::string dir = ::testing::TempDir() + "qshape_old_formats_" + std::to_string(::getpid());
  std::filesystem::create_directories(dir);
  const auto downgrade = [&](const std::string& path) {
    const auto r = testing::run_command(python + " -c \"import sys, h5py; h5py.File(sys.argv[1], 'r+').attrs"
                                        "['qshape_format_version'] = 1\" " + testing::shell_quote(path));
    ASSERT_EQ(r.exit_code, 0) << r.output;
  };
  const SourceModel td3 = td3_source(1), dqn = dqn_source(2);
  TrainCurves curves;
  curves.evals.push_back({0, {-100.0}});
  RunInfo info;
  info.task = "pendulum";
  info.algo = Algo::Td3;
  write_run_file(dir + "/td3.h5", info, curves, {{"actor", &*td3.actor}, {"critic_0", &td3.embedding_net},
                                                 {"critic_1", &td3.embedding_net}}, nullptr);
  info.task = "acrobot";
  info.algo = Algo::Dqn;
  write_run_file(dir + "/dqn.h5", info, curves, {{"q_network", &dqn.embedding_net}}, nullptr);
  downgrade(dir + "/td3.h5");
  downgrade(dir + "/dqn.h5");
  EXPECT_EQ(read_run_info(dir + "/td3.h5").format_version, 1);
  EXPECT_EQ(load_run_model(dir + "/td3.h5", "actor").net.sizes(), td3.actor->sizes());  // eval still works
  expect_error<std::runtime_error>([&] { load_source_model(dir + "/td3.h5"); },
                                   {"td3.h5", "format version 1", "critics read torques", "retrain the source"});
  EXPECT_EQ(load_source_model(dir + "/dqn.h5").model_hash, dqn.model_hash);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace qshape
