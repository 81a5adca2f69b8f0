// Step kernels of the environment batches: free functions over columns.
//
// Each kernel steps environments [begin, end) of a view, records reward,
// terminated, truncated, episode step and return, and auto-resets the
// environments that finished (same-step reset, see env_columns.hpp).
//   *_reference: scalar libm, no fused multiply-add, Gymnasium's evaluation
//                order and pow(x, 2.0); the double instantiation replays
//                Gymnasium bit for bit, the float one is the plain twin of
//                the fast kernel.
//   *_fast:      float, explicit SIMD (Google Highway), branch-free lanes;
//                each call runs the best of the compiled targets that the
//                CPU supports (kernel_target.hpp).
// torque[i] is the torque requested for env i; the kernel clips it to
// [torque_low, torque_high] (Pendulum: Gymnasium's np.clip) before use.
#pragma once

#include <cstddef>
#include <cstdint>

#include "qshape/kernels/env_state.hpp"

namespace qshape::kernels {

void pendulum_step_reference(PendulumView<double> v, const double* torque, const PendulumParams& p,
                             double torque_low, double torque_high, std::size_t begin, std::size_t end);
void pendulum_step_reference(PendulumView<float> v, const float* torque, const PendulumParams& p,
                             double torque_low, double torque_high, std::size_t begin, std::size_t end);
void pendulum_step_fast(PendulumView<float> v, const float* torque, const PendulumParams& p,
                        double torque_low, double torque_high, std::size_t begin, std::size_t end);

// Acrobot torques are already looked up from the action table.
void acrobot_step_reference(AcrobotView<double> v, const double* torque, const AcrobotParams& p,
                            std::size_t begin, std::size_t end);
void acrobot_step_reference(AcrobotView<float> v, const float* torque, const AcrobotParams& p,
                            std::size_t begin, std::size_t end);
void acrobot_step_fast(AcrobotView<float> v, const float* torque, const AcrobotParams& p,
                       std::size_t begin, std::size_t end);

// sin and cos of x[0, n) as the fast kernels compute them (the accuracy tests).
void sincos_fast(const float* x, float* sin, float* cos, std::size_t n);

// Starts a new episode in env i: draws its start state from stream
// (seed, i), writes the state and observation, zeroes step and return.
// Gymnasium's reset distributions: Pendulum th ~ U(-pi, pi), thdot ~ U(-1, 1);
// Acrobot all four ~ U(-0.1, 0.1), drawn as float32.
template <class Real>
void pendulum_reset_env(PendulumView<Real> v, std::size_t i);
template <class Real>
void acrobot_reset_env(AcrobotView<Real> v, std::size_t i);

// Writes env i's observation from its state (libm; used by resets and set_state).
template <class Real>
void pendulum_write_obs(PendulumView<Real> v, std::size_t i);
template <class Real>
void acrobot_write_obs(AcrobotView<Real> v, std::size_t i);

// After the lanes of [begin, end) have stepped: for every env that finished,
// keeps its final observation, return and length, then resets it.
template <class Real>
void pendulum_finish_episodes(PendulumView<Real> v, std::size_t begin, std::size_t end);
template <class Real>
void acrobot_finish_episodes(AcrobotView<Real> v, std::size_t begin, std::size_t end);

}  // namespace qshape::kernels
