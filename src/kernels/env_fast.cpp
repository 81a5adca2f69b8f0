// Fast float step kernels: the formulas of the float reference twins
// (pendulum_reference.cpp, acrobot_reference.cpp) in `#pragma omp simd` loops
// over the lanes, with fast_math.hpp's sin/cos and every per-lane decision
// (clipping, angle wrap, termination, truncation) a select. The environments
// that finished are reset by the finish pass of the reference kernels.
//
// Trick shared by both kernels: obs already holds the float cos/sin of each
// env's current angles -- every writer of a state writes its observation
// (this step, reset_env, set_state) -- so the sines and cosines of the state
// at the start of the step are read from obs instead of evaluated: Pendulum's
// sin th, and Acrobot's first RK4 stage. Writing the th/theta columns
// directly, without set_state, would leave obs stale and is not supported.
//
// Differences from the float reference, all at float rounding level: fused
// multiply-adds where the target has them (fast::mul_add); sin/cos within
// 2 ulp; Pendulum's angle_normalize as th - 2 pi rint(th / (2 pi)) with a
// multiplication by 1/(2 pi) (it can pick the other end of [-pi, pi] than the
// reference only where both ends square to the same cost; rint because GCC
// vectorises it, and not floor, under the default -ftrapping-math); Acrobot
// uses cos(x - pi/2) = sin x, sin(t1 + t2) and cos(t1 + t2) from the
// angle-sum identities, and one division per derivative evaluation instead
// of three.
//
// Two per-file compiler settings (GCC; clang gets the first), as pragmas
// ahead of every include so that the inlined headers share them:
//  - fp-contract=off: implicit contraction of a * b + c is decided per code
//    path, and GCC fused one product in the vector loop but not in its scalar
//    epilogue, so an env's result depended on its lane position and hence on
//    the batch size. The fusions are explicit (fast::mul_add) instead, the
//    same in every path. No other floating-point semantics change.
//  - prefer-vector-width=512: GCC's tuning for this CPU family defaults to
//    256-bit vectors; with 512-bit ones the Pendulum step runs 1.4x and the
//    Acrobot step 1.5x faster (AVX-512 machine of the benchmark).
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#if defined(__x86_64__)
#pragma GCC target("prefer-vector-width=512")
#endif
#endif

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numbers>

#include "qshape/kernels/env_kernels.hpp"
#include "qshape/kernels/episode_bookkeeping.hpp"
#include "qshape/kernels/fast_math.hpp"

