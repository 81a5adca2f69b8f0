#include "qshape/agents/dqn.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <memory>
#include <stdexcept>

#include "qshape/core/data_dir.hpp"
#include "qshape/agents/off_policy.hpp"
#include "qshape/envs/env_batch.hpp"
#include "qshape/nn/loss.hpp"

namespace qshape {

namespace {

constexpr std::int64_t kMaxInt = std::numeric_limits<std::int64_t>::max();
constexpr double kInf = std::numeric_limits<double>::infinity();

std::vector<Eigen::Index> layer_sizes(std::size_t obs_dim, const std::vector<std::int64_t>& arch, std::size_t out) {
  std::vector<Eigen::Index> sizes{static_cast<Eigen::Index>(obs_dim)};
  for (auto h : arch) sizes.push_back(h);
  sizes.push_back(static_cast<Eigen::Index>(out));
  return sizes;
}

EnvBatch make_env(const Task& task, std::size_t n, std::uint64_t seed) {
  if (!task.action_space.is_discrete())
    throw std::invalid_argument("dqn needs a discrete task, got '" + task.name + "' with action space " +
                                task.action_space.describe());
  return EnvBatch(task, n, seed);
}

// Shaping in DQN: Phi(s) and Phi(s') of the transitions of one collection
// phase are computed in one batched source forward at the end of the phase,
// before any sampling, and written into their buffer slots (one call per
// phase instead of per step: at batch 1 the source forward is mostly call
// overhead). Phi(s) of a step is Phi(s') of the env's previous step, or Phi
// of its reset observation after an episode ended. Phi(s') is the potential
// of the kept final observation at the end of an episode.
class PhasePotentials {
 public:
  // Room for phases of up to `max_steps` steps (more grows the staging area).
  PhasePotentials(ShapingPotential& potential, std::size_t obs_dim, std::size_t n, std::size_t max_steps,
                  const std::vector<float>& first_obs)
      : potential_(potential), obs_dim_(obs_dim), n_(n), carry_(n),
        next_(static_cast<Eigen::Index>(obs_dim), static_cast<Eigen::Index>(max_steps * n)),
        reset_obs_(static_cast<Eigen::Index>(obs_dim), static_cast<Eigen::Index>(max_steps * n)) {
    potential_.evaluate_feature_major(first_obs.data(), nullptr, n, carry_.data());
  }

  // Steps staged so far.
  std::size_t steps() const { return slots_.size(); }
  // Between phases (nothing staged), Phi(s) of each env's current observation is all the state.
  std::span<float> current() { return carry_; }
  std::span<const float> current() const { return carry_; }

  // Records one step: s' of every env (feature-major, next_obs[k * n + i]),
  // which envs reset and their new observations, and the buffer slot the
  // step's env 0 went to.
  void stage(const std::vector<float>& next_obs, const EnvColumns<float>& out, std::size_t first_slot) {
    const std::size_t step = slots_.size();
    slots_.push_back(first_slot);
    const auto cols = static_cast<Eigen::Index>((step + 1) * n_);
    if (next_.cols() < cols) {  // a longer phase than planned: grow both areas
      next_.conservativeResize(Eigen::NoChange, 2 * cols);
      reset_obs_.conservativeResize(Eigen::NoChange, 2 * cols);
    }
    for (std::size_t i = 0; i < n_; ++i) {
      const auto col = static_cast<Eigen::Index>(step * n_ + i);
      for (std::size_t k = 0; k < obs_dim_; ++k) next_(static_cast<Eigen::Index>(k), col) = next_obs[k * n_ + i];
      if (!(out.terminated[i] || out.truncated[i])) continue;
      const auto r = static_cast<Eigen::Index>(resets_.size());
      resets_.push_back(step * n_ + i);
      for (std::size_t k = 0; k < obs_dim_; ++k) reset_obs_(static_cast<Eigen::Index>(k), r) = out.obs[k * n_ + i];
    }
  }

