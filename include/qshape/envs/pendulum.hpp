// Pendulum-v1 as a structure-of-arrays batch.
// Reference implementation: Gymnasium 1.3.0, gymnasium/envs/classic_control/pendulum.py
// (dynamics restated in data/reference/README.md).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "qshape/core/action_space.hpp"
#include "qshape/core/env_columns.hpp"

namespace qshape {

// Physical parameters and limits; immutable once a batch is built.
struct PendulumParams {
  double g = 10.0;
  double m = 1.0;
  double l = 1.0;
  double dt = 0.05;
  double max_speed = 8.0;
  double max_torque = 2.0;
  int time_limit = 200;
  // Promotion rule of the action terms `3.0*u` and `0.001*u**2`: numpy 1.x
  // evaluates them in float64 (false), numpy >= 2 in float32 (true). Only
  // the double path distinguishes the two.
  bool numpy2 = false;

  // Throws std::invalid_argument naming the first bad value.
  void validate() const;
};

// Shapes and bounds, declared once for trainers and tests.
struct PendulumSpec {
  static constexpr std::size_t kObsDim = 3;  // cos th, sin th, thdot
  static constexpr std::size_t kStateDim = 2;  // th, thdot (final_state order)
  static constexpr std::size_t kActionDim = 1;
  // Source action space [-max_torque, max_torque].
  static ActionSpace action_space(const PendulumParams& p) {
    return ActionSpace::continuous({{-p.max_torque, p.max_torque}});
  }
};

// Column pointers handed to the step kernels.
template <class Real>
struct PendulumView {
  Real* th;
  Real* thdot;
  EnvColumns<Real>* out;
  std::size_t n;
  std::uint64_t seed;
};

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

}  // namespace qshape
