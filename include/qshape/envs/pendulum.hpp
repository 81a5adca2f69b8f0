// Pendulum-v1 as a structure-of-arrays batch.
// Reference implementation: Gymnasium 1.3.0, gymnasium/envs/classic_control/pendulum.py
// (dynamics restated in data/reference/README.md).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "qshape/core/action_space.hpp"
#include "qshape/core/env_columns.hpp"
#include "qshape/kernels/env_state.hpp"

namespace qshape {

// Column pointers handed to the step kernels.
// A batch of n Pendulums. double runs the bit-exact reference kernel, float
// the SIMD fast kernel. Actions are torques in the units of the action space
// (a continuous space; an action outside it is projected onto it, then
// clipped to +-max_torque as Gymnasium does). Environment i draws its start
// states from stream (seed, i) of rng.hpp.
template <class Real>
class PendulumBatch {
 public:
  using Scalar = Real;
  static constexpr std::size_t kObsDim = PendulumSpec::kObsDim;

  PendulumBatch(std::size_t num_envs, std::uint64_t seed, const PendulumParams& params = {});
  PendulumBatch(std::size_t num_envs, std::uint64_t seed, const PendulumParams& params, ActionSpace space);

  // Starts a new episode in every environment.
  void reset();
  // One step of every environment with actions[i] for env i (length n).
  // Throws std::invalid_argument naming the env and value if an action is NaN
  // or infinite; the batch is then unchanged.
  void step(const Real* actions);
  // Sets env i's state (th, thdot) and its observation, at episode step 0.
  void set_state(std::size_t i, double th, double thdot);

  std::size_t size() const { return n_; }
  const PendulumParams& params() const { return params_; }
  const ActionSpace& action_space() const { return space_; }
  std::uint64_t seed() const { return seed_; }

  Column<Real> th;     // [n] angle, never wrapped
  Column<Real> thdot;  // [n] angular velocity
  EnvColumns<Real> out;

 private:
  PendulumView<Real> view() { return {th.data(), thdot.data(), &out, n_, seed_}; }
  std::size_t n_;
  std::uint64_t seed_;
  PendulumParams params_;
  ActionSpace space_;
  Column<Real> projected_;  // [n] actions projected onto a multi-interval space
};

extern template class PendulumBatch<float>;
extern template class PendulumBatch<double>;

// A batch of n Pendulums stepped with indices into a torque table (a discrete
// task on the pendulum): index a commands torque table[a] on the full Box.
template <class Real>
class PendulumTableBatch : public PendulumBatch<Real> {
 public:
  // Throws std::invalid_argument unless `table` is a torque table.
  PendulumTableBatch(std::size_t num_envs, std::uint64_t seed, ActionSpace table, const PendulumParams& params = {});
  // One step with actions[i] the index of env i's torque. Throws
  // std::out_of_range naming the env and the index if one is not an action
  // (the batch is then unchanged).
  void step(const std::int32_t* actions);
  const ActionSpace& table() const { return table_; }

 private:
  ActionSpace table_;
  Column<Real> torques_;  // [n] this step's torques
};

extern template class PendulumTableBatch<float>;
extern template class PendulumTableBatch<double>;

}  // namespace qshape
