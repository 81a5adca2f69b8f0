#include "qshape/agents/actor_critic.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <stdexcept>
#include <type_traits>

#include "qshape/core/data_dir.hpp"
#include "qshape/nn/loss.hpp"
#include "qshape/agents/off_policy.hpp"
#include "qshape/envs/env_batch.hpp"

namespace qshape {

namespace {

constexpr std::int64_t kMaxInt = std::numeric_limits<std::int64_t>::max();
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr std::size_t kActionDim = PendulumSpec::kActionDim;

// SB3 OrnsteinUhlenbeckActionNoise defaults.
constexpr double kOuTheta = 0.15;
constexpr double kOuDt = 1e-2;

std::vector<Eigen::Index> layer_sizes(std::size_t in, const std::vector<std::int64_t>& arch, std::size_t out) {
  std::vector<Eigen::Index> sizes{static_cast<Eigen::Index>(in)};
  for (auto h : arch) sizes.push_back(h);
  sizes.push_back(static_cast<Eigen::Index>(out));
  return sizes;
}

void check_algo(const std::string& algo) {
  if (algo != algo_traits(Algo::Td3).name && algo != algo_traits(Algo::Ddpg).name)
    throw std::invalid_argument("unknown actor-critic algo '" + algo + "'; known algos: td3, ddpg");
}

// The checks the schema makes on values read from settings, for configs
// filled in code.
void check_config(const ActorCriticConfig& c) {
  check_algo(c.algo);
  if (c.train_freq_unit != "step" && c.train_freq_unit != "episode")
    throw std::invalid_argument(c.algo + ": train_freq_unit '" + c.train_freq_unit + "' must be step or episode");
  if (c.action_noise != "none" && c.action_noise != "normal" && c.action_noise != "ornstein-uhlenbeck")
    throw std::invalid_argument(c.algo + ": action_noise '" + c.action_noise +
                                "' must be none, normal or ornstein-uhlenbeck");
  if (c.policy_delay < 1 || c.batch_size < 1 || c.n_envs < 1 || c.train_freq < 1 || c.eval_episodes < 1)
    throw std::invalid_argument(c.algo + ": policy_delay " + std::to_string(c.policy_delay) + ", batch_size " +
                                std::to_string(c.batch_size) + ", n_envs " + std::to_string(c.n_envs) +
                                ", train_freq " + std::to_string(c.train_freq) + " and eval_episodes " +
                                std::to_string(c.eval_episodes) + " must all be >= 1");
}

// `who` names the caller in the error ("td3", "evaluate_actor").
EnvBatch make_env(const std::string& who, const Task& task, std::size_t n, std::uint64_t seed) {
  if (task.action_space.is_discrete())
    throw std::invalid_argument(who + " needs a continuous task, got '" + task.name + "' with action space " +
                                task.action_space.describe());
  return EnvBatch(task, n, seed);
}

UnitActionMap checked_map(const ActorCriticConfig& config, const Task& task) {
  check_config(config);
  if (task.action_space.is_discrete())
    throw std::invalid_argument(config.algo + " needs a continuous action space, got " + task.action_space.describe());
  return UnitActionMap(task);
}

// torques (action_dim x B) = map(y) entry by entry.
template <class Scalar>
void to_torques(const UnitActionMap& map, const ActorCriticMatrix<Scalar>& y, ActorCriticMatrix<Scalar>& torques) {
  torques.resize(y.rows(), y.cols());
  const Eigen::Index size = y.size();  // both contiguous, same shape
  const Scalar* in = y.data();
  Scalar* out = torques.data();
  for (Eigen::Index i = 0; i < size; ++i) out[i] = static_cast<Scalar>(map.torque(in[i]));
}

// out = in, both rows x cols with column strides out_ld and in_ld. The
// blocks copied here are a few rows high (observations, torques), where an
// Eigen block assignment runs scalar with per-column overhead.
template <class Scalar>
void copy_block(Scalar* out, Eigen::Index out_ld, const Scalar* in, Eigen::Index in_ld, Eigen::Index rows,
                Eigen::Index cols) {
  for (Eigen::Index j = 0; j < cols; ++j)
    for (Eigen::Index k = 0; k < rows; ++k) out[k + j * out_ld] = in[k + j * in_ld];
}

// Exploration noise of the rollouts, one process per env and action entry:
// SB3's NormalActionNoise (sigma * N(0, 1)) or OrnsteinUhlenbeckActionNoise
// (mean 0, theta 0.15, dt 0.01, restarting at 0 when the env's episode ends),
// vectorised over envs as SB3's VectorizedActionNoise.
class ExplorationNoise {
 public:
  ExplorationNoise(const std::string& kind, double std, std::size_t n)
      : kind_(kind == "normal" ? Kind::Normal : kind == "ornstein-uhlenbeck" ? Kind::OrnsteinUhlenbeck : Kind::None),
        std_(std), n_(n), state_(kind_ == Kind::OrnsteinUhlenbeck ? kActionDim * n : 0, 0.0) {}