namespace qshape::kernels {

namespace {

using fast::mul_add;

constexpr float kPi = std::numbers::pi_v<float>;
constexpr float kTwoPi = 2 * std::numbers::pi_v<float>;
constexpr float kInvTwoPi = 1 / (2 * std::numbers::pi_v<float>);

// x clipped to [low, high] (a select, low <= high).
inline float clip(float x, float low, float high) {
  const float lower = x < low ? low : x;
  return lower > high ? high : lower;
}

// Lanes per block. A block runs the arithmetic pass, then the flag pass, then
// resets its finished envs, while its columns are still in L1 (512 lanes x
// 4 bytes x 20 columns = 40 KiB at most). The byte-wide flags get a pass of
// their own so that the arithmetic loop holds only 4- and 8-byte lanes: with
// a byte column in it GCC vectorises 64 lanes per iteration (four vectors per
// float value) and spills.
constexpr std::size_t kBlock = 512;

// Writes terminated (done[i - begin] != 0, or 0 if the env cannot terminate)
// and truncated (episode_step >= time_limit) for [begin, end); true if any
// env finished.
template <bool kCanTerminate>
bool write_flags(EnvColumns<float>& o, const std::int32_t* done, std::int32_t time_limit, std::size_t begin,
                 std::size_t end) {
  const std::int32_t* episode_step = o.episode_step.data();
  std::uint8_t* terminated = o.terminated.data();
  std::uint8_t* truncated = o.truncated.data();
  unsigned any = 0;
#pragma omp simd reduction(| : any)
  for (std::size_t i = begin; i < end; ++i) {
    const std::uint8_t term = kCanTerminate ? done[i - begin] != 0 : 0;
    const std::uint8_t trunc = episode_step[i] >= time_limit;
    terminated[i] = term;
    truncated[i] = trunc;
    any |= term | trunc;
  }
  return any != 0;
}

// Resets the finished envs of [begin, end) through the reference kernels'
// finish pass, called per finished env: the flag scan runs here, inlined,
// because in the reference file (-fno-builtin) its 8-byte loads are memcpy
// calls.
template <class View, class Finish>
void finish_episodes(View v, std::size_t begin, std::size_t end, Finish finish) {
  for_each_finished(*v.out, begin, end, [&](std::size_t i) { finish(v, i, i + 1); });
}

}  // namespace

void pendulum_step_fast(PendulumView<float> v, const float* torque, const PendulumParams& p, double torque_low,
                        double torque_high, std::size_t begin, std::size_t end) {
  EnvColumns<float>& o = *v.out;
  const std::size_t n = v.n;
  float* th = v.th;                         // [n]
  float* thdot = v.thdot;                   // [n]
  float* obs_cos = o.obs.data();            // [n] obs row 0: cos th
  float* obs_sin = o.obs.data() + n;        // [n] obs row 1: sin th
  float* obs_thdot = o.obs.data() + 2 * n;  // [n] obs row 2: thdot
  float* reward = o.reward.data();          // [n]
  float* episode_return = o.episode_return.data();
  std::int32_t* episode_step = o.episode_step.data();
  const float lo = static_cast<float>(torque_low);
  const float hi = static_cast<float>(torque_high);
  const float torque_coef = static_cast<float>(3.0 / (p.m * p.l * p.l));
  const float gravity_coef = static_cast<float>(3 * p.g / (2 * p.l));
  const float dt = static_cast<float>(p.dt);
  const float max_speed = static_cast<float>(p.max_speed);
  for (std::size_t b = begin; b < end; b += kBlock) {
    const std::size_t e = std::min(end, b + kBlock);
#pragma omp simd
    for (std::size_t i = b; i < e; ++i) {
      const float th0 = th[i];
      const float thdot0 = thdot[i];
      const float u = clip(torque[i], lo, hi);
      const float normalized = mul_add(-kTwoPi, std::rint(th0 * kInvTwoPi), th0);  // angle_normalize(th0)
      const float cost = mul_add(normalized, normalized, mul_add(0.1f * thdot0, thdot0, 0.001f * u * u));
      const float accel = mul_add(gravity_coef, obs_sin[i], torque_coef * u);  // obs_sin[i] = sin th0
      const float thdot1 = clip(mul_add(accel, dt, thdot0), -max_speed, max_speed);
      const float th1 = mul_add(thdot1, dt, th0);
      const fast::SinCos sc = fast::sincos(th1);
      th[i] = th1;
      thdot[i] = thdot1;
      obs_cos[i] = sc.cos;
      obs_sin[i] = sc.sin;
      obs_thdot[i] = thdot1;
      reward[i] = -cost;
      episode_return[i] -= cost;
      episode_step[i] += 1;
    }
    if (write_flags<false>(o, nullptr, p.time_limit, b, e)) finish_episodes(v, b, e, pendulum_finish_episodes<float>);
  }
}

namespace {

// Acrobot's constant coefficients, folded from the parameters once per call.
struct AcrobotCoefs {
  float d1_const, d1_cos;  // d1 = d1_const + d1_cos cos t2
  float d2_const, d2_cos;  // d2 = d2_const + d2_cos cos t2
  float coupling;          // m2 l1 lc2
  float gravity1;          // (m1 lc1 + m2 l1) g
  float gravity2;          // m2 lc2 g
  float inertia2;          // m2 lc2^2 + I2

