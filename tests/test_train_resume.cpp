// Tests of stopping a training run and resuming it (agents/off_policy.hpp,
// io/train_checkpoint.hpp, `qshape train --checkpoint-every/--resume` and
// the stop signals), and of runs that diverge.
#include "qshape/io/train_checkpoint.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <csignal>
#include <filesystem>
#include <limits>
#include <span>
#include <string>
#include <vector>

#include "qshape/agents/actor_critic.hpp"
#include "qshape/agents/dqn.hpp"
#include "qshape/io/hdf5_io.hpp"
#include "qshape/io/run_file.hpp"
#include "qshape/transfer/source_model.hpp"
#include "test_support.hpp"

namespace qshape {
namespace {

namespace fs = std::filesystem;
using testing::expect_error;
using testing::run_command;
using testing::shell_quote;

// A source model around random networks, and a random Z for it (no file behind either).
SourceModel random_source(Algo algo) {
  RandomStream rng(11);
  const bool discrete = algo_traits(algo).discrete;
  const Task task = task_by_name(discrete ? "acrobot" : "pendulum");
  RunInfo info;
  info.task = task.name;
  info.algo = algo;
  std::optional<Mlp<float>> actor;
  if (!discrete) actor.emplace(std::vector<Eigen::Index>{3, 8, 1}, rng);
  SourceModel source{.path = "random source",
                     .info = info,
                     .task = task,
                     .network_name = discrete ? "q_network" : "critic_0",
                     .embedding_net = Mlp<float>(discrete ? std::vector<Eigen::Index>{6, 8, 3}
                                                          : std::vector<Eigen::Index>{4, 8, 1},
                                                 rng),
                     .actor = std::move(actor),
                     .critics = {},
                     .model_hash = {},
                     .unit_map = std::nullopt,
                     .optimizers = {}};
  source.model_hash = network_hash(source.embedding_net);
  if (source.actor) source.unit_map.emplace(source.task);
  return source;
}

ZSet random_z(const SourceModel& source) {
  RandomStream rng(12);
  ZSet z;
  z.embeddings.resize(source.embedding_dim(), 16);
  for (Eigen::Index i = 0; i < z.embeddings.size(); ++i) z.embeddings.data()[i] = static_cast<float>(rng.next_unit());
  z.values.resize(16);
  for (Eigen::Index i = 0; i < 16; ++i) z.values(i) = static_cast<float>(rng.next_uniform(-50, 0));
  z.model_hash = source.model_hash;
  z.network_name = source.network_name;
  z.source_task = source.task.name;
  return z;
}

// Small runs that still wrap their replay buffers, evaluate on a schedule,
// shape their rewards and step two envs at once.
DqnConfig small_dqn() {
  DqnConfig c;
  c.total_timesteps = 2400;
  c.learning_starts = 300;
  c.buffer_size = 900;
  c.batch_size = 16;
  c.net_arch = {16};
  c.n_envs = 2;
  c.target_update_interval = 100;
  c.exploration_fraction = 0.5;
  c.eval_freq = 600;
  c.eval_episodes = 2;
  c.learning_rate = 1e-3;
  return c;
}

ActorCriticConfig small_actor_critic(const std::string& algo) {
  ActorCriticConfig c = actor_critic_defaults(algo);
  c.total_timesteps = 1600;
  c.learning_starts = 400;
  c.buffer_size = 1000;
  c.batch_size = 16;
  c.net_arch_actor = {8};
  c.net_arch_critic = {8};
  c.n_envs = 2;
  c.eval_freq = 800;
  c.eval_episodes = 2;
  c.action_noise = algo == "td3" ? "ornstein-uhlenbeck" : "normal";
  c.action_noise_std = 0.3;
  // TD3: phases of 2 vector steps; DDPG: of whole episodes (an episode of
  // either env ends one: every 200 vector steps here).
  c.train_freq = algo == "td3" ? 2 : 1;
  c.train_freq_unit = algo == "td3" ? "step" : "episode";
  c.gradient_steps = algo == "td3" ? 2 : -1;
  return c;
}

Transfer shaping_for(const TargetLearner& learner, const Task& task, const SourceModel& source, const ZSet& z) {
  return make_transfer("shaping", learner, task, &source, &z, 3);
}

void expect_same_curves(const TrainCurves& a, const TrainCurves& b) {
  EXPECT_EQ(a.steps, b.steps);
  EXPECT_EQ(a.updates, b.updates);
  ASSERT_EQ(a.episodes.size(), b.episodes.size());
  for (std::size_t i = 0; i < a.episodes.size(); ++i) {
    EXPECT_EQ(a.episodes[i].episode_return, b.episodes[i].episode_return) << i;
    EXPECT_EQ(a.episodes[i].length, b.episodes[i].length) << i;
    EXPECT_EQ(a.episodes[i].end_step, b.episodes[i].end_step) << i;
  }
  ASSERT_EQ(a.evals.size(), b.evals.size());
  for (std::size_t i = 0; i < a.evals.size(); ++i) {
    EXPECT_EQ(a.evals[i].step, b.evals[i].step) << i;
    EXPECT_EQ(a.evals[i].returns, b.evals[i].returns) << i;
  }
}

template <class T>
std::vector<T> values(std::span<const T> s) {
  return {s.begin(), s.end()};
}

void expect_same_buffer(const ReplayBuffer& a, const ReplayBuffer& b) {
  EXPECT_EQ(a.size(), b.size());
  EXPECT_EQ(a.position(), b.position());
  EXPECT_EQ(values(a.obs()), values(b.obs()));
  EXPECT_EQ(values(a.next_obs()), values(b.next_obs()));
  EXPECT_EQ(values(a.discrete_actions()), values(b.discrete_actions()));
  EXPECT_EQ(values(a.actions()), values(b.actions()));
  EXPECT_EQ(values(a.rewards()), values(b.rewards()));
  EXPECT_EQ(values(a.terminated()), values(b.terminated()));
  EXPECT_EQ(values(a.truncated()), values(b.truncated()));
  EXPECT_EQ(values(a.phi()), values(b.phi()));
  EXPECT_EQ(values(a.phi_next()), values(b.phi_next()));
}

template <class Scalar>
void expect_same_net(const Mlp<Scalar>& a, const Mlp<Scalar>& b, const std::string& name) {
  EXPECT_TRUE(a.parameters() == b.parameters()) << name;
}

template <class Scalar>
void expect_same_adam(const Adam<Scalar>& a, const Adam<Scalar>& b, const std::string& name) {
  EXPECT_EQ(a.step_count(), b.step_count()) << name;
  EXPECT_TRUE(a.first_moment() == b.first_moment()) << name;
  EXPECT_TRUE(a.second_moment() == b.second_moment()) << name;
}

// A TrainControl that stops the run at the first phase end at or past
// `stop_step`, through a checkpoint file (write, then read back).
struct Interruption {
  fs::path file;
  std::int64_t stop_step;
  std::int64_t stopped_at = -1;
  TrainControl control() {
    TrainControl c;
    c.at_phase_end = [this](std::int64_t step, const std::function<StateArchive()>& snapshot,
                            const ReplayBuffer& buffer) {
      if (step < stop_step) return true;
      write_train_checkpoint(file, "test run", step, snapshot(), buffer);
      stopped_at = step;
      return false;
    };
    return c;
  }
};

class TrainResume : public testing::TempDirTest {};

// DQN with shaping: stopped at three points (before learning starts, in the
// middle, just before the end) and resumed from the file, every run ends
// where the uninterrupted one does: networks, target, Adam, replay buffer
// (potentials too) and curves.
TEST_F(TrainResume, DqnResumedFromACheckpointFileIsBitIdentical) {
  const DqnConfig c = small_dqn();
  const Task task = task_by_name("acrobot-restricted");
  const SourceModel source = random_source(Algo::Dqn);
  const ZSet z = random_z(source);
  Transfer whole_transfer = shaping_for(target_learner(c), task, source, z);
  const DqnRun whole = train_dqn(c, task, 9, {}, &whole_transfer);
  ASSERT_FALSE(whole.stopped);
  for (const std::int64_t stop_step : {200, 1200, 2390}) {
    SCOPED_TRACE("stopped at " + std::to_string(stop_step));
    Interruption stop{file("dqn.ckpt.h5"), stop_step};
    TrainControl first = stop.control();
    Transfer transfer = shaping_for(target_learner(c), task, source, z);
    const DqnRun part = train_dqn(c, task, 9, {}, &transfer, &first);
    ASSERT_TRUE(part.stopped);
    EXPECT_GE(stop.stopped_at, stop_step);
    EXPECT_LT(part.curves.steps, c.total_timesteps);

    TrainCheckpoint checkpoint = read_train_checkpoint(stop.file);
    EXPECT_EQ(checkpoint.step, stop.stopped_at);
    TrainControl resume{.at_phase_end = {}, .resume = &checkpoint.state, .resume_buffer = std::move(checkpoint.buffer)};
    Transfer again = shaping_for(target_learner(c), task, source, z);
    const DqnRun rest = train_dqn(c, task, 9, {}, &again, &resume);
    ASSERT_FALSE(rest.stopped);
    expect_same_net(rest.agent->q_network(), whole.agent->q_network(), "q_network");
    expect_same_net(rest.agent->target_network(), whole.agent->target_network(), "target");
    expect_same_adam(rest.agent->optimizer(), whole.agent->optimizer(), "adam");
    expect_same_buffer(*rest.buffer, *whole.buffer);
    expect_same_curves(rest.curves, whole.curves);
  }
}

// TD3 (Ornstein-Uhlenbeck noise, shaping with Phi(s, a)) and DDPG (phases
// of whole episodes, Gaussian noise): the same, with the actor, the critics,
// their targets, every optimiser and the update count.
TEST_F(TrainResume, ActorCriticResumedFromACheckpointFileIsBitIdentical) {
  for (const std::string algo : {"td3", "ddpg"}) {
    const ActorCriticConfig c = small_actor_critic(algo);
    const Task task = task_by_name("pendulum-restricted");
    const SourceModel source = random_source(Algo::Td3);
    const ZSet z = random_z(source);
    Transfer whole_transfer = shaping_for(target_learner(c), task, source, z);
    const ActorCriticRun whole = train_actor_critic(c, task, 4, {}, &whole_transfer);
    for (const std::int64_t stop_step : {100, 800, 1100}) {
      SCOPED_TRACE(algo + " stopped at " + std::to_string(stop_step));
      Interruption stop{file(algo + ".ckpt.h5"), stop_step};
      TrainControl first = stop.control();
      Transfer transfer = shaping_for(target_learner(c), task, source, z);
      const ActorCriticRun part = train_actor_critic(c, task, 4, {}, &transfer, &first);
      ASSERT_TRUE(part.stopped);

      TrainCheckpoint checkpoint = read_train_checkpoint(stop.file);
      TrainControl resume{.at_phase_end = {}, .resume = &checkpoint.state,
                          .resume_buffer = std::move(checkpoint.buffer)};
      Transfer again = shaping_for(target_learner(c), task, source, z);
      const ActorCriticRun rest = train_actor_critic(c, task, 4, {}, &again, &resume);
      ASSERT_FALSE(rest.stopped);
      const auto& a = *rest.agent;
      const auto& b = *whole.agent;
      EXPECT_EQ(a.num_updates(), b.num_updates());
      expect_same_net(a.actor(), b.actor(), "actor");
      expect_same_net(a.target_actor(), b.target_actor(), "target actor");
      expect_same_adam(a.actor_optimizer(), b.actor_optimizer(), "actor adam");
      for (std::size_t i = 0; i < a.num_critics(); ++i) {
        expect_same_net(a.critic(i), b.critic(i), "critic");
        expect_same_net(a.target_critic(i), b.target_critic(i), "target critic");
        expect_same_adam(a.critic_optimizer(i), b.critic_optimizer(i), "critic adam");
      }
      expect_same_buffer(*rest.buffer, *whole.buffer);
      expect_same_curves(rest.curves, whole.curves);
    }
  }
}

// A checkpoint of another seed, and a damaged or foreign file, are refused with the reason.
TEST_F(TrainResume, AMismatchedOrDamagedCheckpointIsRefused) {
  const DqnConfig c = small_dqn();
  const Task task = task_by_name("acrobot");
  Interruption stop{file("dqn.ckpt.h5"), 1000};
  TrainControl first = stop.control();
  ASSERT_TRUE(train_dqn(c, task, 1, {}, nullptr, &first).stopped);
  TrainCheckpoint checkpoint = read_train_checkpoint(stop.file);
  TrainControl other_seed{.at_phase_end = {}, .resume = &checkpoint.state, .resume_buffer = nullptr};
  expect_error<std::runtime_error>([&] { train_dqn(c, task, 2, {}, nullptr, &other_seed); }, {"does not resume this run", "another seed"});

  DqnConfig bigger = c;
  bigger.buffer_size = 1000;
  TrainCheckpoint again = read_train_checkpoint(stop.file);
  TrainControl other_buffer{.at_phase_end = {}, .resume = &again.state, .resume_buffer = std::move(again.buffer)};
  expect_error<std::runtime_error>([&] { train_dqn(bigger, task, 1, {}, nullptr, &other_buffer); },
                                   {"the saved run: its replay buffer does not fit"});

  const auto size = fs::file_size(stop.file);
  fs::resize_file(stop.file, size / 2);
  expect_error<std::runtime_error>([&] { read_train_checkpoint(stop.file); }, {"dqn.ckpt.h5"});
}

// NaN weights make the first update's loss NaN: the run stops as diverged,
// naming the step and the network, instead of training on garbage.
TEST(TrainDiverged, NonFiniteLossesAndActionsStopTheRunNamingStepAndNetwork) {
  const DqnConfig c = small_dqn();
  Transfer nan_q;
  RandomStream rng(1);
  nan_q.initial_q.emplace(std::vector<Eigen::Index>{6, 16, 3}, rng);
  nan_q.initial_q->parameters()(0) = std::numeric_limits<float>::quiet_NaN();
  try {
    train_dqn(c, task_by_name("acrobot"), 1, {}, &nan_q);
    ADD_FAILURE() << "a NaN Q-network trained";
  } catch (const DivergedError& e) {
    EXPECT_EQ(e.network(), "q_network");
    EXPECT_GT(e.step(), c.learning_starts);
    EXPECT_NE(std::string(e.what()).find("diverged at step " + std::to_string(e.step()) + ": q_network"),
              std::string::npos)
        << e.what();
  }

  const ActorCriticConfig ac = small_actor_critic("td3");
  Transfer nan_actor;
  nan_actor.initial_actor.emplace(std::vector<Eigen::Index>{3, 8, 1}, rng);
  for (int i = 0; i < 2; ++i) nan_actor.initial_critics.emplace_back(std::vector<Eigen::Index>{4, 8, 1}, rng);
  nan_actor.initial_actor->parameters().setConstant(std::numeric_limits<float>::quiet_NaN());
  try {
    train_actor_critic(ac, task_by_name("pendulum"), 1, {}, &nan_actor);
    ADD_FAILURE() << "a NaN actor trained";
  } catch (const DivergedError& e) {
    EXPECT_GE(e.step(), ac.learning_starts);
    EXPECT_TRUE(e.network() == "actor" || e.network() == "critics") << e.what();
  }
}

std::string cli(const fs::path& dir, const std::string& args) {
  return "cd " + shell_quote(dir.string()) + " && " + shell_quote(QSHAPE_CLI_PATH) + " " + args;
}

// What a run file holds that a resumed run must reproduce: the Q-network,
// its Adam state, the training episodes and the evaluations.
struct RunFileContent {
  std::vector<float> q_network, exp_avg_sq;
  std::vector<double> episode_returns, eval_returns;
  std::vector<std::int64_t> end_steps;
  bool operator==(const RunFileContent&) const = default;
};

RunFileContent content_of(const fs::path& path) {
  const SourceModel model = load_source_model(path.string());
  const auto root = h5::File::open(path).root();
  const auto& q = model.embedding_net.parameters();
  const auto& v = model.optimizers.at(0).second_moment;
  return {{q.data(), q.data() + q.size()},
          {v.data(), v.data() + v.size()},
          root.read_1d<double>("curves/train/episode_return"),
          root.read_2d<double>("curves/eval/returns").values,
          root.read_1d<std::int64_t>("curves/train/end_step")};
}

class TrainCommandResume : public testing::TempDirTest {};

// `qshape train` stopped by SIGINT, SIGTERM or SIGHUP saves its state and
// exits 128 + the signal's number; the same command with --resume then
// writes the run file an uninterrupted run writes, and removes the checkpoint.
TEST_F(TrainCommandResume, AStopSignalCheckpointsAndTheResumedRunIsBitIdentical) {
  const std::string args =
      "train --algo dqn --preset zoo --task acrobot-restricted --steps 40000 --set learning_starts=1000 "
      "--set net_arch=[32] --set eval_freq=10000 --seed 7 --quiet";
  const auto whole = run_command(cli(dir(), args + " --out whole.h5"));
  ASSERT_EQ(whole.exit_code, 0) << whole.output;
  const RunFileContent expected = content_of(file("whole.h5"));
  for (const auto& [signal, code] : {std::pair{"INT", 130}, std::pair{"TERM", 143}, std::pair{"HUP", 129}}) {
    SCOPED_TRACE(std::string("SIG") + signal);
    const std::string out = std::string("run_") + signal + ".h5";
    const auto stopped = run_command("cd " + shell_quote(dir().string()) + "; " + shell_quote(QSHAPE_CLI_PATH) + " " +
                                     args + " --checkpoint-every 2000 --out " + out + " 2>&1 & pid=$!; while [ ! -e " + out + ".checkpoint.h5 ]; do "
                                     "kill -0 $pid 2>/dev/null || break; sleep 0.01; done; kill -" + signal +
                                     " $pid; wait $pid; echo exit=$?");
    ASSERT_NE(stopped.output.find("exit=" + std::to_string(code)), std::string::npos) << stopped.output;
    EXPECT_NE(stopped.output.find(std::string("stopped by SIG") + signal + " at step "), std::string::npos)
        << stopped.output;
    EXPECT_FALSE(fs::exists(file(out)));
    ASSERT_TRUE(fs::exists(file(out + ".checkpoint.h5")));

    const auto fresh = run_command(cli(dir(), args + " --out " + out));
    EXPECT_EQ(fresh.exit_code, 2) << fresh.output;  // a checkpoint is there: neither silently resumed nor lost
    EXPECT_NE(fresh.output.find("add --resume to continue it"), std::string::npos) << fresh.output;
    const auto other = run_command(cli(dir(), args + " --set learning_rate=0.01 --resume --out " + out));
    EXPECT_EQ(other.exit_code, 1) << other.output;
    EXPECT_NE(other.output.find("checkpoint of another run"), std::string::npos) << other.output;

    const auto resumed = run_command(cli(dir(), args + " --checkpoint-every 2000 --resume --out " + out));
    ASSERT_EQ(resumed.exit_code, 0) << resumed.output;
    EXPECT_FALSE(fs::exists(file(out + ".checkpoint.h5")));
    EXPECT_TRUE(content_of(file(out)) == expected);
  }
  const auto nothing = run_command(cli(dir(), args + " --resume --out none.h5"));
  EXPECT_EQ(nothing.exit_code, 2) << nothing.output;
  EXPECT_NE(nothing.output.find("no checkpoint"), std::string::npos) << nothing.output;
}

}  // namespace
}  // namespace qshape