  // unit[k * n + i] <- clip(unit[k * n + i] + noise, -1, 1), drawing env by
  // env, entry by entry.
  void apply(float* unit, RandomStream& rng) {
    if (kind_ == Kind::None) return;
    for (std::size_t i = 0; i < n_; ++i)
      for (std::size_t k = 0; k < kActionDim; ++k) {
        const std::size_t at = k * n_ + i;
        double noise;
        if (kind_ == Kind::Normal) {
          noise = std_ * rng.next_normal();
        } else {
          state_[at] += kOuTheta * (0.0 - state_[at]) * kOuDt + std_ * std::sqrt(kOuDt) * rng.next_normal();
          noise = state_[at];
        }
        unit[at] = static_cast<float>(std::clamp(static_cast<double>(unit[at]) + noise, -1.0, 1.0));
      }
  }
  // The Ornstein-Uhlenbeck processes' state (empty for the other kinds).
  std::span<double> state() { return state_; }
  std::span<const double> state() const { return state_; }
  // Restarts env i's process (its episode ended).
  void reset(std::size_t i) {
    if (kind_ != Kind::OrnsteinUhlenbeck) return;
    for (std::size_t k = 0; k < kActionDim; ++k) state_[k * n_ + i] = 0.0;
  }

 private:
  enum class Kind { None, Normal, OrnsteinUhlenbeck };
  Kind kind_;
  double std_;
  std::size_t n_;
  std::vector<double> state_;  // [action_dim][n] Ornstein-Uhlenbeck state
};

// TD3's and DDPG's part of the off-policy loop (off_policy.hpp): the actor's
// actions (uniform before learning_starts) with exploration noise, and
// transitions carrying Phi(s, a) under shaping.
class ActorCriticLearner {
 public:
  ActorCriticLearner(const ActorCriticConfig& c, ActorCriticAgent<float>& agent, EnvBatch& env,
                     ShapingPotential* potential)
      : c_(c), agent_(agent), env_(env), potential_(potential), n_(env.size()),
        noise_(c.action_noise, c.action_noise_std, n_), unit_(kActionDim * n_), torques_(kActionDim * n_),
        phi_(potential ? n_ : 0), phi_next_(phi_.size()) {}

  EnvBatch& env() { return env_; }

  void act(const std::vector<float>& obs, bool random_phase, RandomStream& rng) {
    if (random_phase) {
      for (std::size_t i = 0; i < n_; ++i)
        for (std::size_t k = 0; k < kActionDim; ++k) unit_[k * n_ + i] = static_cast<float>(rng.next_uniform(-1, 1));
    } else {
      agent_.act(obs.data(), n_, unit_.data());
    }
    noise_.apply(unit_.data(), rng);
    const UnitActionMap& map = agent_.action_map();
    for (std::size_t j = 0; j < unit_.size(); ++j) {
      if (!std::isfinite(unit_[j]))
        throw DivergedError("actor", "action of env " + std::to_string(j % n_) + " is " + std::to_string(unit_[j]));
      torques_[j] = static_cast<float>(map.torque(unit_[j]));
    }
    env_.step(torques_.data());
  }