  // Computes the staged potentials, writes them into `buffer` and starts a new phase.
  void flush(ReplayBuffer& buffer) {
    if (slots_.empty()) return;
    const auto staged = static_cast<Eigen::Index>(slots_.size() * n_);
    const auto resets = static_cast<Eigen::Index>(resets_.size());
    phi_next_.resize(staged);
    potential_.evaluate(next_.leftCols(staged), no_torques_, phi_next_);
    phi_reset_.resize(resets);
    if (resets > 0) potential_.evaluate(reset_obs_.leftCols(resets), no_torques_, phi_reset_);
    std::size_t next_reset = 0;
    for (std::size_t step = 0; step < slots_.size(); ++step)
      for (std::size_t i = 0; i < n_; ++i) {
        const std::size_t col = step * n_ + i;
        const float phi_next = phi_next_(static_cast<Eigen::Index>(col));
        buffer.set_potentials((slots_[step] + i) % buffer.capacity(), carry_[i], phi_next);
        const bool reset = next_reset < resets_.size() && resets_[next_reset] == col;
        carry_[i] = reset ? phi_reset_(static_cast<Eigen::Index>(next_reset++)) : phi_next;
      }
    slots_.clear();
    resets_.clear();
  }

 private:
  ShapingPotential& potential_;
  std::size_t obs_dim_, n_;
  std::vector<float> carry_;         // [n] Phi(s) of each env's current observation
  std::vector<std::size_t> slots_;   // [steps] buffer slot of env 0 of each staged step
  std::vector<std::size_t> resets_;  // columns (step * n + env) whose episode ended, increasing
  Eigen::MatrixXf next_;             // [obs_dim x room]: s' of the staged transitions in the first steps * n columns
  Eigen::MatrixXf reset_obs_;        // [obs_dim x room]: the observations the resets started from
  Eigen::VectorXf phi_next_, phi_reset_;
  const Eigen::MatrixXf no_torques_;  // a DQN source reads no action
};

// DQN's part of the off-policy loop (off_policy.hpp): epsilon-greedy
// actions, transitions with their phase's potentials, SB3's per-step target
// update and exploration schedule.
class DqnLearner {
 public:
  DqnLearner(const DqnConfig& c, DqnAgent& agent, EnvBatch& env, ShapingPotential* potential)
      : c_(c), agent_(agent), env_(env), n_(env.size()), num_actions_(env.task().action_space.num_actions()),
        actions_(n_), greedy_(n_), no_potential_(potential ? n_ : 0, 0.0f),
        target_every_(std::max<std::int64_t>(c.target_update_interval / c.n_envs, 1)),
        exploration_rate_(c.exploration_initial_eps) {
    const std::vector<float> first_obs(env.out().obs.begin(), env.out().obs.end());
    if (potential)
      potentials_ = std::make_unique<PhasePotentials>(*potential, env.obs_dim(), n_,
                                                      static_cast<std::size_t>(c.train_freq), first_obs);
  }

  EnvBatch& env() { return env_; }

  void act(const std::vector<float>& obs, bool random_phase, RandomStream& rng) {
    if (!random_phase) agent_.greedy_actions(obs.data(), n_, greedy_.data());
    for (std::size_t i = 0; i < n_; ++i) {
      const bool explore = random_phase || rng.next_unit() < exploration_rate_;
      actions_[i] = explore ? static_cast<std::int32_t>(rng.next_below(num_actions_)) : greedy_[i];
    }
    env_.step(actions_.data());
  }

  void store(ReplayBuffer& buffer, const std::vector<float>& obs, const std::vector<float>& next_obs) {
    // A phase longer than the buffer would overwrite its own staged slots.
    if (potentials_ && (potentials_->steps() + 1) * n_ > buffer.capacity()) potentials_->flush(buffer);
    const std::size_t first_slot = buffer.position();
    const EnvColumns<float>& out = env_.out();
    buffer.add_batch({.n = n_,
                      .obs = obs,
                      .next_obs = next_obs,
                      .discrete_actions = actions_,
                      .rewards = {out.reward.data(), n_},
                      .terminated = {out.terminated.data(), n_},
                      .truncated = {out.truncated.data(), n_},
                      .phi = no_potential_,
                      .phi_next = no_potential_});
    if (potentials_) potentials_->stage(next_obs, out, first_slot);
  }

  // SB3 _on_step.
  void step_done(std::int64_t num_timesteps) {
    if (++n_calls_ % target_every_ == 0) agent_.update_target();
    exploration_rate_ = dqn_exploration_rate(c_, static_cast<double>(num_timesteps) / c_.total_timesteps);
  }

  void collection_done(ReplayBuffer& buffer) {
    if (potentials_) potentials_->flush(buffer);
  }

  void train_step(const Minibatch& minibatch, RandomStream&) { agent_.train_step(minibatch); }

  std::vector<double> evaluate(std::uint64_t seed) {
    return evaluate_dqn(agent_.q_network(), env_.task(), c_.eval_episodes, seed);
  }

