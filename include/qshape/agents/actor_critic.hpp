// DDPG and TD3 with Stable-Baselines3 semantics (SB3 1.2 / 2.x TD3.train and
// OffPolicyAlgorithm.collect_rollouts): the same setting names and meanings,
// so hyperparameters from papers and rl-baselines3-zoo can be copied as they
// are. SB3's DDPG is TD3 with one critic, policy_delay 1 and no target policy
// smoothing; here algo = "ddpg" means one critic and its defaults set the
// other two. Continuous tasks only (one torque: the Pendulum family).
//
// Action units, as SB3's: the actor ends in tanh, so it speaks the scaled
// space y in [-1, 1] of its Box; exploration noise (action_noise_std) and
// target smoothing noise (target_policy_noise, target_noise_clip) are added
// to y and the sum clipped to [-1, 1]; the replay buffer stores y and the
// critics read y. Only the environment sees torques: the task's
// UnitActionMap turns y into the torque it commands (clip: 2y on Pendulum,
// the environment clipping it into the task's intervals; rescale: onto the
// intervals). For the source Pendulum [-2, 2], std 0.1 in y is 0.2 N m.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "qshape/core/algo.hpp"
#include "qshape/nn/adam.hpp"
#include "qshape/nn/mlp.hpp"
#include "qshape/agents/off_policy.hpp"
#include "qshape/agents/replay_buffer.hpp"
#include "qshape/core/settings.hpp"
#include "qshape/envs/task.hpp"
#include "qshape/agents/training.hpp"
#include "qshape/transfer/transfer.hpp"

namespace qshape {

// A dynamic column-major matrix of Scalar (features x batch).
template <class Scalar>
using ActorCriticMatrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;

// Defaults are SB3 1.2's TD3 defaults (the paper's settings);
// actor_critic_defaults("ddpg") gives SB3 1.2's DDPG.
struct ActorCriticConfig {
  std::string algo = "td3";  // "td3": twin critics; "ddpg": one critic
  std::int64_t total_timesteps = 100'000;
  double learning_rate = 1e-3;  // actor and critics (SB3 uses one schedule for both)
  std::int64_t buffer_size = 1'000'000;
  std::int64_t learning_starts = 100;
  std::int64_t batch_size = 100;
  double tau = 0.005;
  double gamma = 0.99;
  std::int64_t train_freq = 1;
  std::string train_freq_unit = "episode";  // SB3 < 2.3: train_freq = (1, "episode")
  std::int64_t gradient_steps = -1;
  std::string action_noise = "none";  // "none", "normal" or "ornstein-uhlenbeck"
  double action_noise_std = 0.1;      // sigma, in the scaled space y
  std::int64_t policy_delay = 2;
  double target_policy_noise = 0.2;   // std, in the scaled space y
  double target_noise_clip = 0.5;     // in the scaled space y
  std::vector<std::int64_t> net_arch_actor = {400, 300};
  std::vector<std::int64_t> net_arch_critic = {400, 300};
  std::int64_t n_envs = 1;
  std::int64_t eval_freq = 10'000;
  std::int64_t eval_episodes = 10;
  double shaping_scale = 1;  // factor on the shaping term (transfer.hpp)

  // Critics of the algo: 2 for td3, 1 for ddpg.
  std::size_t num_critics() const { return algo_traits(algo_by_name(algo)).num_critics; }

  // Names, bounds and documentation of every setting.
  static const SettingsSchema<ActorCriticConfig>& schema();
};

// SB3 1.2's defaults of `algo` ("td3" or "ddpg"); throws naming an unknown algo.
ActorCriticConfig actor_critic_defaults(const std::string& algo);
// Loads data/presets/<algo>/<name>.toml on top of actor_critic_defaults(algo);
// throws naming the preset and the known ones if there is no such file.
ActorCriticConfig actor_critic_preset(const std::string& algo, const std::string& name);

// The target-learner description make_transfer needs (transfer.hpp).
TargetLearner target_learner(const ActorCriticConfig& config);

// SB3 target policy smoothing: y <- clip(y + clip(e, -clip, clip), -1, 1) with
// e ~ N(0, std^2) drawn from rng entry by entry in column-major order (one
// next_normal each); no draws and no change if std or clip is 0.
template <class Scalar>
void add_target_policy_noise(Eigen::Ref<ActorCriticMatrix<Scalar>> y, double std, double clip, RandomStream& rng);

// x ((obs_dim + action_dim) x B) = [obs; actions]: the layout of a critic's
// input (actions scaled, in [-1, 1]). The last hidden layer of critic(0) on x is the embedding z(s, a) of
// the transfer method (Mlp::infer with an embedding output).
template <class Scalar>
void stack_critic_input(Eigen::Ref<ActorCriticMatrix<Scalar>> x,
                        const Eigen::Ref<const ActorCriticMatrix<Scalar>>& obs,
                        const Eigen::Ref<const ActorCriticMatrix<Scalar>>& actions);

// What one gradient step did.
struct ActorCriticStep {
  double critic_loss;  // sum over critics of MSE(Q_i(s, a), target)
  bool actor_updated;  // this step was a policy_delay step
  double actor_loss;   // -mean Q_1(s, actor(s)) if actor_updated, else NaN
};

// Actor, critics, their targets and optimisers. float trains; double exists
// for gradient checks and hand-computed tests.
template <class Scalar>
class ActorCriticAgent {
 public:
  using Matrix = ActorCriticMatrix<Scalar>;
  using ConstMatrixRef = Eigen::Ref<const Matrix>;