  explicit AcrobotCoefs(const AcrobotParams& p) {
    const double m1 = p.link_mass_1, m2 = p.link_mass_2, l1 = p.link_length_1;
    const double lc1 = p.link_com_1, lc2 = p.link_com_2, moi = p.link_moi;
    d1_const = static_cast<float>(m1 * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2) + 2 * moi);
    d1_cos = static_cast<float>(2 * m2 * l1 * lc2);
    d2_const = static_cast<float>(m2 * lc2 * lc2 + moi);
    d2_cos = static_cast<float>(m2 * l1 * lc2);
    coupling = static_cast<float>(m2 * l1 * lc2);
    gravity1 = static_cast<float>((m1 * lc1 + m2 * l1) * p.g);
    gravity2 = static_cast<float>(m2 * lc2 * p.g);
    inertia2 = static_cast<float>(m2 * lc2 * lc2 + moi);
  }
};

// Angular accelerations (ddtheta1, ddtheta2) of the book dynamics under
// torque a, from sin/cos of both angles and the two velocities.
struct Accel {
  float dd1, dd2;
};

inline Accel acrobot_accel(const AcrobotCoefs& k, float a, float s1, float c1, float s2, float c2, float w1, float w2) {
  const float d1 = mul_add(k.d1_cos, c2, k.d1_const);
  const float d2 = mul_add(k.d2_cos, c2, k.d2_const);
  const float phi2 = k.gravity2 * mul_add(s1, c2, c1 * s2);  // m2 lc2 g cos(t1 + t2 - pi/2)
  // phi1 = -m2 l1 lc2 (w2^2 + 2 w2 w1) sin t2 + (m1 lc1 + m2 l1) g cos(t1 - pi/2) + phi2
  const float phi1 = mul_add(-k.coupling * s2, w2 * mul_add(2.0f, w1, w2), mul_add(k.gravity1, s1, phi2));
  // ddtheta2 = (a + d2/d1 phi1 - m2 l1 lc2 w1^2 s2 - phi2) / (inertia2 - d2^2/d1), numerator and
  // denominator multiplied by d1; one reciprocal 1/(d1 den) serves both divisions.
  const float num = mul_add(mul_add(-k.coupling * w1 * w1, s2, a) - phi2, d1, d2 * phi1);
  const float den = mul_add(k.inertia2, d1, -d2 * d2);
  const float inv = 1.0f / (d1 * den);
  const float dd2 = num * d1 * inv;
  const float dd1 = -mul_add(d2, dd2, phi1) * den * inv;
  return {dd1, dd2};
}

// Gymnasium's wrap(x, -pi, pi) as selects: removes at once the whole turns
// that its while loops remove one by one. An x inside [-pi, pi] is returned
// unchanged, and for pi < |x| < 3 pi (one turn, the usual case) the result is
// x - 2 pi or x + 2 pi exactly as the loop computes it.
inline float wrap_angle(float x) {
  // Bitwise selects of values computed in every lane: GCC turns a ternary
  // around arithmetic into a branch, which it vectorises only with AVX-512's
  // masks (under -ftrapping-math), and the loop then runs scalar on AVX2.
  using fast::detail::select_bits;
  const auto lanes = [](bool condition) { return 0u - static_cast<std::uint32_t>(condition); };
  const float turns = select_bits(lanes((x > kPi) | (x < -kPi)), std::rint(x * kInvTwoPi), 0.0f);
  const float y = mul_add(-turns, kTwoPi, x);
  // The rounded turn count can be one short next to an odd multiple of pi.
  const float y1 = select_bits(lanes(y > kPi), y - kTwoPi, y);
  return select_bits(lanes(y1 < -kPi), y1 + kTwoPi, y1);
}

// RK4's weighted sum k1 + 2 k2 + 2 k3 + k4 of one component.
inline float rk4_sum(float k1, float k2, float k3, float k4) { return mul_add(2.0f, k2 + k3, k1 + k4); }

}  // namespace

