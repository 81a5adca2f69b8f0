#include "qshape/agents/replay_buffer.hpp"

#include <algorithm>
#include <cstdio>
#include <new>
#include <stdexcept>
#include <string>

namespace qshape {

namespace {

// "58.0 GB (58000000000 bytes)", decimal units.
std::string bytes_text(std::uint64_t bytes) {
  const double value = static_cast<double>(bytes);
  char text[64];
  if (value >= 1e9) std::snprintf(text, sizeof text, "%.1f GB", value / 1e9);
  else if (value >= 1e6) std::snprintf(text, sizeof text, "%.1f MB", value / 1e6);
  else if (value >= 1e3) std::snprintf(text, sizeof text, "%.1f kB", value / 1e3);
  else return std::to_string(bytes) + " bytes";
  return std::string(text) + " (" + std::to_string(bytes) + " bytes)";
}

// "capacity 1000 transitions (obs_dim 6, discrete actions)" for messages.
std::string spec_text(const ReplaySpec& spec) {
  std::string text = std::to_string(spec.capacity) + " transitions (obs_dim " + std::to_string(spec.obs_dim) + ", ";
  if (spec.action_kind == ActionKind::discrete) text += "discrete actions";
  else text += "continuous actions of dim " + std::to_string(spec.action_dim);
  return text + (spec.potentials ? ", potentials)" : ")");
}

// Throws std::invalid_argument naming the offending field if `spec` is unusable.
void validate(const ReplaySpec& spec) {
  if (spec.capacity == 0) throw std::invalid_argument("replay buffer capacity must be at least 1, got 0");
  if (spec.obs_dim == 0) throw std::invalid_argument("replay buffer obs_dim must be at least 1, got 0");
  if (spec.action_kind == ActionKind::discrete && spec.action_dim != 1)
    throw std::invalid_argument("a discrete replay buffer stores one action index, so action_dim must be 1, got " +
                                std::to_string(spec.action_dim));
  if (spec.action_kind == ActionKind::continuous && spec.action_dim == 0)
    throw std::invalid_argument("a continuous replay buffer needs action_dim >= 1, got 0");
}

// Throws std::invalid_argument unless input `name` has `expected` values; `why()`
// explains the expectation (built only on failure, add is on the hot path).
template <class Why>
void expect_values(const char* name, std::size_t got, std::size_t expected, Why why) {
  if (got != expected)
    throw std::invalid_argument(std::string("replay buffer add: ") + name + " has " + std::to_string(got) +
                                " values, expected " + std::to_string(expected) + " (" + why() + ")");
}

}  // namespace

std::string_view action_kind_name(ActionKind kind) {
  return kind == ActionKind::discrete ? "discrete" : "continuous";
}

std::uint64_t ReplayBuffer::bytes_needed(const ReplaySpec& spec) {
  // Per transition: obs and next_obs, the action, reward, two flags, two potentials.
  const std::uint64_t action_bytes =
      spec.action_kind == ActionKind::discrete ? sizeof(std::int32_t) : spec.action_dim * sizeof(float);
  std::uint64_t per_transition = 0;
  std::uint64_t total = 0;
  const bool overflow =
      __builtin_mul_overflow(std::uint64_t{2 * sizeof(float)}, std::uint64_t{spec.obs_dim}, &per_transition) ||
      __builtin_add_overflow(per_transition,
                             action_bytes + sizeof(float) + 2 * sizeof(std::uint8_t) +
                                 (spec.potentials ? 2 * sizeof(float) : 0),
                             &per_transition) ||
      __builtin_mul_overflow(per_transition, std::uint64_t{spec.capacity}, &total);
  if (overflow)
    throw std::runtime_error("replay buffer of " + spec_text(spec) + " needs more than 2^64 bytes");
  return total;
}

void ReplayBuffer::check_fits(const ReplaySpec& spec, std::optional<std::uint64_t> available_bytes) {
  const std::uint64_t needed = bytes_needed(spec);
  if (available_bytes && needed > *available_bytes)
    throw std::runtime_error("replay buffer of " + spec_text(spec) + " needs " + bytes_text(needed) + " but " +
                             bytes_text(*available_bytes) + " are available");
}

ReplayBuffer::ReplayBuffer(const ReplaySpec& spec) : spec_(spec) {
  validate(spec);
  check_fits(spec, memory_available_bytes());
  const std::size_t c = spec.capacity;
  try {
    obs_.resize(c * spec.obs_dim);
    next_obs_.resize(c * spec.obs_dim);
    if (spec.action_kind == ActionKind::discrete) discrete_actions_.resize(c);
    else actions_.resize(c * spec.action_dim);
    rewards_.resize(c);
    terminated_.resize(c);
    truncated_.resize(c);
    if (spec.potentials) {
      phi_.resize(c);
      phi_next_.resize(c);
    }
  } catch (const std::bad_alloc&) {
    throw std::runtime_error("replay buffer of " + spec_text(spec) + ": cannot allocate " +
                             bytes_text(bytes_needed(spec)));
  }
}

void ReplayBuffer::add(const Transition& t) {
  const std::uint8_t terminated = t.terminated ? 1 : 0;
  const std::uint8_t truncated = t.truncated ? 1 : 0;
  const bool discrete = spec_.action_kind == ActionKind::discrete;
  add_batch({.n = 1,
             .obs = t.obs,
             .next_obs = t.next_obs,
             .discrete_actions = discrete ? std::span(&t.discrete_action, 1) : std::span<const std::int32_t>(),
             .actions = t.action,
             .rewards = std::span(&t.reward, 1),
             .terminated = std::span(&terminated, 1),
             .truncated = std::span(&truncated, 1),
             .phi = spec_.potentials ? std::span(&t.phi, 1) : std::span<const float>(),
             .phi_next = spec_.potentials ? std::span(&t.phi_next, 1) : std::span<const float>()});
}

void ReplayBuffer::add_batch(const TransitionBatch& batch) {
  const std::size_t n = batch.n;
  const std::size_t d = spec_.obs_dim;
  const std::size_t a = spec_.action_dim;
  const bool discrete = spec_.action_kind == ActionKind::discrete;
  const auto per_env = [n] { return "n " + std::to_string(n); };
  const auto per_obs = [n, d] { return "obs_dim " + std::to_string(d) + " x n " + std::to_string(n); };
  const auto per_action = [n, a, discrete] {
    return discrete ? std::string("a discrete buffer takes discrete_actions")
                    : "action_dim " + std::to_string(a) + " x n " + std::to_string(n);
  };
  const auto per_index = [n, discrete] {
    return discrete ? "n " + std::to_string(n) : std::string("a continuous buffer takes actions");
  };
  const auto per_potential = [n, this] {
    return spec_.potentials ? "n " + std::to_string(n) : std::string("the buffer keeps no potentials");
  };
  expect_values("obs", batch.obs.size(), d * n, per_obs);
  expect_values("next_obs", batch.next_obs.size(), d * n, per_obs);
  expect_values("discrete_actions", batch.discrete_actions.size(), discrete ? n : 0, per_index);
  expect_values("actions", batch.actions.size(), discrete ? 0 : a * n, per_action);
  expect_values("rewards", batch.rewards.size(), n, per_env);
  expect_values("terminated", batch.terminated.size(), n, per_env);
  expect_values("truncated", batch.truncated.size(), n, per_env);
  expect_values("phi", batch.phi.size(), spec_.potentials ? n : 0, per_potential);
  expect_values("phi_next", batch.phi_next.size(), spec_.potentials ? n : 0, per_potential);

  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t slot = position_;
    for (std::size_t k = 0; k < d; ++k) {
      obs_[slot * d + k] = batch.obs[k * n + i];
      next_obs_[slot * d + k] = batch.next_obs[k * n + i];
    }
    if (discrete) discrete_actions_[slot] = batch.discrete_actions[i];
    else
      for (std::size_t k = 0; k < a; ++k) actions_[slot * a + k] = batch.actions[k * n + i];
    rewards_[slot] = batch.rewards[i];
    terminated_[slot] = batch.terminated[i] != 0;
    truncated_[slot] = batch.truncated[i] != 0;
    if (spec_.potentials) {
      phi_[slot] = batch.phi[i];
      phi_next_[slot] = batch.phi_next[i];
    }
    position_ = (position_ + 1) % spec_.capacity;
    size_ = std::min(size_ + 1, spec_.capacity);
  }
}

