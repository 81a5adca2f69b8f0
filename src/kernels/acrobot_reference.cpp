// Acrobot reference kernel: Gymnasium 1.3.0 acrobot.py ("book" dynamics, one
// RK4 step), operation by operation. Compiled with -ffp-contract=off
// -fno-builtin (CMakeLists.txt): `x**2` is glibc pow(x, 2.0), as numpy
// evaluates it, and products and sums round where Python rounds them.
#include <cmath>
#include <numbers>

#include "qshape/kernels/env_kernels.hpp"
#include "qshape/kernels/episode_bookkeeping.hpp"
#include "qshape/core/rng.hpp"

namespace qshape::kernels {

namespace {

double py_square(double x) { return std::pow(x, 2.0); }
float py_square(float x) { return ::powf(x, 2.0f); }

// State derivative (_dsdt) of (theta1, theta2, dtheta1, dtheta2) under torque a.
template <class Real>
struct Derivative {
  Real d_theta1, d_theta2, dd_theta1, dd_theta2;
};

template <class Real>
Derivative<Real> dsdt(const AcrobotParams& p, Real a, Real theta1, Real theta2, Real dtheta1, Real dtheta2) {
  const Real pi = static_cast<Real>(std::numbers::pi);
  const Real m1 = static_cast<Real>(p.link_mass_1), m2 = static_cast<Real>(p.link_mass_2);
  const Real l1 = static_cast<Real>(p.link_length_1);
  const Real lc1 = static_cast<Real>(p.link_com_1), lc2 = static_cast<Real>(p.link_com_2);
  const Real I1 = static_cast<Real>(p.link_moi), I2 = static_cast<Real>(p.link_moi);
  const Real g = static_cast<Real>(p.g);
  const Real d1 = m1 * py_square(lc1) + m2 * (py_square(l1) + py_square(lc2) + 2 * l1 * lc2 * std::cos(theta2)) + I1 + I2;
  const Real d2 = m2 * (py_square(lc2) + l1 * lc2 * std::cos(theta2)) + I2;
  const Real phi2 = m2 * lc2 * g * std::cos(theta1 + theta2 - pi / Real(2.0));
  const Real phi1 = -m2 * l1 * lc2 * py_square(dtheta2) * std::sin(theta2) -
                    2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * std::sin(theta2) +
                    (m1 * lc1 + m2 * l1) * g * std::cos(theta1 - pi / 2) + phi2;
  const Real ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * py_square(dtheta1) * std::sin(theta2) - phi2) /
                        (m2 * py_square(lc2) + I2 - py_square(d2) / d1);
  const Real ddtheta1 = -(d2 * ddtheta2 + phi1) / d1;
  return {dtheta1, dtheta2, ddtheta1, ddtheta2};
}

// Gymnasium's wrap(x, -pi, pi): subtract or add 2 pi while out of range.
template <class Real>
Real wrap(Real x) {
  const Real pi = static_cast<Real>(std::numbers::pi);
  const Real diff = pi - (-pi);
  while (x > pi) x = x - diff;
  while (x < -pi) x = x + diff;
  return x;
}

// Python's min(max(x, low), high).
template <class Real>
Real bound(Real x, Real low, Real high) {
  const Real lower = low > x ? low : x;
  return high < lower ? high : lower;
}

template <class Real>
void step_range(AcrobotView<Real> v, const Real* torque, const AcrobotParams& p, std::size_t begin, std::size_t end) {
  EnvColumns<Real>& o = *v.out;
  // rk4(derivs, y0, [0, dt]): one step; the torque is the constant fifth
  // component of the augmented state, so its slope is zero.
  const Real dt = static_cast<Real>(p.dt) - Real(0);
  const Real dt2 = dt / Real(2.0);
  const Real dt6 = dt / Real(6.0);
  for (std::size_t i = begin; i < end; ++i) {
    const Real a = torque[i];
    const Real y0[4] = {v.theta1[i], v.theta2[i], v.dtheta1[i], v.dtheta2[i]};
    const auto k1 = dsdt(p, a, y0[0], y0[1], y0[2], y0[3]);
    const auto k2 = dsdt(p, a, y0[0] + dt2 * k1.d_theta1, y0[1] + dt2 * k1.d_theta2, y0[2] + dt2 * k1.dd_theta1,
                         y0[3] + dt2 * k1.dd_theta2);
    const auto k3 = dsdt(p, a, y0[0] + dt2 * k2.d_theta1, y0[1] + dt2 * k2.d_theta2, y0[2] + dt2 * k2.dd_theta1,
                         y0[3] + dt2 * k2.dd_theta2);
    const auto k4 = dsdt(p, a, y0[0] + dt * k3.d_theta1, y0[1] + dt * k3.d_theta2, y0[2] + dt * k3.dd_theta1,
                         y0[3] + dt * k3.dd_theta2);
    const Real theta1 = y0[0] + dt6 * (k1.d_theta1 + 2 * k2.d_theta1 + 2 * k3.d_theta1 + k4.d_theta1);
    const Real theta2 = y0[1] + dt6 * (k1.d_theta2 + 2 * k2.d_theta2 + 2 * k3.d_theta2 + k4.d_theta2);
    const Real dtheta1 = y0[2] + dt6 * (k1.dd_theta1 + 2 * k2.dd_theta1 + 2 * k3.dd_theta1 + k4.dd_theta1);
    const Real dtheta2 = y0[3] + dt6 * (k1.dd_theta2 + 2 * k2.dd_theta2 + 2 * k3.dd_theta2 + k4.dd_theta2);
    const Real s0 = wrap(theta1);
    const Real s1 = wrap(theta2);
    v.theta1[i] = s0;
    v.theta2[i] = s1;
    v.dtheta1[i] = bound(dtheta1, static_cast<Real>(-p.max_vel_1), static_cast<Real>(p.max_vel_1));
    v.dtheta2[i] = bound(dtheta2, static_cast<Real>(-p.max_vel_2), static_cast<Real>(p.max_vel_2));
    const bool terminated = -std::cos(s0) - std::cos(s1 + s0) > Real(1.0);
    o.reward[i] = terminated ? Real(0.0) : Real(-1.0);
    o.episode_return[i] += o.reward[i];
    o.episode_step[i] += 1;
    o.terminated[i] = terminated;
    o.truncated[i] = o.episode_step[i] >= p.time_limit;
    acrobot_write_obs(v, i);
  }
  acrobot_finish_episodes(v, begin, end);
}

}  // namespace

