// Sampling the set Z from a trained source agent, and the Z file that keeps
// it (layout: docs/hdf5_layout.md, "Z file").
//
// sample_z rolls out the source policy on the SOURCE task for n episodes as
// one batch of n environments (env i runs exactly one episode, episode id i;
// whatever the auto-reset starts afterwards is ignored) and records per
// visited pair (s, a) the embedding (DQN: z(s) of the Q-network; actor-critic:
// z(s, a) of critic_0 with the scaled action taken) and Q_source(s, a),
// plus the trajectories themselves. The Z file stores the trajectories in the
// Minari dataset layout, so offline-RL tools can read the source data, and
// the Z arrays under /z.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "qshape/io/hdf5_io.hpp"
#include "qshape/transfer/source_model.hpp"

namespace qshape {

inline constexpr std::string_view kZFormat = "qshape-z";
// Version 2: actor-critic embeddings read scaled actions; /z/states and
// /z/actions hold each pair's s and a.
inline constexpr std::int64_t kZFormatVersion = 2;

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
  static SourcePolicy parse(const std::string& text, const std::string& algo);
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
  std::string algo;             // "dqn", "td3" or "ddpg"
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

// Writes a Z file atomically (a temporary renamed on success). Throws if the
// rollout does not describe `z` (|Z| and the pair indices), or on I/O errors.
void write_z_file(const std::string& path, const ZSet& z, const ZRollout& rollout);

// A Z file read back whole.
struct ZFile {
  ZSet z;
  ZRollout rollout;
};

// Reads the Z arrays of a Z file; throws std::runtime_error naming the file
// if it is not a qshape-z file of versions 1 to 2 or is malformed (an
// actor-critic Z of version 1 is refused: its embeddings read torques).
ZSet load_z_file(const std::string& path);
// Reads the Z arrays and the trajectories; throws as load_z_file.
ZFile read_z_file(const std::string& path);

// HDF5 helpers beyond hdf5_io.hpp, for the Z and potential files (written
// with untracked times and missing intermediate groups created, as
// hdf5_io.hpp writes). Candidates for hdf5_io.hpp.
namespace h5x {
// Writes a 1-D bool dataset as h5py and numpy store bool (an int8 enum
// {FALSE = 0, TRUE = 1}); values are 0/1.
void write_bool(const h5::Group& group, const std::string& name, std::span<const std::uint8_t> values);
// Reads a 1-D bool dataset written as write_bool (or by h5py); throws
// naming the dataset on another type.
std::vector<std::uint8_t> read_bool(const h5::Group& group, const std::string& name);
// Writes a float32 dataset of any rank from row-major values.
void write_float_array(const h5::Group& group, const std::string& name, std::span<const float> values,
                       const h5::Shape& shape);
}  // namespace h5x

}  // namespace qshape
