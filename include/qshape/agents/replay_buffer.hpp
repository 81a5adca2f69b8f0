// Experience replay: a structure-of-arrays ring of transitions.
//
// Semantics follow Stable-Baselines3's ReplayBuffer (optimize_memory_usage
// off): next_obs is stored separately; after a time-limit truncation the
// caller passes the episode's final observation as next_obs (not the reset
// observation); terminated and truncated are stored separately and only
// terminated transitions are terminal for the TD target; sampling draws slots
// uniformly from [0, size) with replacement.
//
// Storage is float32, transition-major: row i of obs is transition slot i, so
// one sampled transition is one contiguous copy into a minibatch column.
// Its file format lives in qshape/io/replay_file.hpp.
#pragma once

#include "qshape/core/eigen.hpp"  // first: before anything that pulls in Eigen

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string_view>
#include <vector>

#include "qshape/core/aligned.hpp"
#include "qshape/core/memory.hpp"
#include "qshape/core/rng.hpp"

namespace qshape {

namespace h5 {
class Group;
}

enum class ActionKind : std::uint8_t { discrete, continuous };

// "discrete" or "continuous".
std::string_view action_kind_name(ActionKind kind);

// Shape of a replay buffer, fixed at construction.
struct ReplaySpec {
  std::size_t capacity = 0;    // C, transitions held
  std::size_t obs_dim = 0;     // floats per observation
  ActionKind action_kind = ActionKind::discrete;
  std::size_t action_dim = 1;  // floats per continuous action; must be 1 for discrete actions
  bool potentials = false;     // keep the cached potential columns phi and phi_next
  bool operator==(const ReplaySpec&) const = default;
};

// One transition, as views of caller-owned data.
struct Transition {
  std::span<const float> obs{};       // [obs_dim]
  std::span<const float> next_obs{};  // [obs_dim]; after a truncation, the episode's final observation
  std::int32_t discrete_action = 0;   // discrete buffers only
  std::span<const float> action{};    // [action_dim]; continuous buffers only, empty otherwise
  float reward = 0.0f;
  bool terminated = false;            // reached a terminal state: no bootstrapping
  bool truncated = false;             // hit the time limit: not terminal
  float phi = 0.0f;                   // potential of (s, a); potentials buffers only
  float phi_next = 0.0f;              // cached potential of s'; potentials buffers only
};

// n transitions from n environments at once, feature-major like environment batches.
struct TransitionBatch {
  std::size_t n = 0;
  std::span<const float> obs{};                      // [obs_dim x n]: obs[k * n + i] = feature k of env i
  std::span<const float> next_obs{};                 // [obs_dim x n]
  std::span<const std::int32_t> discrete_actions{};  // [n]; discrete buffers only, empty otherwise
  std::span<const float> actions{};                  // [action_dim x n] feature-major; continuous buffers only
  std::span<const float> rewards{};                  // [n]
  std::span<const std::uint8_t> terminated{};        // [n], nonzero = terminal
  std::span<const std::uint8_t> truncated{};         // [n], nonzero = time limit
  std::span<const float> phi{};                      // [n]; potentials buffers only, empty otherwise
  std::span<const float> phi_next{};                 // [n]; potentials buffers only, empty otherwise
};

// A sampled minibatch, one column per sample, ready for the networks.
// Members a buffer does not keep (continuous actions of a discrete buffer,
// potentials of a buffer without them) are left with zero columns.
struct Minibatch {
  Eigen::MatrixXf obs;                                              // [obs_dim x B]
  Eigen::MatrixXf next_obs;                                         // [obs_dim x B]
  Eigen::Matrix<std::int32_t, 1, Eigen::Dynamic> discrete_actions;  // [1 x B]
  Eigen::MatrixXf actions;                                          // [action_dim x B]
  Eigen::RowVectorXf rewards;                                       // [1 x B]
  Eigen::RowVectorXf terminated;                                    // [1 x B], 1 = terminal, truncations 0
  Eigen::RowVectorXf phi;                                           // [1 x B]
  Eigen::RowVectorXf phi_next;                                      // [1 x B]
  std::vector<std::size_t> indices;                                 // [B], ring slots sampled
};

class ReplayBuffer {
 public:
  // Validates `spec`, checks it fits in available memory, and allocates zeroed columns.
  explicit ReplayBuffer(const ReplaySpec& spec);

  // Bytes of storage a buffer of `spec` allocates; throws if it overflows 64 bits.
  static std::uint64_t bytes_needed(const ReplaySpec& spec);
  // Throws a runtime_error naming capacity, bytes needed and bytes available if
  // `spec` needs more than `available_bytes` (no check when unknown).
  static void check_fits(const ReplaySpec& spec, std::optional<std::uint64_t> available_bytes);

  // Stores one transition at the ring position, overwriting the oldest when full.
  void add(const Transition& transition);
  // Stores batch.n transitions, env 0 first, as n calls of add() would.
  void add_batch(const TransitionBatch& batch);

  // Sets the cached potentials of `slot` (a slot below size()) after the
  // transition was added: a learner may compute them for a whole collection
  // phase at once, before it samples. Throws std::logic_error for a buffer
  // without potentials and std::out_of_range for a slot not yet filled.
  void set_potentials(std::size_t slot, float phi, float phi_next);

  // Fills `out` with batch_size slots drawn uniformly from [0, size()) with
  // replacement, one draw of `rng` per sample in order; reuses out's storage.
  void sample(std::size_t batch_size, RandomStream& rng, Minibatch& out) const;

  const ReplaySpec& spec() const { return spec_; }
  std::size_t capacity() const { return spec_.capacity; }
  // Transitions held, at most capacity().
  std::size_t size() const { return size_; }
  // Slot the next transition goes to; when full, also the oldest transition.
  std::size_t position() const { return position_; }
  bool full() const { return size_ == spec_.capacity; }

  // The columns, whole capacity (slots at or past size() are zero).
  std::span<const float> obs() const { return obs_; }                                  // [C x obs_dim]
  std::span<const float> next_obs() const { return next_obs_; }                        // [C x obs_dim]
  std::span<const std::int32_t> discrete_actions() const { return discrete_actions_; } // [C] or empty
  std::span<const float> actions() const { return actions_; }                          // [C x action_dim] or empty
  std::span<const float> rewards() const { return rewards_; }                          // [C]
  std::span<const std::uint8_t> terminated() const { return terminated_; }             // [C]
  std::span<const std::uint8_t> truncated() const { return truncated_; }               // [C]
  std::span<const float> phi() const { return phi_; }                                  // [C] or empty
  std::span<const float> phi_next() const { return phi_next_; }                        // [C] or empty

 private:
  friend ReplayBuffer read_replay_buffer(const h5::Group& group);  // fills the columns it read

  ReplaySpec spec_;
  std::size_t position_ = 0;
  std::size_t size_ = 0;
  Column<float> obs_;                     // [C x obs_dim], row i = slot i
  Column<float> next_obs_;                // [C x obs_dim]
  Column<std::int32_t> discrete_actions_; // [C], discrete buffers
  Column<float> actions_;                 // [C x action_dim], continuous buffers
  Column<float> rewards_;                 // [C]
  Column<std::uint8_t> terminated_;       // [C], 0/1
  Column<std::uint8_t> truncated_;        // [C], 0/1
  Column<float> phi_;                     // [C], potentials buffers
  Column<float> phi_next_;                // [C], potentials buffers
};

}  // namespace qshape