  // Actor obs_dim -> net_arch_actor -> action_dim (tanh), num_critics()
  // critics (obs_dim + action_dim) -> net_arch_critic -> 1, PyTorch init from
  // `seed`, targets copies of the online nets, one Adam per net; the task's
  // action map turns scaled actions into torques. Throws naming the algo and
  // the space if `task` is not continuous.
  ActorCriticAgent(const ActorCriticConfig& config, std::size_t obs_dim, const Task& task, std::uint64_t seed);

  // unit_actions[k * n + i] = tanh(actor(obs_i))_k for n observations stored
  // feature-major (obs[k * n + i]); no noise.
  void act(const float* obs, std::size_t n, float* unit_actions);

  // One SB3 TD3.train gradient step on a minibatch (scaled actions): td_target, critic_loss_gradient and one Adam step per critic;
  // then, every policy_delay-th step (counting num_updates() after the
  // increment, as SB3's _n_updates), actor_loss_gradient, an Adam step on the
  // actor and Polyak updates (tau) of every critic target and the actor
  // target. No gradient clipping (SB3 TD3 has none).
  ActorCriticStep train_step(const Minibatch& batch, RandomStream& rng);

  // target (1 x B) = r + (1 - terminated) * gamma * min_i Q'_i(s', a') with
  // a' = target_actor(s') + clipped smoothing noise drawn from rng.
  void td_target(const ConstMatrixRef& next_obs, const ConstMatrixRef& rewards, const ConstMatrixRef& terminated,
                 RandomStream& rng, Matrix& target);
  // Sum over critics of MSE(Q_i(obs, actions), target); writes each
  // critic's dLoss/dparams into its gradient arena and returns the loss.
  double critic_loss_gradient(const ConstMatrixRef& obs, const ConstMatrixRef& actions, const ConstMatrixRef& target);
  // -mean_j Q_1(obs_j, tanh(actor(obs_j))); writes dLoss/dparams of the
  // actor (through critic 1's action input and tanh) into its gradient
  // arena, leaves critic 1's gradients alone, returns the loss.
  double actor_loss_gradient(const ConstMatrixRef& obs);

  // From now on every TD target gets the shaping term of transfer.hpp,
  // scale * (gamma * (1 - terminated) * Phi(s', a') - phi) (or without the
  // (1 - terminated) factor when the terminal potential is kept), with a'
  // the smoothed target action the target bootstraps on, Phi(s', a') from
  // `potential` at the torque a' commands (one batched source forward per
  // update) and phi = Phi(s, a) cached in the minibatch. `potential` must
  // outlive the agent.
  void enable_shaping(ShapingPotential* potential, double scale, TerminalPotential terminal = TerminalPotential::Zero);
  // Starts from these weights (the direct method): online nets and their
  // targets become copies; the optimiser state stays fresh, or becomes
  // `optimizers` (direct:carry: the actor's, then each critic's). Throws
  // naming the network if the layer sizes or the number of critics or
  // optimiser states differ.
  void load_weights(const Mlp<float>& actor, const std::vector<Mlp<float>>& critics,
                    const std::vector<AdamState<float>>& optimizers = {});

