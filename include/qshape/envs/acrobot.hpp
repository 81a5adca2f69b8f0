// Acrobot-v1 ("book" dynamics) as a structure-of-arrays batch.
// Reference implementation: Gymnasium 1.3.0, gymnasium/envs/classic_control/acrobot.py
// (dynamics restated in data/reference/README.md).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "qshape/core/action_space.hpp"
#include "qshape/core/env_columns.hpp"
#include "qshape/kernels/env_state.hpp"

namespace qshape {

// A batch of n Acrobots. double runs the bit-exact reference kernel, float
// the SIMD fast kernel. Actions are indices into the discrete action space's
// torque table.
template <class Real>
class AcrobotBatch {
 public:
  using Scalar = Real;
  static constexpr std::size_t kObsDim = AcrobotSpec::kObsDim;

  AcrobotBatch(std::size_t num_envs, std::uint64_t seed, const AcrobotParams& params = {});
  AcrobotBatch(std::size_t num_envs, std::uint64_t seed, const AcrobotParams& params, ActionSpace space);

  // Starts a new episode in every environment.
  void reset();
  // One step of every environment with action index actions[i] for env i.
  // Throws std::out_of_range naming the env, the index and the space if an
  // index is not an action of the space; the batch is then unchanged.
  void step(const std::int32_t* actions);
  // Sets env i's state and its observation, at episode step 0.
  void set_state(std::size_t i, double theta1, double theta2, double dtheta1, double dtheta2);

  std::size_t size() const { return n_; }
  const AcrobotParams& params() const { return params_; }
  const ActionSpace& action_space() const { return space_; }
  std::uint64_t seed() const { return seed_; }

  Column<Real> theta1, theta2, dtheta1, dtheta2;  // [n] each
  EnvColumns<Real> out;

 private:
  AcrobotView<Real> view() {
    return {theta1.data(), theta2.data(), dtheta1.data(), dtheta2.data(), &out, n_, seed_};
  }
  std::size_t n_;
  std::uint64_t seed_;
  AcrobotParams params_;
  ActionSpace space_;
  Column<Real> torque_table_;   // [num_actions]
  Column<Real> torque_;         // [n] torque of each env's action this step
};

extern template class AcrobotBatch<float>;
extern template class AcrobotBatch<double>;

}  // namespace qshape