void ReplayBuffer::set_potentials(std::size_t slot, float phi, float phi_next) {
  if (!spec_.potentials) throw std::logic_error("set_potentials: this replay buffer keeps no potentials");
  if (slot >= size_)
    throw std::out_of_range("set_potentials: slot " + std::to_string(slot) + " is not filled (size " +
                            std::to_string(size_) + ")");
  phi_[slot] = phi;
  phi_next_[slot] = phi_next;
}

void ReplayBuffer::sample(std::size_t batch_size, RandomStream& rng, Minibatch& out) const {
  if (batch_size == 0) throw std::invalid_argument("replay buffer sample: batch_size must be at least 1, got 0");
  if (size_ == 0)
    throw std::logic_error("cannot sample from an empty replay buffer (capacity " + std::to_string(capacity()) + ")");
  const auto b = static_cast<Eigen::Index>(batch_size);
  const auto d = static_cast<Eigen::Index>(spec_.obs_dim);
  const auto a = static_cast<Eigen::Index>(spec_.action_dim);
  const bool discrete = spec_.action_kind == ActionKind::discrete;
  const Eigen::Index with_potentials = spec_.potentials ? b : 0;
  out.indices.resize(batch_size);
  for (std::size_t& index : out.indices) index = rng.next_below(size_);
  out.obs.resize(d, b);
  out.next_obs.resize(d, b);
  out.discrete_actions.resize(1, discrete ? b : 0);
  out.actions.resize(a, discrete ? 0 : b);
  out.rewards.resize(b);
  out.terminated.resize(b);
  out.phi.resize(with_potentials);
  out.phi_next.resize(with_potentials);
  // The gather: a few floats per column, copied by plain loops (a memcpy
  // call per column costs more than the copy).
  const float* obs = obs_.data();
  const float* next_obs = next_obs_.data();
  float* out_obs = out.obs.data();
  float* out_next_obs = out.next_obs.data();
  for (Eigen::Index j = 0; j < b; ++j) {
    const std::size_t slot = out.indices[static_cast<std::size_t>(j)];
    const float* from = obs + slot * spec_.obs_dim;
    const float* from_next = next_obs + slot * spec_.obs_dim;
    for (Eigen::Index k = 0; k < d; ++k) {
      out_obs[k + j * d] = from[k];
      out_next_obs[k + j * d] = from_next[k];
    }
    if (discrete) out.discrete_actions(j) = discrete_actions_[slot];
    else
      for (Eigen::Index k = 0; k < a; ++k)
        out.actions(k, j) = actions_[slot * spec_.action_dim + static_cast<std::size_t>(k)];
    out.rewards(j) = rewards_[slot];
    out.terminated(j) = terminated_[slot];
    if (spec_.potentials) {
      out.phi(j) = phi_[slot];
      out.phi_next(j) = phi_next_[slot];
    }
  }
}

}  // namespace qshape