  const ActorCriticConfig& config() const { return config_; }
  const UnitActionMap& action_map() const { return map_; }
  std::size_t num_critics() const { return critics_.size(); }
  Mlp<Scalar>& actor() { return actor_; }
  const Mlp<Scalar>& actor() const { return actor_; }
  const Mlp<Scalar>& target_actor() const { return target_actor_; }
  Mlp<Scalar>& critic(std::size_t i) { return critics_.at(i); }
  const Mlp<Scalar>& critic(std::size_t i) const { return critics_.at(i); }
  const Mlp<Scalar>& target_critic(std::size_t i) const { return target_critics_.at(i); }
  const Adam<Scalar>& actor_optimizer() const { return actor_adam_; }
  const Adam<Scalar>& critic_optimizer(std::size_t i) const { return critic_adams_.at(i); }
  // The TD targets (1 x B) of the last train_step, shaping included.
  const Matrix& last_td_target() const { return target_; }
  // Networks, their targets, optimisers and the update count, as entries prefix/...
  void save_state(StateArchive& archive, const std::string& prefix) const;
  void restore_state(const StateArchive& archive, const std::string& prefix);
  // Gradient steps taken (SB3's _n_updates).
  std::int64_t num_updates() const { return num_updates_; }

 private:
  ActorCriticConfig config_;
  UnitActionMap map_;
  Eigen::Index obs_dim_;
  Eigen::Index action_dim_;
  Mlp<Scalar> actor_;
  Mlp<Scalar> target_actor_;
  std::vector<Mlp<Scalar>> critics_;
  std::vector<Mlp<Scalar>> target_critics_;
  Adam<Scalar> actor_adam_;
  std::vector<Adam<Scalar>> critic_adams_;
  std::int64_t num_updates_ = 0;
  ShapingPotential* potential_ = nullptr;  // shaping, if enabled
  double shaping_scale_ = 1;
  TerminalPotential terminal_ = TerminalPotential::Zero;
  MlpScratch<Scalar> scratch_;
  Matrix act_obs_;      // [obs_dim x n] acting input
  Matrix act_y_;        // [action_dim x n] acting output
  Matrix obs_;          // [obs_dim x B] minibatch s
  Matrix actions_;      // [action_dim x B] minibatch a (scaled)
  Matrix next_obs_;     // [obs_dim x B] minibatch s'
  Matrix rewards_;      // [1 x B]
  Matrix terminated_;   // [1 x B], 1 = terminal
  Matrix target_;       // [1 x B] TD target
  Matrix next_y_;       // [action_dim x B] smoothed target-actor output in [-1, 1]
  Matrix next_torque_;  // [action_dim x B] the torques next_y_ commands (shaping)
  Matrix critic_in_;    // [(obs_dim + action_dim) x B] critic input
  Matrix next_q_;       // [1 x B] one target critic's output
  Matrix min_next_q_;   // [1 x B] minimum over the target critics
  Matrix d_q_;          // [1 x B] dLoss/dQ
  Matrix y_;            // [action_dim x B] tanh(actor(s)) of the actor loss
  Matrix d_pre_;        // [action_dim x B] dLoss/d(actor pre-tanh output)
  Matrix phi_;          // [1 x B] cached Phi(s, a) of the minibatch
  Matrix phi_next_;     // [1 x B] Phi(s', a')
  Eigen::VectorXf phi_next_float_;  // [B] the potential's output
};

extern template class ActorCriticAgent<float>;
extern template class ActorCriticAgent<double>;

// A trained actor-critic: the agent, its replay buffer and what the run recorded.
struct ActorCriticRun {
  std::unique_ptr<ActorCriticAgent<float>> agent;
  std::unique_ptr<ReplayBuffer> buffer;
  TrainCurves curves;
  bool stopped = false;  // a TrainControl hook stopped it before total_timesteps
};

// Trains TD3 or DDPG (config.algo) on a continuous task; a pure function of
// (config, task, seed, transfer). `transfer` (null = scratch) supplies the
// direct method's initial weights and the shaping potential (transfer.hpp);
// with shaping, Phi(s, a) is computed as a transition enters the buffer.
// Before learning_starts, actions are uniform in the scaled space (so, under
// rescale, uniform over the task's torques); exploration noise is
// added to the scaled action, as SB3 does, in both phases. Evaluates every
// eval_freq steps and at the end with eval_episodes greedy episodes;
// reports progress about once a second if `progress` is set. `control` adds
// checkpoints and resuming (off_policy.hpp).
ActorCriticRun train_actor_critic(const ActorCriticConfig& config, const Task& task, std::uint64_t seed,
                                  const ProgressFn& progress = {}, Transfer* transfer = nullptr,
                                  TrainControl* control = nullptr);

// Raw returns of `episodes` episodes of the actor (greedy: no noise) on
// `task`, run as one batch of `episodes` environments seeded with `seed`.
std::vector<double> evaluate_actor(const Mlp<float>& actor, const Task& task, std::int64_t episodes,
                                   std::uint64_t seed);

}  // namespace qshape
