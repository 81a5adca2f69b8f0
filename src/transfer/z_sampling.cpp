#include "qshape/transfer/z_sampling.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <stdexcept>
#include <system_error>

#include "qshape/core/algo.hpp"
#include "qshape/core/rng.hpp"
#include "qshape/envs/env_batch.hpp"

namespace qshape {

namespace {

// Parses all of `text` as a finite double; false otherwise.
bool parse_double(const std::string& text, double& value) {
  if (text.empty()) return false;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  return error == std::errc() && end == text.data() + text.size() && std::isfinite(value);
}

// Shortest text that reads back as `value`.
std::string double_text(double value) {
  char buffer[64];
  const auto [end, error] = std::to_chars(buffer, buffer + sizeof buffer, value);
  return error == std::errc() ? std::string(buffer, end) : std::to_string(value);
}

// Observation column i of a feature-major batch (obs[k * n + i]) appended to `out`.
template <class Real>
void append_column(std::vector<float>& out, const Column<Real>& obs, std::size_t obs_dim, std::size_t n,
                   std::size_t i) {
  for (std::size_t k = 0; k < obs_dim; ++k) out.push_back(static_cast<float>(obs[k * n + i]));
}

// A feature-major batch column block as an (obs_dim x n) matrix.
Eigen::MatrixXf batch_matrix(const Column<float>& obs, std::size_t obs_dim, std::size_t n) {
  return Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      obs.data(), static_cast<Eigen::Index>(obs_dim), static_cast<Eigen::Index>(n));
}

// Steps `env` until each of its n environments finished its first episode,
// choosing actions with choose(obs matrix, actions, torques) and recording
// each environment's first episode into episodes[i]; later episodes of an
// environment (after the auto-reset) are ignored.
template <class Action, class Choose>
void roll_out(EnvBatch& env, std::vector<ZEpisode>& episodes, Choose&& choose) {
  const std::size_t n = env.size();
  const std::size_t obs_dim = env.obs_dim();
  std::vector<bool> finished(n, false);
  std::size_t remaining = n;
  std::vector<Action> actions(n);
  std::vector<float> torques(n);
  for (std::size_t i = 0; i < n; ++i) {
    episodes[i].id = static_cast<std::int64_t>(i);
    append_column(episodes[i].observations, env.out().obs, obs_dim, n, i);
  }
  while (remaining > 0) {
    choose(batch_matrix(env.out().obs, obs_dim, n), actions, torques);
    env.step(actions.data());
    for (std::size_t i = 0; i < n; ++i) {
      if (finished[i]) continue;
      ZEpisode& e = episodes[i];
      if constexpr (std::is_integral_v<Action>) e.actions.push_back(actions[i]);
      e.torques.push_back(torques[i]);
      e.rewards.push_back(static_cast<double>(env.out().reward[i]));
      e.terminations.push_back(env.out().terminated[i]);
      e.truncations.push_back(env.out().truncated[i]);
      const bool done = env.out().terminated[i] || env.out().truncated[i];
      append_column(e.observations, done ? env.out().final_obs : env.out().obs, obs_dim, n, i);
      if (done) {
        e.episode_return = static_cast<double>(env.out().final_return[i]);
        finished[i] = true;
        --remaining;
      }
    }
  }
}

}  // namespace


// ---- SourcePolicy ------------------------------------------------------------------

SourcePolicy SourcePolicy::parse(const std::string& text, Algo algo) {
  const bool discrete = algo_traits(algo).discrete;
  const std::string accepted = discrete ? "greedy or epsilon:<eps in [0, 1]>" : "greedy or gaussian:<std >= 0>";
  const auto fail = [&](const std::string& why) -> SourcePolicy {
    throw std::invalid_argument("policy '" + text + "' " + why + " (" + algo_name(algo) + " sources accept " +
                                accepted + ")");
  };
  if (text == "greedy") return {Kind::Greedy, 0};
  const auto colon = text.find(':');
  const std::string name = text.substr(0, colon);
  double value = 0;
  if (name != "epsilon" && name != "gaussian") return fail("is unknown");
  if (colon == std::string::npos || !parse_double(text.substr(colon + 1), value))
    return fail("needs a number after '" + name + ":'");
  if (name == "epsilon") {
    if (!discrete) return fail("needs a discrete (dqn) source");
    if (value < 0 || value > 1) return fail("has epsilon outside [0, 1]");
    return {Kind::Epsilon, value};
  }
  if (discrete) return fail("needs an actor-critic (td3, ddpg) source");
  if (value < 0) return fail("has a negative std");
  return {Kind::Gaussian, value};
}

std::string SourcePolicy::text() const {
  switch (kind) {
    case Kind::Greedy: return "greedy";
    case Kind::Epsilon: return "epsilon:" + double_text(parameter);
    case Kind::Gaussian: return "gaussian:" + double_text(parameter);
  }
  return "greedy";
}

// ---- ZRollout -----------------------------------------------------------------------

std::int64_t ZRollout::total_steps() const {
  std::int64_t steps = 0;
  for (const ZEpisode& e : episodes) steps += e.steps();
  return steps;
}

double ZRollout::mean_return() const {
  if (episodes.empty()) return std::nan("");
  double sum = 0;
  for (const ZEpisode& e : episodes) sum += e.episode_return;
  return sum / static_cast<double>(episodes.size());
}

// ---- sample_z -------------------------------------------------------------------------