void acrobot_step_fast(AcrobotView<float> v, const float* torque, const AcrobotParams& p, std::size_t begin,
                       std::size_t end) {
  EnvColumns<float>& o = *v.out;
  const std::size_t n = v.n;
  float* theta1 = v.theta1;  // [n] each
  float* theta2 = v.theta2;
  float* dtheta1 = v.dtheta1;
  float* dtheta2 = v.dtheta2;
  float* obs = o.obs.data();  // [6][n]: cos t1, sin t1, cos t2, sin t2, dt1, dt2
  float* reward = o.reward.data();
  float* episode_return = o.episode_return.data();
  std::int32_t* episode_step = o.episode_step.data();
  const AcrobotCoefs k(p);
  const float dt = static_cast<float>(p.dt);
  const float dt2 = dt / 2;
  const float dt6 = dt / 6;
  const float max_vel_1 = static_cast<float>(p.max_vel_1);
  const float max_vel_2 = static_cast<float>(p.max_vel_2);
  std::int32_t done[kBlock];  // [block] 1 where the env reached the goal this step
  for (std::size_t b = begin; b < end; b += kBlock) {
    const std::size_t e = std::min(end, b + kBlock);
#pragma omp simd
    for (std::size_t i = b; i < e; ++i) {
      const float a = torque[i];
      const float t1 = theta1[i], t2 = theta2[i], w1 = dtheta1[i], w2 = dtheta2[i];
      // RK4 over [0, dt]; stage 1 reads sin/cos of the current angles from obs.
      const Accel k1 = acrobot_accel(k, a, obs[n + i], obs[i], obs[3 * n + i], obs[2 * n + i], w1, w2);
      const float w1b = mul_add(dt2, k1.dd1, w1), w2b = mul_add(dt2, k1.dd2, w2);
      const fast::SinCos b1 = fast::sincos(mul_add(dt2, w1, t1)), b2 = fast::sincos(mul_add(dt2, w2, t2));
      const Accel k2 = acrobot_accel(k, a, b1.sin, b1.cos, b2.sin, b2.cos, w1b, w2b);
      const float w1c = mul_add(dt2, k2.dd1, w1), w2c = mul_add(dt2, k2.dd2, w2);
      const fast::SinCos c1 = fast::sincos(mul_add(dt2, w1b, t1)), c2 = fast::sincos(mul_add(dt2, w2b, t2));
      const Accel k3 = acrobot_accel(k, a, c1.sin, c1.cos, c2.sin, c2.cos, w1c, w2c);
      const float w1d = mul_add(dt, k3.dd1, w1), w2d = mul_add(dt, k3.dd2, w2);
      const fast::SinCos d1 = fast::sincos(mul_add(dt, w1c, t1)), d2 = fast::sincos(mul_add(dt, w2c, t2));
      const Accel k4 = acrobot_accel(k, a, d1.sin, d1.cos, d2.sin, d2.cos, w1d, w2d);
      const float t1n = wrap_angle(mul_add(dt6, rk4_sum(w1, w1b, w1c, w1d), t1));
      const float t2n = wrap_angle(mul_add(dt6, rk4_sum(w2, w2b, w2c, w2d), t2));
      const float w1n = clip(mul_add(dt6, rk4_sum(k1.dd1, k2.dd1, k3.dd1, k4.dd1), w1), -max_vel_1, max_vel_1);
      const float w2n = clip(mul_add(dt6, rk4_sum(k1.dd2, k2.dd2, k3.dd2, k4.dd2), w2), -max_vel_2, max_vel_2);
      const fast::SinCos e1 = fast::sincos(t1n), e2 = fast::sincos(t2n);
      const float cos12 = mul_add(e1.cos, e2.cos, -e1.sin * e2.sin);  // cos(t1 + t2)
      const bool goal = -e1.cos - cos12 > 1.0f;
      theta1[i] = t1n;
      theta2[i] = t2n;
      dtheta1[i] = w1n;
      dtheta2[i] = w2n;
      obs[i] = e1.cos;
      obs[n + i] = e1.sin;
      obs[2 * n + i] = e2.cos;
      obs[3 * n + i] = e2.sin;
      obs[4 * n + i] = w1n;
      obs[5 * n + i] = w2n;
      const float r = goal ? 0.0f : -1.0f;
      reward[i] = r;
      episode_return[i] += r;
      episode_step[i] += 1;
      done[i - b] = goal;
    }
    if (write_flags<true>(o, done, p.time_limit, b, e)) finish_episodes(v, b, e, acrobot_finish_episodes<float>);
  }
}

}  // namespace qshape::kernels
