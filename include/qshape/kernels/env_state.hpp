// What the environment kernels read and write: each environment's physical
// parameters, shapes and a view of a batch's state columns (the batches themselves:
// qshape/envs/).
#pragma once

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

template <class Real>
struct PendulumView {
  Real* th;
  Real* thdot;
  EnvColumns<Real>* out;
  std::size_t n;
  std::uint64_t seed;
};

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

}  // namespace qshape