  void save_state(StateArchive& archive) const {
    agent_.save_state(archive, "learner");
    archive.put_int("learner/n_calls", n_calls_);
    archive.put("learner/exploration_rate", std::span<const double>(&exploration_rate_, 1));
    if (potentials_) archive.put("learner/phi_current", std::span<const float>(potentials_->current()));
  }

  void restore_state(const StateArchive& archive) {
    agent_.restore_state(archive, "learner");
    n_calls_ = archive.get_int("learner/n_calls");
    archive.get("learner/exploration_rate", std::span<double>(&exploration_rate_, 1));
    if (potentials_) archive.get("learner/phi_current", std::span<float>(potentials_->current()));
  }

 private:
  const DqnConfig& c_;
  DqnAgent& agent_;
  EnvBatch& env_;
  std::size_t n_, num_actions_;
  std::vector<std::int32_t> actions_, greedy_;
  std::unique_ptr<PhasePotentials> potentials_;  // shaping: each phase's potentials, filled in at its end
  const std::vector<float> no_potential_;      // placeholders until the phase ends
  std::int64_t target_every_;
  std::int64_t n_calls_ = 0;
  double exploration_rate_;
};

}  // namespace

const SettingsSchema<DqnConfig>& DqnConfig::schema() {
  static const SettingsSchema<DqnConfig> schema = [] {
    SettingsSchema<DqnConfig> s("dqn");
    using C = DqnConfig;
    s.add("total_timesteps", &C::total_timesteps, 1, kMaxInt, "environment steps of the run (--steps)");
    s.add("learning_rate", &C::learning_rate, 0.0, 1.0, "Adam learning rate");
    s.add("buffer_size", &C::buffer_size, 1, kMaxInt, "replay buffer capacity (transitions)");
    s.add("learning_starts", &C::learning_starts, 0, kMaxInt, "steps of uniform random actions before learning");
    s.add("batch_size", &C::batch_size, 1, 1 << 20, "minibatch size");
    s.add("tau", &C::tau, 0.0, 1.0, "target update coefficient (1 = hard copy)");
    s.add("gamma", &C::gamma, 0.0, 1.0, "discount factor");
    s.add("train_freq", &C::train_freq, 1, kMaxInt, "vector-env steps between training phases");
    s.add("gradient_steps", &C::gradient_steps, -1, kMaxInt, "gradient steps per phase (-1: as many as env steps collected)");
    s.add("target_update_interval", &C::target_update_interval, 1, kMaxInt, "env steps between target updates");
    s.add("exploration_fraction", &C::exploration_fraction, 0.0, 1.0, "fraction of the run over which epsilon decays");
    s.add("exploration_initial_eps", &C::exploration_initial_eps, 0.0, 1.0, "initial epsilon");
    s.add("exploration_final_eps", &C::exploration_final_eps, 0.0, 1.0, "final epsilon");
    s.add("max_grad_norm", &C::max_grad_norm, 0.0, kInf, "clip the total gradient norm to this");
    s.add("net_arch", &C::net_arch, 1, 1 << 16, "hidden layer widths of the Q-network");
    s.add("n_envs", &C::n_envs, 1, 1 << 20, "environments stepped together");
    s.add("loss", &C::loss, {"huber", "mse"}, "TD loss (SB3 DQN: huber)");
    s.add("eval_freq", &C::eval_freq, 0, kMaxInt, "env steps between greedy evaluations (0: only at the end)");
    s.add("eval_episodes", &C::eval_episodes, 1, 1 << 20, "greedy episodes per evaluation (one batch)");
    s.add("shaping_scale", &C::shaping_scale, 0.0, kInf,
          "factor on the shaping term gamma * Phi(s', a') - Phi(s, a) (methods shaping, direct+shaping)");
    return s;
  }();
  return schema;
}

DqnConfig dqn_preset(const std::string& name) {
  const std::filesystem::path path = data_path("presets") / "dqn" / (name + ".toml");
  if (!std::filesystem::exists(path)) {
    std::string known;
    for (const auto& e : std::filesystem::directory_iterator(path.parent_path()))
      if (e.path().extension() == ".toml") known += (known.empty() ? "" : ", ") + e.path().stem().string();
    throw std::invalid_argument("unknown dqn preset '" + name + "'; known presets: " + known);
  }
  DqnConfig config;
  DqnConfig::schema().apply(config, read_settings_file(path.string()));
  return config;
}

TargetLearner target_learner(const DqnConfig& c) {
  return {.algo = Algo::Dqn, .net_arch = c.net_arch, .net_arch_critic = {}, .num_critics = 0,
          .shaping_scale = c.shaping_scale};
}

double dqn_exploration_rate(const DqnConfig& c, double progress) {
  if (progress > c.exploration_fraction || c.exploration_fraction == 0) return c.exploration_final_eps;
  return c.exploration_initial_eps +
         progress * (c.exploration_final_eps - c.exploration_initial_eps) / c.exploration_fraction;
}

DqnAgent::DqnAgent(const DqnConfig& config, std::size_t obs_dim, std::size_t num_actions, std::uint64_t seed)
    : config_(config), q_(layer_sizes(obs_dim, config.net_arch, num_actions)), target_(q_.sizes()),
      adam_(q_.parameter_count(), AdamOptions{.lr = config.learning_rate}) {
  RandomStream init(stream_key(seed, 0, kDqnInitDomain));
  q_.reset_parameters(init);
  target_.parameters() = q_.parameters();
}

void DqnAgent::greedy_actions(const float* obs, std::size_t n, std::int32_t* actions) {
  const auto rows = q_.input_size();
  const auto cols = static_cast<Eigen::Index>(n);
  q_values_.resize(q_.output_size(), cols);
  if (n == 1) {
    // One env (the usual run): the feature-major observation is already a column.
    q_.infer(Eigen::Map<const Eigen::MatrixXf>(obs, rows, 1), q_values_, scratch_);
  } else {
    obs_ = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(obs, rows, cols);
    q_.infer(obs_, q_values_, scratch_);
  }
  for (Eigen::Index i = 0; i < cols; ++i) {
    Eigen::Index best;
    q_values_.col(i).maxCoeff(&best);
    actions[i] = static_cast<std::int32_t>(best);
  }
}

double DqnAgent::train_step(const Minibatch& batch) {
  const Eigen::Index b = batch.obs.cols();
  next_q_.resize(q_.output_size(), b);
  target_.infer(batch.next_obs, next_q_, scratch_);
  td_target_ = batch.rewards.array() + (1.0f - batch.terminated.array()) * static_cast<float>(config_.gamma) *
                                           next_q_.colwise().maxCoeff().array();
  if (shaping_) {
    if (batch.phi.size() != b || batch.phi_next.size() != b)
      throw std::logic_error("dqn train_step: shaping needs the minibatch's cached potentials phi and phi_next");
    add_shaping_term<float>(td_target_, batch.terminated, batch.phi, batch.phi_next, config_.gamma, shaping_scale_,
                            terminal_);
  }
  const auto q = q_.forward(batch.obs);
  q_taken_.resize(1, b);
  for (Eigen::Index j = 0; j < b; ++j) q_taken_(0, j) = q(batch.discrete_actions(j), j);
  d_taken_.resize(1, b);
  const double loss = config_.loss == "huber" ? huber_loss(q_taken_, td_target_, d_taken_)
                                              : mse_loss(q_taken_, td_target_, d_taken_);
  if (!std::isfinite(loss)) throw DivergedError("q_network", "TD loss is " + std::to_string(loss));
  d_output_.setZero(q_.output_size(), b);
  for (Eigen::Index j = 0; j < b; ++j) d_output_(batch.discrete_actions(j), j) = d_taken_(0, j);
  q_.backward(d_output_);
  clip_grad_norm(q_.gradients(), config_.max_grad_norm);
  adam_.step(q_.parameters(), q_.gradients());
  return loss;
}

void DqnAgent::update_target() {
  const float tau = static_cast<float>(config_.tau);
  if (tau == 1.0f)
    target_.parameters() = q_.parameters();
  else
    target_.parameters() = tau * q_.parameters() + (1.0f - tau) * target_.parameters();
}

void DqnAgent::save_state(StateArchive& archive, const std::string& prefix) const {
  save_network(archive, prefix + "/q_network", q_);
  save_network(archive, prefix + "/target", target_);
  save_optimizer(archive, prefix + "/optimizer", adam_);
}

void DqnAgent::restore_state(const StateArchive& archive, const std::string& prefix) {
  restore_network(archive, prefix + "/q_network", q_);
  restore_network(archive, prefix + "/target", target_);
  restore_optimizer(archive, prefix + "/optimizer", adam_);
}

void DqnAgent::enable_shaping(double scale, TerminalPotential terminal) {
  shaping_ = true;
  terminal_ = terminal;
  shaping_scale_ = scale;
}

void DqnAgent::load_q_network(const Mlp<float>& q, const AdamState<float>* optimizer) {
  if (q.sizes() != q_.sizes())
    throw std::invalid_argument("dqn: initial Q-network has other layer sizes than the agent's (net_arch and actions)");
  if (optimizer) adam_.set_state(*optimizer);
  q_.parameters() = q.parameters();
  target_.parameters() = q.parameters();
}

std::vector<double> evaluate_dqn(const Mlp<float>& q, const Task& task, std::int64_t episodes, std::uint64_t seed) {
  if (episodes <= 0) throw std::invalid_argument("evaluate: episodes must be positive, got " + std::to_string(episodes));
  const auto n = static_cast<std::size_t>(episodes);
  auto env = make_env(task, n, seed);
  if (static_cast<std::size_t>(q.input_size()) != env.obs_dim() ||
      static_cast<std::size_t>(q.output_size()) != task.action_space.num_actions())
    throw std::invalid_argument("evaluate: Q-network " + std::to_string(q.input_size()) + " -> " +
                                std::to_string(q.output_size()) + " does not fit task '" + task.name + "' (" +
                                std::to_string(env.obs_dim()) + " observations, " +
                                std::to_string(task.action_space.num_actions()) + " actions)");
  std::vector<double> returns(n, 0.0);
  std::vector<bool> finished(n, false);
  std::size_t remaining = n;
  std::vector<std::int32_t> actions(n);
  MlpScratch<float> scratch;
  Eigen::MatrixXf obs, values(q.output_size(), static_cast<Eigen::Index>(n));
  while (remaining > 0) {
    obs = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
        env.out().obs.data(), q.input_size(), static_cast<Eigen::Index>(n));
    q.infer(obs, values, scratch);
    for (std::size_t i = 0; i < n; ++i) {
      Eigen::Index best;
      values.col(static_cast<Eigen::Index>(i)).maxCoeff(&best);
      actions[i] = static_cast<std::int32_t>(best);
    }
    env.step(actions.data());
    for (std::size_t i = 0; i < n; ++i)
      if (!finished[i] && (env.out().terminated[i] || env.out().truncated[i])) {
        returns[i] = env.out().final_return[i];
        finished[i] = true;
        --remaining;
      }
  }
  return returns;
}

