// Sampling the set Z from a trained source agent.
//
// sample_z rolls out the source policy on the SOURCE task for n episodes as
// one batch of n environments (env i runs exactly one episode, episode id i;
// whatever the auto-reset starts afterwards is ignored) and records per
// visited pair (s, a) the embedding (DQN: z(s) of the Q-network; actor-critic:
// z(s, a) of critic_0 with the scaled action taken) and Q_source(s, a),
// plus the trajectories themselves (kept by qshape/io/z_file.hpp).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "qshape/transfer/source_model.hpp"

namespace qshape {

// How the source agent acts while Z is sampled.
struct SourcePolicy {
  enum class Kind { Greedy, Epsilon, Gaussian };
  Kind kind = Kind::Greedy;
  // Epsilon: probability of a uniformly random action (DQN sources);
  // Gaussian: std of the noise added to the actor's scaled output y
  // (actor-critic sources), before clipping y to [-1, 1].
  double parameter = 0;

  // Parses "greedy", "epsilon:<eps>" (eps in [0, 1], DQN sources only) or
  // "gaussian:<std>" (std >= 0, actor-critic sources only); throws
  // std::invalid_argument naming the text, the algo and what is accepted.
  static SourcePolicy parse(const std::string& text, Algo algo);
  // The canonical text ("greedy", "epsilon:0.05", ...), as stored in the Z file.
  std::string text() const;
};

// One source episode in the Minari layout (T steps).
struct ZEpisode {
  std::int64_t id = 0;                // episode index = environment index in the batch
  std::vector<float> observations;    // (T + 1) x obs_dim, row-major, the final observation last
  std::vector<std::int64_t> actions;  // T action indices (discrete sources; empty otherwise)
  std::vector<float> torques;         // T torques applied (always filled: table[index] for discrete)
  std::vector<double> rewards;        // T raw rewards
  std::vector<std::uint8_t> terminations;  // T, 0/1
  std::vector<std::uint8_t> truncations;   // T, 0/1
  double episode_return = 0;          // sum of rewards, as the environment accumulated it

  std::int64_t steps() const { return static_cast<std::int64_t>(rewards.size()); }
};

// Everything a Z file holds besides the ZSet itself.
struct ZRollout {
  std::string source_model;     // path of the source run file
  Algo algo = Algo::Dqn;
  std::string policy;           // SourcePolicy::text()
  std::uint64_t seed = 0;       // seed of the environment batch (and of the policy noise)
  std::int64_t embedding_layer = 0;  // index of the Linear layer whose ReLU output is z (as save_mlp writes it)
  std::int64_t obs_dim = 0;
  bool discrete = true;         // discrete source actions (indices) or continuous (torques)
  std::vector<double> action_torques;  // torque table of a discrete source task (empty otherwise)
  std::vector<ZEpisode> episodes;      // in id order
  std::vector<std::int64_t> pair_episode;  // |Z|: episode id of pair i
  std::vector<std::int64_t> pair_step;     // |Z|: step (0-based) of pair i within its episode

  // Steps over all episodes (= |Z|).
  std::int64_t total_steps() const;
  // Mean of the episodes' returns.
  double mean_return() const;
};

// Rolls out `policy` ("greedy", "epsilon:<eps>", "gaussian:<std>") of the
// source on its own task for `episodes` episodes as one batch seeded with
// `seed`, and returns Z: pairs in episode-major order (episode 0's steps,
// then episode 1's, ...), z and q from one batched forward pass of the
// embedding network over all pairs after the rollout. The policy's random
// draws come from one counter-based stream per environment (rng.hpp), so the
// result is a pure function of (source, episodes, seed, policy). Fills
// `rollout` if given. Throws std::invalid_argument for episodes outside
// [1, kMaxZEpisodes] or a policy that does not fit the source.
ZSet sample_z(const SourceModel& source, std::int64_t episodes, std::uint64_t seed, const std::string& policy,
              ZRollout* rollout = nullptr);

// The most source episodes of one Z: at 500 steps and 256 features each,
// 10000 episodes are already 5 GB of embeddings.
inline constexpr std::int64_t kMaxZEpisodes = 10000;

}  // namespace qshape
