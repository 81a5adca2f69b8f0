// Pendulum reference kernel: Gymnasium 1.3.0 pendulum.py, operation by
// operation. Compiled with -ffp-contract=off -fno-builtin (CMakeLists.txt), so
// every `x**2` below is glibc pow(x, 2.0) as numpy evaluates it, and every
// product and sum is rounded where Python rounds it.
#include <cmath>
#include <numbers>

#include "qshape/kernels/env_kernels.hpp"
#include "qshape/kernels/episode_bookkeeping.hpp"
#include "qshape/core/rng.hpp"

namespace qshape::kernels {

namespace {

// numpy's float64 `x % y` (npy_divmod): fmod, moved into the sign of y.
double python_mod(double x, double y) {
  double mod = std::fmod(x, y);
  if (mod != 0.0) {
    if ((y < 0) != (mod < 0)) mod += y;
  } else {
    mod = std::copysign(0.0, y);
  }
  return mod;
}

// Gymnasium: angle_normalize(x) = ((x + np.pi) % (2 * np.pi)) - np.pi
double angle_normalize(double x) {
  return python_mod(x + std::numbers::pi, 2 * std::numbers::pi) - std::numbers::pi;
}

double py_square(double x) { return std::pow(x, 2.0); }
float py_square(float x) { return ::powf(x, 2.0f); }

double clip(double x, double low, double high) { return x < low ? low : (x > high ? high : x); }

// One step of env i in double, numpy 1 (float64 action terms) or numpy 2
// (float32 action terms) promotion.
template <bool kNumpy2>
void step_one(PendulumView<double> v, double u_in, const PendulumParams& p, double lo, double hi, std::size_t i) {
  EnvColumns<double>& o = *v.out;
  const double th = v.th[i];
  const double thdot = v.thdot[i];
  const double u = clip(u_in, lo, hi);
  const double torque_coef = 3.0 / (p.m * py_square(p.l));
  const double gravity_coef = 3 * p.g / (2 * p.l);
  double u_cost, u_accel;
  if constexpr (kNumpy2) {
    const float uf = static_cast<float>(u);
    u_cost = static_cast<float>(0.001f * py_square(uf));
    u_accel = static_cast<float>(static_cast<float>(torque_coef) * uf);
  } else {
    u_cost = 0.001 * py_square(u);
    u_accel = torque_coef * u;
  }
  const double costs = py_square(angle_normalize(th)) + 0.1 * py_square(thdot) + u_cost;
  double newthdot = thdot + (gravity_coef * std::sin(th) + u_accel) * p.dt;
  newthdot = clip(newthdot, -p.max_speed, p.max_speed);
  const double newth = th + newthdot * p.dt;
  v.th[i] = newth;
  v.thdot[i] = newthdot;
  o.reward[i] = -costs;
}

// The float twin: the same formulas, every operation in float.
void step_one(PendulumView<float> v, float u_in, const PendulumParams& p, double lo, double hi, std::size_t i) {
  EnvColumns<float>& o = *v.out;
  const float th = v.th[i];
  const float thdot = v.thdot[i];
  const float u = std::fmin(std::fmax(u_in, static_cast<float>(lo)), static_cast<float>(hi));
  const float torque_coef = static_cast<float>(3.0 / (p.m * p.l * p.l));
  const float gravity_coef = static_cast<float>(3 * p.g / (2 * p.l));
  const float two_pi = static_cast<float>(2 * std::numbers::pi);
  const float pi = static_cast<float>(std::numbers::pi);
  const float shifted = th + pi;
  const float normalized = shifted - two_pi * std::floor(shifted / two_pi) - pi;
  const float costs = normalized * normalized + 0.1f * thdot * thdot + 0.001f * u * u;
  float newthdot = thdot + (gravity_coef * std::sin(th) + torque_coef * u) * static_cast<float>(p.dt);
  const float max_speed = static_cast<float>(p.max_speed);
  newthdot = std::fmin(std::fmax(newthdot, -max_speed), max_speed);
  v.th[i] = th + newthdot * static_cast<float>(p.dt);
  v.thdot[i] = newthdot;
  o.reward[i] = -costs;
}

template <class Real>
void record_step(EnvColumns<Real>& o, int time_limit, std::size_t i) {
  o.episode_return[i] += o.reward[i];
  o.episode_step[i] += 1;
  o.terminated[i] = 0;  // Pendulum never terminates.
  o.truncated[i] = o.episode_step[i] >= time_limit;
}

}  // namespace

template <class Real>
void pendulum_write_obs(PendulumView<Real> v, std::size_t i) {
  Real* obs = v.out->obs.data();
  const double th = v.th[i];
  obs[0 * v.n + i] = static_cast<Real>(static_cast<float>(std::cos(th)));
  obs[1 * v.n + i] = static_cast<Real>(static_cast<float>(std::sin(th)));
  obs[2 * v.n + i] = static_cast<Real>(static_cast<float>(v.thdot[i]));
}

template <class Real>
void pendulum_reset_env(PendulumView<Real> v, std::size_t i) {
  const std::uint64_t key = stream_key(v.seed, i, kEnvResetDomain);
  std::uint64_t& counter = v.out->rng_counter[i];
  v.th[i] = static_cast<Real>(uniform(key, counter++, -std::numbers::pi, std::numbers::pi));
  v.thdot[i] = static_cast<Real>(uniform(key, counter++, -1.0, 1.0));
  v.out->episode_step[i] = 0;
  v.out->episode_return[i] = 0;
  pendulum_write_obs(v, i);
}

template <class Real>
void pendulum_finish_episodes(PendulumView<Real> v, std::size_t begin, std::size_t end) {
  for_each_finished(*v.out, begin, end, [&](std::size_t i) {
    Real* const state[] = {v.th, v.thdot};
    keep_final(*v.out, PendulumSpec::kObsDim, state, v.n, i);
    pendulum_reset_env(v, i);
  });
}

void pendulum_step_reference(PendulumView<double> v, const double* torque, const PendulumParams& p,
                             double torque_low, double torque_high, std::size_t begin, std::size_t end) {
  for (std::size_t i = begin; i < end; ++i) {
    if (p.numpy2)
      step_one<true>(v, torque[i], p, torque_low, torque_high, i);
    else
      step_one<false>(v, torque[i], p, torque_low, torque_high, i);
    record_step(*v.out, p.time_limit, i);
    pendulum_write_obs(v, i);
  }
  pendulum_finish_episodes(v, begin, end);
}

void pendulum_step_reference(PendulumView<float> v, const float* torque, const PendulumParams& p,
                             double torque_low, double torque_high, std::size_t begin, std::size_t end) {
  for (std::size_t i = begin; i < end; ++i) {
    step_one(v, torque[i], p, torque_low, torque_high, i);
    record_step(*v.out, p.time_limit, i);
    pendulum_write_obs(v, i);
  }
  pendulum_finish_episodes(v, begin, end);
}

template void pendulum_write_obs(PendulumView<float>, std::size_t);
template void pendulum_write_obs(PendulumView<double>, std::size_t);
template void pendulum_reset_env(PendulumView<float>, std::size_t);
template void pendulum_reset_env(PendulumView<double>, std::size_t);
template void pendulum_finish_episodes(PendulumView<float>, std::size_t, std::size_t);
template void pendulum_finish_episodes(PendulumView<double>, std::size_t, std::size_t);

}  // namespace qshape::kernels
