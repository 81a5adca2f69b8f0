// A discretised Pendulum (a torque table on the pendulum's dynamics), added as
// a task alone: DQN trains on it, sample-z rolls out its source and the
// potential grid covers its state space, through the same code as Acrobot.
#include <gtest/gtest.h>

#include <cmath>

#include "qshape/agents/dqn.hpp"
#include "qshape/envs/task.hpp"
#include "qshape/io/hdf5_io.hpp"
#include "test_support.hpp"

namespace qshape {
namespace {

TEST(DiscretePendulum, IsABuiltInTorqueTableOnThePendulum) {
  const Task task = task_by_name("pendulum-discrete");
  EXPECT_EQ(task.family, EnvFamily::Pendulum);
  EXPECT_EQ(task.action_space.torques(), (std::vector<double>{-2, -1, 0, 1, 2}));
  EXPECT_EQ(task.obs_dim(), 3u);
}

TEST(DiscretePendulum, DqnTrainsOnItAsOnAcrobot) {
  DqnConfig c;
  c.total_timesteps = 1000;
  c.learning_starts = 200;
  c.buffer_size = 1000;
  c.batch_size = 16;
  c.net_arch = {16};
  c.n_envs = 2;
  c.target_update_interval = 100;
  c.eval_freq = 0;
  c.eval_episodes = 2;
  const DqnRun run = train_dqn(c, task_by_name("pendulum-discrete"), 3);
  EXPECT_EQ(run.agent->q_network().input_size(), 3);
  EXPECT_EQ(run.agent->q_network().output_size(), 5);
  ASSERT_EQ(run.curves.episodes.size(), 4u);  // 1000 steps over 2 envs: 2 x 2 episodes of 200
  for (const auto& e : run.curves.episodes) {
    EXPECT_EQ(e.length, 200);  // Pendulum never terminates: truncated at its time limit
    EXPECT_LT(e.episode_return, 0);
  }
  EXPECT_GT(run.curves.updates, 0);
  const DqnRun again = train_dqn(c, task_by_name("pendulum-discrete"), 3);
  EXPECT_EQ(again.agent->q_network().parameters(), run.agent->q_network().parameters());
}

class DiscretePendulumCli : public testing::TempDirTest {
 protected:
  testing::CommandResult qshape(const std::string& args) {
    return testing::run_command("cd " + testing::shell_quote(dir().string()) + " && " +
                                testing::shell_quote(QSHAPE_CLI_PATH) + " " + args + " 2>&1");
  }
};

TEST_F(DiscretePendulumCli, TrainSampleZAndThePotentialGridWorkOnIt) {
  const auto train = qshape("train --algo dqn --task pendulum-discrete --steps 1200 --set learning_starts=200 "
                            "--set eval_freq=0 --set eval_episodes=1 --quiet --out src.h5");
  ASSERT_EQ(train.exit_code, 0) << train.output;
  const auto z = qshape("sample-z --model src.h5 --episodes 2 --out z.h5");
  ASSERT_EQ(z.exit_code, 0) << z.output;
  const auto potential = qshape("potential --model src.h5 --z z.h5 --task pendulum-discrete --grid 9 --out phi.h5");
  ASSERT_EQ(potential.exit_code, 0) << potential.output;
  const auto phi_file = h5::File::open(file("phi.h5"));
  const auto phi = phi_file.root().read_2d<float>("phi");
  EXPECT_EQ(phi.rows, 9u);  // 9 x 9 states of (theta, thdot), no action axis for a DQN source
  EXPECT_EQ(phi.cols, 9u);
  for (const float v : phi.values) EXPECT_TRUE(std::isfinite(v));
}

}  // namespace
}  // namespace qshape