  void store(ReplayBuffer& buffer, const std::vector<float>& obs, const std::vector<float>& next_obs) {
    const EnvColumns<float>& out = env_.out();
    for (std::size_t i = 0; i < n_; ++i)
      if (out.terminated[i] || out.truncated[i]) noise_.reset(i);
    if (potential_) potential_->evaluate_feature_major(obs.data(), torques_.data(), n_, phi_.data());
    buffer.add_batch({.n = n_,
                      .obs = obs,
                      .next_obs = next_obs,
                      .actions = unit_,
                      .rewards = {out.reward.data(), n_},
                      .terminated = {out.terminated.data(), n_},
                      .truncated = {out.truncated.data(), n_},
                      .phi = phi_,
                      .phi_next = phi_next_});
  }

  void step_done(std::int64_t) {}
  void collection_done(ReplayBuffer&) {}
  void train_step(const Minibatch& minibatch, RandomStream& rng) { agent_.train_step(minibatch, rng); }

  std::vector<double> evaluate(std::uint64_t seed) {
    return evaluate_actor(agent_.actor(), env_.task(), c_.eval_episodes, seed);
  }

  void save_state(StateArchive& archive) const {
    agent_.save_state(archive, "learner");
    archive.put("learner/noise", std::as_const(noise_).state());
  }

  void restore_state(const StateArchive& archive) {
    agent_.restore_state(archive, "learner");
    archive.get("learner/noise", noise_.state());
  }

