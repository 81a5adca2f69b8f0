// Acrobot-v1 ("book" dynamics) as a structure-of-arrays batch.
// Reference implementation: Gymnasium 1.3.0, gymnasium/envs/classic_control/acrobot.py
// (dynamics restated in data/reference/README.md).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "qshape/core/action_space.hpp"
#include "qshape/core/env_columns.hpp"

namespace qshape {

// Physical parameters and limits; immutable once a batch is built.
struct AcrobotParams {
  double dt = 0.2;
  double link_length_1 = 1.0;
  double link_mass_1 = 1.0;
  double link_mass_2 = 1.0;
  double link_com_1 = 0.5;
  double link_com_2 = 0.5;
  double link_moi = 1.0;
  double g = 9.8;
  double max_vel_1 = 4 * 3.14159265358979323846;
  double max_vel_2 = 9 * 3.14159265358979323846;
  int time_limit = 500;

  // Throws std::invalid_argument naming the first bad value.
  void validate() const;
};

struct AcrobotSpec {
  static constexpr std::size_t kObsDim = 6;  // cos t1, sin t1, cos t2, sin t2, dt1, dt2
  static constexpr std::size_t kStateDim = 4;  // theta1, theta2, dtheta1, dtheta2 (final_state order)
  // Source action space: torques {-1, 0, +1}.
  static ActionSpace action_space() { return ActionSpace::discrete({-1.0, 0.0, 1.0}); }
};

template <class Real>
struct AcrobotView {
  Real* theta1;
  Real* theta2;
  Real* dtheta1;
  Real* dtheta2;
  EnvColumns<Real>* out;
  std::size_t n;
  std::uint64_t seed;
};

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