ZSet sample_z(const SourceModel& source, std::int64_t episodes, std::uint64_t seed, const std::string& policy_text,
              ZRollout* rollout_out) {
  if (episodes <= 0 || episodes > kMaxZEpisodes)
    throw std::invalid_argument("sample_z: episodes must be in [1, " + std::to_string(kMaxZEpisodes) + "], got " +
                                std::to_string(episodes));
  const SourcePolicy policy = SourcePolicy::parse(policy_text, source.info.algo);
  const auto n = static_cast<std::size_t>(episodes);
  const Task& task = source.task;
  ZRollout r;
  r.source_model = source.path;
  r.algo = source.info.algo;
  r.policy = policy.text();
  r.seed = seed;
  r.embedding_layer = source.embedding_net.num_layers() - 2;
  r.obs_dim = source.obs_dim();
  r.discrete = !source.takes_action();
  r.episodes.resize(n);
  std::vector<RandomStream> rngs;
  for (std::size_t i = 0; i < n; ++i) rngs.emplace_back(stream_key(seed, i, kSampleZDomain));
  MlpScratch<float> scratch;

  if (!source.takes_action()) {
    // DQN: argmax Q (lowest index on ties), or epsilon-greedy.
    if (!task.action_space.is_discrete())
      throw std::invalid_argument("sample_z: dqn source " + source.path + " on task '" + task.name +
                                  "' needs a discrete task");
    const auto num_actions = static_cast<Eigen::Index>(task.action_space.num_actions());
    if (source.embedding_net.output_size() != num_actions)
      throw std::invalid_argument("sample_z: " + source.path + ": the Q-network has " +
                                  std::to_string(source.embedding_net.output_size()) + " outputs, task '" + task.name +
                                  "' has " + std::to_string(num_actions) + " actions");
    r.action_torques = task.action_space.torques();
    EnvBatch env(task, n, seed);
    Eigen::MatrixXf values(num_actions, static_cast<Eigen::Index>(n));
    roll_out<std::int32_t>(
        env, r.episodes, [&](const Eigen::MatrixXf& obs, std::vector<std::int32_t>& actions, std::vector<float>& torques) {
          source.embedding_net.infer(obs, values, scratch);
          for (std::size_t i = 0; i < n; ++i) {
            Eigen::Index best;
            values.col(static_cast<Eigen::Index>(i)).maxCoeff(&best);
            if (policy.kind == SourcePolicy::Kind::Epsilon && rngs[i].next_unit() < policy.parameter)
              best = static_cast<Eigen::Index>(rngs[i].next_below(static_cast<std::uint64_t>(num_actions)));
            actions[i] = static_cast<std::int32_t>(best);
            torques[i] = static_cast<float>(r.action_torques[static_cast<std::size_t>(best)]);
          }
        });
  } else {
    // Actor-critic: y = tanh(actor(s)) (+ Gaussian noise, clipped to [-1, 1]), torque = map(y).
    if (task.action_space.is_discrete())
      throw std::invalid_argument("sample_z: " + algo_name(r.algo) + " source " + source.path + " on task '" +
                                  task.name + "' needs a continuous task");
    const Mlp<float>& actor = *source.actor;
    if (actor.input_size() != r.obs_dim || actor.output_size() != 1)
      throw std::invalid_argument("sample_z: " + source.path + ": the actor " + std::to_string(actor.input_size()) +
                                  " -> " + std::to_string(actor.output_size()) + " does not fit task '" + task.name +
                                  "'");
    const UnitActionMap map(task);
    EnvBatch env(task, n, seed);
    Eigen::MatrixXf y(1, static_cast<Eigen::Index>(n));
    roll_out<float>(
        env, r.episodes, [&](const Eigen::MatrixXf& obs, std::vector<float>& actions, std::vector<float>& torques) {
          infer_tanh<float>(actor, obs, y, scratch);
          for (std::size_t i = 0; i < n; ++i) {
            double yi = y(0, static_cast<Eigen::Index>(i));
            if (policy.kind == SourcePolicy::Kind::Gaussian)
              yi = std::clamp(yi + policy.parameter * rngs[i].next_normal(), -1.0, 1.0);
            torques[i] = actions[i] = static_cast<float>(map.torque(yi));
          }
        });
  }

  // Every pair, episode-major, through one batched forward of the embedding network.
  const auto size = static_cast<Eigen::Index>(r.total_steps());
  Eigen::MatrixXf obs(r.obs_dim, size), units(source.takes_action() ? 1 : 0, size);
  r.pair_episode.reserve(static_cast<std::size_t>(size));
  r.pair_step.reserve(static_cast<std::size_t>(size));
  Eigen::Index col = 0;
  for (const ZEpisode& e : r.episodes)
    for (std::int64_t t = 0; t < e.steps(); ++t, ++col) {
      obs.col(col) = Eigen::Map<const Eigen::VectorXf>(e.observations.data() + t * r.obs_dim, r.obs_dim);
      if (source.takes_action()) units(0, col) = source.unit_action(e.torques[static_cast<std::size_t>(t)]);
      r.pair_episode.push_back(e.id);
      r.pair_step.push_back(t);
    }
  ZSet z{.embeddings = {}, .values = Eigen::VectorXf(size), .states = obs, .actions = units,
         .model_hash = source.model_hash, .network_name = source.network_name, .source_task = task.name};
  Eigen::MatrixXf out;
  source.embed(obs, units, z.embeddings, out, scratch);
  col = 0;
  for (const ZEpisode& e : r.episodes)
    for (std::int64_t t = 0; t < e.steps(); ++t, ++col)
      z.values(col) = source.takes_action() ? out(0, col) : out(e.actions[static_cast<std::size_t>(t)], col);
  if (rollout_out != nullptr) *rollout_out = std::move(r);
  return z;
}

// ---- Z file ----------------------------------------------------------------------------

}  // namespace qshape