 private:
  const ActorCriticConfig& c_;
  ActorCriticAgent<float>& agent_;
  EnvBatch& env_;
  ShapingPotential* potential_;
  std::size_t n_;
  ExplorationNoise noise_;
  std::vector<float> unit_;               // [action_dim][n] scaled actions y
  std::vector<float> torques_;            // [action_dim][n] the torques y commands
  std::vector<float> phi_, phi_next_;     // shaping: Phi(s, a); 0 (Phi(s', a') follows the current target actor)
};

}  // namespace

const SettingsSchema<ActorCriticConfig>& ActorCriticConfig::schema() {
  static const SettingsSchema<ActorCriticConfig> schema = [] {
    SettingsSchema<ActorCriticConfig> s("td3/ddpg");
    using C = ActorCriticConfig;
    s.add("algo", &C::algo, {"td3", "ddpg"}, "td3: twin critics; ddpg: one critic");
    s.add("total_timesteps", &C::total_timesteps, 1, kMaxInt, "environment steps of the run (--steps)");
    s.add("learning_rate", &C::learning_rate, 0.0, 1.0, "Adam learning rate of the actor and the critics");
    s.add("buffer_size", &C::buffer_size, 1, kMaxInt, "replay buffer capacity (transitions)");
    s.add("learning_starts", &C::learning_starts, 0, kMaxInt, "steps of uniform random actions before learning");
    s.add("batch_size", &C::batch_size, 1, 1 << 20, "minibatch size");
    s.add("tau", &C::tau, 0.0, 1.0, "Polyak coefficient of the target updates");
    s.add("gamma", &C::gamma, 0.0, 1.0, "discount factor");
    s.add("train_freq", &C::train_freq, 1, kMaxInt, "train_freq_unit's between training phases");
    s.add("train_freq_unit", &C::train_freq_unit, {"step", "episode"},
          "unit of train_freq: vector-env steps, or episodes finished over all envs");
    s.add("gradient_steps", &C::gradient_steps, -1, kMaxInt,
          "gradient steps per phase (-1: as many as env steps collected)");
    s.add("action_noise", &C::action_noise, {"none", "normal", "ornstein-uhlenbeck"},
          "exploration noise on the scaled action (OU: theta 0.15, dt 0.01)");
    s.add("action_noise_std", &C::action_noise_std, 0.0, kInf,
          "sigma of the exploration noise, scaled units (1 = half the length of the torque space)");
    s.add("policy_delay", &C::policy_delay, 1, kMaxInt, "critic updates per actor and target update");
    s.add("target_policy_noise", &C::target_policy_noise, 0.0, kInf, "std of the target smoothing noise, scaled units");
    s.add("target_noise_clip", &C::target_noise_clip, 0.0, kInf, "clip of the target smoothing noise, scaled units");
    s.add("net_arch_actor", &C::net_arch_actor, 1, 1 << 16, "hidden layer widths of the actor");
    s.add("net_arch_critic", &C::net_arch_critic, 1, 1 << 16, "hidden layer widths of each critic");
    s.add("n_envs", &C::n_envs, 1, 1 << 20, "environments stepped together");
    s.add("eval_freq", &C::eval_freq, 0, kMaxInt, "env steps between greedy evaluations (0: only at the end)");
    s.add("eval_episodes", &C::eval_episodes, 1, 1 << 20, "greedy episodes per evaluation (one batch)");
    s.add("shaping_scale", &C::shaping_scale, 0.0, kInf,
          "factor on the shaping term gamma * Phi(s', a') - Phi(s, a) (methods shaping, direct+shaping)");
    return s;
  }();
  return schema;
}

ActorCriticConfig actor_critic_defaults(const std::string& algo) {
  check_algo(algo);
  ActorCriticConfig config;
  config.algo = algo;
  if (algo == "ddpg") {  // SB3 DDPG: TD3 without its three tricks
    config.policy_delay = 1;
    config.target_policy_noise = 0;
    config.target_noise_clip = 0;
  }
  return config;
}

ActorCriticConfig actor_critic_preset(const std::string& algo, const std::string& name) {
  ActorCriticConfig config = actor_critic_defaults(algo);
  const std::filesystem::path path = data_path("presets") / algo / (name + ".toml");
  if (!std::filesystem::exists(path)) {
    std::string known;
    for (const auto& e : std::filesystem::directory_iterator(path.parent_path()))
      if (e.path().extension() == ".toml") known += (known.empty() ? "" : ", ") + e.path().stem().string();
    throw std::invalid_argument("unknown " + algo + " preset '" + name + "'; known presets: " + known);
  }
  ActorCriticConfig::schema().apply(config, read_settings_file(path.string()));
  return config;
}

TargetLearner target_learner(const ActorCriticConfig& c) {
  return {.algo = algo_by_name(c.algo), .net_arch = c.net_arch_actor, .net_arch_critic = c.net_arch_critic,
          .num_critics = c.num_critics(), .shaping_scale = c.shaping_scale};
}

template <class Scalar>
void add_target_policy_noise(Eigen::Ref<ActorCriticMatrix<Scalar>> y, double std, double clip, RandomStream& rng) {
  if (std == 0 || clip == 0) return;
  const auto c = static_cast<Scalar>(clip);
  for (Eigen::Index j = 0; j < y.cols(); ++j)
    for (Eigen::Index k = 0; k < y.rows(); ++k) {
      const Scalar noise = std::clamp(static_cast<Scalar>(std * rng.next_normal()), -c, c);
      y(k, j) = std::clamp(y(k, j) + noise, Scalar(-1), Scalar(1));
    }
}

template <class Scalar>
void stack_critic_input(Eigen::Ref<ActorCriticMatrix<Scalar>> x,
                        const Eigen::Ref<const ActorCriticMatrix<Scalar>>& obs,
                        const Eigen::Ref<const ActorCriticMatrix<Scalar>>& actions) {
  if (x.rows() != obs.rows() + actions.rows() || x.cols() != obs.cols() || actions.cols() != obs.cols())
    throw std::invalid_argument("stack_critic_input: x is " + std::to_string(x.rows()) + " x " +
                                std::to_string(x.cols()) + ", obs " + std::to_string(obs.rows()) + " x " +
                                std::to_string(obs.cols()) + ", actions " + std::to_string(actions.rows()) + " x " +
                                std::to_string(actions.cols()) + "; expected (obs + actions rows) x B each");
  const Eigen::Index b = obs.cols(), d = obs.rows(), a = actions.rows(), ld = x.outerStride();
  copy_block<Scalar>(x.data(), ld, obs.data(), obs.outerStride(), d, b);
  copy_block<Scalar>(x.data() + d, ld, actions.data(), actions.outerStride(), a, b);
}

template <class Scalar>
ActorCriticAgent<Scalar>::ActorCriticAgent(const ActorCriticConfig& config, std::size_t obs_dim,
                                           const Task& task, std::uint64_t seed)
    : config_(config), map_(checked_map(config, task)), obs_dim_(static_cast<Eigen::Index>(obs_dim)),
      action_dim_(static_cast<Eigen::Index>(kActionDim)),
      actor_(layer_sizes(obs_dim, config.net_arch_actor, kActionDim)), target_actor_(actor_.sizes()),
      actor_adam_(actor_.parameter_count(), AdamOptions{.lr = config.learning_rate}) {
  RandomStream actor_init(stream_key(seed, 0, kActorCriticInitDomain));
  actor_.reset_parameters(actor_init);
  hard_update(target_actor_, actor_);
  for (std::size_t i = 0; i < config_.num_critics(); ++i) {
    RandomStream init(stream_key(seed, 1 + i, kActorCriticInitDomain));
    critics_.emplace_back(layer_sizes(obs_dim + kActionDim, config.net_arch_critic, 1), init);
    target_critics_.push_back(critics_.back());
    critic_adams_.emplace_back(critics_.back().parameter_count(), AdamOptions{.lr = config.learning_rate});
  }
}

template <class Scalar>
void ActorCriticAgent<Scalar>::act(const float* obs, std::size_t n, float* unit_actions) {
  const auto cols = static_cast<Eigen::Index>(n);
  act_obs_ = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(obs, obs_dim_, cols)
                 .template cast<Scalar>();
  act_y_.resize(action_dim_, cols);
  infer_tanh<Scalar>(actor_, act_obs_, act_y_, scratch_);
  for (Eigen::Index k = 0; k < action_dim_; ++k)
    for (Eigen::Index i = 0; i < cols; ++i) unit_actions[k * cols + i] = static_cast<float>(act_y_(k, i));
}

template <class Scalar>
void ActorCriticAgent<Scalar>::td_target(const ConstMatrixRef& next_obs, const ConstMatrixRef& rewards,
                                         const ConstMatrixRef& terminated, RandomStream& rng, Matrix& target) {
  const Eigen::Index b = next_obs.cols();
  next_y_.resize(action_dim_, b);
  infer_tanh<Scalar>(target_actor_, next_obs, next_y_, scratch_);
  add_target_policy_noise<Scalar>(next_y_, config_.target_policy_noise, config_.target_noise_clip, rng);
  critic_in_.resize(obs_dim_ + action_dim_, b);
  stack_critic_input<Scalar>(critic_in_, next_obs, next_y_);
  min_next_q_.resize(1, b);
  next_q_.resize(1, b);
  for (std::size_t i = 0; i < target_critics_.size(); ++i) {
    target_critics_[i].infer(critic_in_, i == 0 ? min_next_q_ : next_q_, scratch_);
    if (i > 0) min_next_q_ = min_next_q_.cwiseMin(next_q_);
  }
  const auto gamma = static_cast<Scalar>(config_.gamma);
  target = rewards.array() + ((Scalar(1) - terminated.array()) * gamma) * min_next_q_.array();
}

template <class Scalar>
double ActorCriticAgent<Scalar>::critic_loss_gradient(const ConstMatrixRef& obs, const ConstMatrixRef& actions,
                                                      const ConstMatrixRef& target) {
  const Eigen::Index b = obs.cols();
  critic_in_.resize(obs_dim_ + action_dim_, b);
  stack_critic_input<Scalar>(critic_in_, obs, actions);
  d_q_.resize(1, b);
  double loss = 0;
  for (auto& critic : critics_) {
    const ConstMatrixRef q = critic.forward(critic_in_);
    loss += mse_loss(q, target, d_q_);
    critic.backward(d_q_);
  }
  return loss;
}

template <class Scalar>
double ActorCriticAgent<Scalar>::actor_loss_gradient(const ConstMatrixRef& obs) {
  const Eigen::Index b = obs.cols();
  y_ = actor_.forward(obs);
  tanh_in_place<Scalar>(y_);
  critic_in_.resize(obs_dim_ + action_dim_, b);
  stack_critic_input<Scalar>(critic_in_, obs, y_);
  Mlp<Scalar>& critic = critics_.front();
  const auto q = critic.forward(critic_in_);
  double sum = 0;
  for (Eigen::Index j = 0; j < b; ++j) sum += static_cast<double>(q(0, j));
  // d(-mean q)/dq = -1/B; back through critic 1 to its action rows and tanh (1 - y^2).
  d_q_.setConstant(1, b, static_cast<Scalar>(-1.0 / static_cast<double>(b)));
  critic.backward(d_q_, BackwardOptions{.param_grads = false, .input_grad = true});
  d_pre_ = critic.input_gradient().bottomRows(action_dim_).array() * (Scalar(1) - y_.array().square());
  actor_.backward(d_pre_);
  return -sum / static_cast<double>(b);
}

template <class Scalar>
ActorCriticStep ActorCriticAgent<Scalar>::train_step(const Minibatch& batch, RandomStream& rng) {
  if (batch.actions.rows() != action_dim_ || batch.actions.cols() != batch.obs.cols())
    throw std::invalid_argument("actor-critic train_step: minibatch actions are " +
                                std::to_string(batch.actions.rows()) + " x " + std::to_string(batch.actions.cols()) +
                                ", expected " + std::to_string(action_dim_) + " x " +
                                std::to_string(batch.obs.cols()) + " (scaled continuous actions)");
  // The float agent reads the minibatch where it lies; the double agent
  // (tests, gradient checks) works on converted copies.
  const auto run = [&](const ConstMatrixRef& obs, const ConstMatrixRef& actions, const ConstMatrixRef& next_obs,
                       const ConstMatrixRef& rewards, const ConstMatrixRef& terminated) {
    td_target(next_obs, rewards, terminated, rng, target_);
    if (potential_) {
      if (batch.phi.size() != batch.obs.cols())
        throw std::logic_error("actor-critic train_step: shaping needs the minibatch's cached potentials phi");
      // Phi(s', a') at the torque of the action td_target bootstrapped on.
      to_torques<Scalar>(map_, next_y_, next_torque_);
      phi_next_float_.resize(batch.obs.cols());
      potential_->evaluate(batch.next_obs, next_torque_.template cast<float>(), phi_next_float_);
      phi_next_ = phi_next_float_.transpose().template cast<Scalar>();
      phi_ = batch.phi.template cast<Scalar>();
      add_shaping_term<Scalar>(target_, terminated, phi_, phi_next_, config_.gamma, shaping_scale_, terminal_);
    }
    ActorCriticStep step{critic_loss_gradient(obs, actions, target_), false, std::nan("")};
    if (!std::isfinite(step.critic_loss))
      throw DivergedError(critics_.size() > 1 ? "critics" : "critic_0",
                          "TD loss is " + std::to_string(step.critic_loss));
    for (std::size_t i = 0; i < critics_.size(); ++i)
      critic_adams_[i].step(critics_[i].parameters(), critics_[i].gradients());
    ++num_updates_;
    if (num_updates_ % config_.policy_delay == 0) {
      step.actor_updated = true;
      step.actor_loss = actor_loss_gradient(obs);
      if (!std::isfinite(step.actor_loss))
        throw DivergedError("actor", "loss is " + std::to_string(step.actor_loss));
      actor_adam_.step(actor_.parameters(), actor_.gradients());
      for (std::size_t i = 0; i < critics_.size(); ++i) polyak_update(target_critics_[i], critics_[i], config_.tau);
      polyak_update(target_actor_, actor_, config_.tau);
    }
    return step;
  };
  if constexpr (std::is_same_v<Scalar, float>) {
    return run(batch.obs, batch.actions, batch.next_obs, batch.rewards, batch.terminated);
  } else {
    obs_ = batch.obs.template cast<Scalar>();
    actions_ = batch.actions.template cast<Scalar>();
    next_obs_ = batch.next_obs.template cast<Scalar>();
    rewards_ = batch.rewards.template cast<Scalar>();
    terminated_ = batch.terminated.template cast<Scalar>();
    return run(obs_, actions_, next_obs_, rewards_, terminated_);
  }
}

template <class Scalar>
void ActorCriticAgent<Scalar>::save_state(StateArchive& archive, const std::string& prefix) const {
  save_network(archive, prefix + "/actor", actor_);
  save_network(archive, prefix + "/target_actor", target_actor_);
  save_optimizer(archive, prefix + "/optimizer/actor", actor_adam_);
  for (std::size_t i = 0; i < critics_.size(); ++i) {
    const std::string name = "critic_" + std::to_string(i);
    save_network(archive, prefix + "/" + name, critics_[i]);
    save_network(archive, prefix + "/target_" + name, target_critics_[i]);
    save_optimizer(archive, prefix + "/optimizer/" + name, critic_adams_[i]);
  }
  archive.put_int(prefix + "/num_updates", num_updates_);
}

template <class Scalar>
void ActorCriticAgent<Scalar>::restore_state(const StateArchive& archive, const std::string& prefix) {
  restore_network(archive, prefix + "/actor", actor_);
  restore_network(archive, prefix + "/target_actor", target_actor_);
  restore_optimizer(archive, prefix + "/optimizer/actor", actor_adam_);
  for (std::size_t i = 0; i < critics_.size(); ++i) {
    const std::string name = "critic_" + std::to_string(i);
    restore_network(archive, prefix + "/" + name, critics_[i]);
    restore_network(archive, prefix + "/target_" + name, target_critics_[i]);
    restore_optimizer(archive, prefix + "/optimizer/" + name, critic_adams_[i]);
  }
  num_updates_ = archive.get_int(prefix + "/num_updates");
}

template <class Scalar>
void ActorCriticAgent<Scalar>::enable_shaping(ShapingPotential* potential, double scale, TerminalPotential terminal) {
  if (!potential || !potential->takes_action())
    throw std::invalid_argument("actor-critic shaping needs an actor-critic source (embeddings z(s, a))");
  potential_ = potential;
  shaping_scale_ = scale;
  terminal_ = terminal;
}

template <class Scalar>
void ActorCriticAgent<Scalar>::load_weights(const Mlp<float>& actor, const std::vector<Mlp<float>>& critics,
                                            const std::vector<AdamState<float>>& optimizers) {
  const auto copy = [](Mlp<Scalar>& to, const Mlp<float>& from, const std::string& name) {
    if (to.sizes() != from.sizes())
      throw std::invalid_argument("initial " + name + " has other layer sizes than the agent's");
    to.parameters() = from.parameters().template cast<Scalar>();
  };
  if (critics.size() != critics_.size())
    throw std::invalid_argument("initial weights have " + std::to_string(critics.size()) + " critics, the agent " +
                                std::to_string(critics_.size()));
  if (!optimizers.empty() && optimizers.size() != 1 + critics_.size())
    throw std::invalid_argument("initial optimiser states: " + std::to_string(optimizers.size()) + " for " +
                                std::to_string(1 + critics_.size()) + " networks");
  copy(actor_, actor, "actor");
  hard_update(target_actor_, actor_);
  for (std::size_t i = 0; i < critics_.size(); ++i) {
    copy(critics_[i], critics[i], "critic_" + std::to_string(i));
    hard_update(target_critics_[i], critics_[i]);
  }
  if (optimizers.empty()) return;
  const auto state = [](const AdamState<float>& s) {
    return AdamState<Scalar>{s.first_moment.template cast<Scalar>(), s.second_moment.template cast<Scalar>(),
                             s.step_count};
  };
  actor_adam_.set_state(state(optimizers[0]));
  for (std::size_t i = 0; i < critics_.size(); ++i) critic_adams_[i].set_state(state(optimizers[i + 1]));
}

template void add_target_policy_noise<float>(Eigen::Ref<ActorCriticMatrix<float>>, double, double, RandomStream&);
template void add_target_policy_noise<double>(Eigen::Ref<ActorCriticMatrix<double>>, double, double, RandomStream&);
template void stack_critic_input<float>(Eigen::Ref<ActorCriticMatrix<float>>,
                                        const Eigen::Ref<const ActorCriticMatrix<float>>&,
                                        const Eigen::Ref<const ActorCriticMatrix<float>>&);
template void stack_critic_input<double>(Eigen::Ref<ActorCriticMatrix<double>>,
                                         const Eigen::Ref<const ActorCriticMatrix<double>>&,
                                         const Eigen::Ref<const ActorCriticMatrix<double>>&);
template class ActorCriticAgent<float>;
template class ActorCriticAgent<double>;

std::vector<double> evaluate_actor(const Mlp<float>& actor, const Task& task, std::int64_t episodes,
                                   std::uint64_t seed) {
  if (episodes <= 0)
    throw std::invalid_argument("evaluate_actor: episodes must be positive, got " + std::to_string(episodes));
  const auto n = static_cast<std::size_t>(episodes);
  auto env = make_env("evaluate_actor", task, n, seed);
  if (static_cast<std::size_t>(actor.input_size()) != env.obs_dim() ||
      static_cast<std::size_t>(actor.output_size()) != kActionDim)
    throw std::invalid_argument("evaluate_actor: actor " + std::to_string(actor.input_size()) + " -> " +
                                std::to_string(actor.output_size()) + " does not fit task '" + task.name + "' (" +
                                std::to_string(env.obs_dim()) + " observations, " + std::to_string(kActionDim) +
                                " action)");
  const UnitActionMap map(task);
  const auto cols = static_cast<Eigen::Index>(n);
  std::vector<double> returns(n, 0.0);
  std::vector<bool> finished(n, false);
  std::size_t remaining = n;
  std::vector<float> torques(kActionDim * n);  // [action_dim][n]
  MlpScratch<float> scratch;
  Eigen::MatrixXf obs, y(static_cast<Eigen::Index>(kActionDim), cols);  // [obs_dim x n], [action_dim x n]
  while (remaining > 0) {
    obs = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
        env.out().obs.data(), actor.input_size(), cols);
    infer_tanh<float>(actor, obs, y, scratch);
    for (Eigen::Index k = 0; k < y.rows(); ++k)
      for (Eigen::Index i = 0; i < cols; ++i) torques[k * cols + i] = static_cast<float>(map.torque(y(k, i)));
    env.step(torques.data());
    for (std::size_t i = 0; i < n; ++i)
      if (!finished[i] && (env.out().terminated[i] || env.out().truncated[i])) {
        returns[i] = env.out().final_return[i];
        finished[i] = true;
        --remaining;
      }
  }
  return returns;
}

