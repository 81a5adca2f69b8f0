// DQN with Stable-Baselines3 semantics (SB3 1.2 / 2.x DQN): the same setting
// names and meanings, so hyperparameters from papers and rl-baselines3-zoo
// can be copied as they are. Discrete tasks only (a torque table, on any environment).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "qshape/nn/adam.hpp"
#include "qshape/nn/mlp.hpp"
#include "qshape/agents/off_policy.hpp"
#include "qshape/agents/replay_buffer.hpp"
#include "qshape/core/settings.hpp"
#include "qshape/envs/task.hpp"
#include "qshape/agents/training.hpp"
#include "qshape/transfer/transfer.hpp"

namespace qshape {

// Defaults are SB3 1.2's DQN defaults (the paper's settings).
struct DqnConfig {
  std::int64_t total_timesteps = 100'000;
  double learning_rate = 1e-4;
  std::int64_t buffer_size = 1'000'000;
  std::int64_t learning_starts = 50'000;
  std::int64_t batch_size = 32;
  double tau = 1.0;
  double gamma = 0.99;
  std::int64_t train_freq = 4;
  std::int64_t gradient_steps = 1;
  std::int64_t target_update_interval = 10'000;
  double exploration_fraction = 0.1;
  double exploration_initial_eps = 1.0;
  double exploration_final_eps = 0.05;
  double max_grad_norm = 10;
  std::vector<std::int64_t> net_arch = {64, 64};
  std::int64_t n_envs = 1;
  std::string loss = "huber";
  std::int64_t eval_freq = 10'000;
  std::int64_t eval_episodes = 10;
  double shaping_scale = 1;  // factor on the shaping term (transfer.hpp)

  // Names, bounds and documentation of every setting.
  static const SettingsSchema<DqnConfig>& schema();
};

// Loads data/presets/dqn/<name>.toml on top of the defaults; throws naming
// the preset and the known ones if there is no such file.
DqnConfig dqn_preset(const std::string& name);

// The target-learner description make_transfer needs (transfer.hpp).
TargetLearner target_learner(const DqnConfig& config);

// SB3's linear exploration schedule at a progress (fraction of
// total_timesteps done, in [0, 1]).
double dqn_exploration_rate(const DqnConfig& config, double progress);

// Online and target Q-networks with their optimiser.
class DqnAgent {
 public:
  // Networks obs_dim -> net_arch -> num_actions, initialised from `seed`
  // (the target a copy of the online net).
  DqnAgent(const DqnConfig& config, std::size_t obs_dim, std::size_t num_actions, std::uint64_t seed);

  // actions[i] = argmax_a Q(obs_i, a) (lowest index on ties) for n
  // observations stored feature-major (obs[k * n + i]).
  void greedy_actions(const float* obs, std::size_t n, std::int32_t* actions);
  // One gradient step on a minibatch: Huber (or MSE) TD loss against
  // r + gamma * (1 - terminated) * max_a' Q_target(s', a'), gradient-norm
  // clipping, Adam. Returns the loss; throws DivergedError if it is not finite.
  double train_step(const Minibatch& batch);
  // target <- tau * online + (1 - tau) * target.
  void update_target();
  // From now on every TD target gets the shaping term of transfer.hpp,
  // scale * (gamma * (1 - terminated) * phi_next - phi), from the
  // minibatch's cached potentials (which it must then carry).
  void enable_shaping(double scale, TerminalPotential terminal = TerminalPotential::Zero);
  // Starts from the weights of q (the direct method): online and target
  // become q; the optimiser state stays fresh, or becomes `optimizer` if
  // given (direct:carry). Throws if the sizes differ.
  void load_q_network(const Mlp<float>& q, const AdamState<float>* optimizer = nullptr);

  Mlp<float>& q_network() { return q_; }
  const Mlp<float>& q_network() const { return q_; }
  const Mlp<float>& target_network() const { return target_; }
  const Adam<float>& optimizer() const { return adam_; }
  // Online and target networks and the optimiser, as entries prefix/...
  void save_state(StateArchive& archive, const std::string& prefix) const;
  void restore_state(const StateArchive& archive, const std::string& prefix);
  // The TD targets (1 x B) of the last train_step, shaping included.
  const Eigen::MatrixXf& last_td_target() const { return td_target_; }

 private:
  DqnConfig config_;
  bool shaping_ = false;
  double shaping_scale_ = 1;
  TerminalPotential terminal_ = TerminalPotential::Zero;
  Mlp<float> q_;
  Mlp<float> target_;
  Adam<float> adam_;
  MlpScratch<float> scratch_;
  Eigen::MatrixXf obs_;          // [obs_dim x n] acting input
  Eigen::MatrixXf q_values_;     // [num_actions x n] acting output
  Eigen::MatrixXf next_q_;       // [num_actions x B] target network output
  Eigen::MatrixXf q_taken_;      // [1 x B] Q(s, a) of the sampled actions
  Eigen::MatrixXf td_target_;    // [1 x B]
  Eigen::MatrixXf d_taken_;      // [1 x B] dLoss/dQ(s, a)
  Eigen::MatrixXf d_output_;     // [num_actions x B] dLoss/dOutput
};

// A trained DQN: the agent, its replay buffer and what the run recorded.
struct DqnRun {
  std::unique_ptr<DqnAgent> agent;
  std::unique_ptr<ReplayBuffer> buffer;
  TrainCurves curves;
  bool stopped = false;  // a TrainControl hook stopped it before total_timesteps
};

// Trains DQN on a discrete task; a pure function of (config, task, seed,
// transfer). Evaluates every eval_freq steps and at the end with
// eval_episodes greedy episodes; reports progress about once a second if
// `progress` is set. `transfer` (null = scratch) supplies the direct
// method's initial weights and the shaping potential (transfer.hpp); with
// shaping, Phi(s) and Phi(s') are computed as transitions enter the buffer
// and stored with them. `control` adds checkpoints and resuming (off_policy.hpp).
DqnRun train_dqn(const DqnConfig& config, const Task& task, std::uint64_t seed, const ProgressFn& progress = {},
                 Transfer* transfer = nullptr, TrainControl* control = nullptr);

// Raw returns of `episodes` greedy episodes of q on `task`, run as one batch
// of `episodes` environments seeded with `seed`.
std::vector<double> evaluate_dqn(const Mlp<float>& q, const Task& task, std::int64_t episodes, std::uint64_t seed);

}  // namespace qshape