DqnRun train_dqn(const DqnConfig& c, const Task& task, std::uint64_t seed, const ProgressFn& progress,
                 Transfer* transfer, TrainControl* control) {
  DqnRun run;
  TrainingLog log(run.curves, progress, c.total_timesteps, c.eval_freq);
  auto env = make_env(task, static_cast<std::size_t>(c.n_envs), seed);
  run.agent = std::make_unique<DqnAgent>(c, env.obs_dim(), task.action_space.num_actions(), seed);
  if (transfer && transfer->initial_q)
    run.agent->load_q_network(*transfer->initial_q,
                              transfer->initial_optimizers.empty() ? nullptr : &transfer->initial_optimizers[0]);
  ShapingPotential* const potential = transfer && transfer->potential ? &*transfer->potential : nullptr;
  if (potential) {
    if (potential->takes_action())
      throw std::invalid_argument("dqn shaping needs a DQN source (state embeddings z(s)), got a " +
                                  algo_name(potential->source().info.algo) + " source");
    run.agent->enable_shaping(transfer->shaping_scale, transfer->spec.terminal);
  }
  run.buffer = replay_buffer_for(ReplaySpec{.capacity = static_cast<std::size_t>(c.buffer_size),
                                             .obs_dim = env.obs_dim(),
                                             .potentials = potential != nullptr},
                                  control);
  DqnLearner learner(c, *run.agent, env, potential);
  RandomStream rng(stream_key(seed, 0, kDqnAgentDomain));
  const OffPolicySchedule schedule{.total_timesteps = c.total_timesteps,
                                   .learning_starts = c.learning_starts,
                                   .train_freq = c.train_freq,
                                   .train_freq_in_episodes = false,
                                   .gradient_steps = c.gradient_steps,
                                   .batch_size = c.batch_size};
  run.stopped = !train_off_policy(schedule, learner, *run.buffer, rng, stream_key(seed, 0, kDqnEvalSeedDomain), log,
                                  run.curves, control);
  return run;
}

}  // namespace qshape