template <class Real>
void acrobot_write_obs(AcrobotView<Real> v, std::size_t i) {
  Real* obs = v.out->obs.data();
  const std::size_t n = v.n;
  const double t1 = v.theta1[i], t2 = v.theta2[i];
  obs[0 * n + i] = static_cast<Real>(static_cast<float>(std::cos(t1)));
  obs[1 * n + i] = static_cast<Real>(static_cast<float>(std::sin(t1)));
  obs[2 * n + i] = static_cast<Real>(static_cast<float>(std::cos(t2)));
  obs[3 * n + i] = static_cast<Real>(static_cast<float>(std::sin(t2)));
  obs[4 * n + i] = static_cast<Real>(static_cast<float>(v.dtheta1[i]));
  obs[5 * n + i] = static_cast<Real>(static_cast<float>(v.dtheta2[i]));
}

template <class Real>
void acrobot_reset_env(AcrobotView<Real> v, std::size_t i) {
  const std::uint64_t key = stream_key(v.seed, i, kEnvResetDomain);
  std::uint64_t& counter = v.out->rng_counter[i];
  Real* state[4] = {v.theta1, v.theta2, v.dtheta1, v.dtheta2};
  for (Real* column : state) column[i] = static_cast<float>(uniform(key, counter++, -0.1, 0.1));
  v.out->episode_step[i] = 0;
  v.out->episode_return[i] = 0;
  acrobot_write_obs(v, i);
}

template <class Real>
void acrobot_finish_episodes(AcrobotView<Real> v, std::size_t begin, std::size_t end) {
  for_each_finished(*v.out, begin, end, [&](std::size_t i) {
    Real* const state[] = {v.theta1, v.theta2, v.dtheta1, v.dtheta2};
    keep_final(*v.out, AcrobotSpec::kObsDim, state, v.n, i);
    acrobot_reset_env(v, i);
  });
}

void acrobot_step_reference(AcrobotView<double> v, const double* torque, const AcrobotParams& p, std::size_t begin,
                            std::size_t end) {
  step_range(v, torque, p, begin, end);
}

void acrobot_step_reference(AcrobotView<float> v, const float* torque, const AcrobotParams& p, std::size_t begin,
                            std::size_t end) {
  step_range(v, torque, p, begin, end);
}

template void acrobot_write_obs(AcrobotView<float>, std::size_t);
template void acrobot_write_obs(AcrobotView<double>, std::size_t);
template void acrobot_reset_env(AcrobotView<float>, std::size_t);
template void acrobot_reset_env(AcrobotView<double>, std::size_t);
template void acrobot_finish_episodes(AcrobotView<float>, std::size_t, std::size_t);
template void acrobot_finish_episodes(AcrobotView<double>, std::size_t, std::size_t);

}  // namespace qshape::kernels