ActorCriticRun train_actor_critic(const ActorCriticConfig& c, const Task& task, std::uint64_t seed,
                                  const ProgressFn& progress, Transfer* transfer, TrainControl* control) {
  check_config(c);
  ActorCriticRun run;
  TrainingLog log(run.curves, progress, c.total_timesteps, c.eval_freq);
  auto env = make_env(c.algo, task, static_cast<std::size_t>(c.n_envs), seed);
  run.agent = std::make_unique<ActorCriticAgent<float>>(c, env.obs_dim(), task, seed);
  if (transfer && transfer->initial_actor)
    run.agent->load_weights(*transfer->initial_actor, transfer->initial_critics, transfer->initial_optimizers);
  ShapingPotential* const potential = transfer && transfer->potential ? &*transfer->potential : nullptr;
  if (potential) run.agent->enable_shaping(potential, transfer->shaping_scale, transfer->spec.terminal);
  run.buffer = replay_buffer_for(ReplaySpec{.capacity = static_cast<std::size_t>(c.buffer_size),
                                             .obs_dim = env.obs_dim(),
                                             .action_kind = ActionKind::continuous,
                                             .action_dim = kActionDim,
                                             .potentials = potential != nullptr},
                                  control);
  ActorCriticLearner learner(c, *run.agent, env, potential);
  RandomStream rng(stream_key(seed, 0, kActorCriticAgentDomain));
  const OffPolicySchedule schedule{.total_timesteps = c.total_timesteps,
                                   .learning_starts = c.learning_starts,
                                   .train_freq = c.train_freq,
                                   .train_freq_in_episodes = c.train_freq_unit == "episode",
                                   .gradient_steps = c.gradient_steps,
                                   .batch_size = c.batch_size};
  run.stopped = !train_off_policy(schedule, learner, *run.buffer, rng, stream_key(seed, 0, kActorCriticEvalSeedDomain),
                                  log, run.curves, control);
  return run;
}

}  // namespace qshape
