// Fast float step kernels: the formulas of the float reference twins
// (pendulum_reference.cpp, acrobot_reference.cpp) on Google Highway vectors,
// with every per-lane decision (clipping, angle wrap, termination,
// truncation) a select. foreach_target.h compiles the kernels once per target
// (SSE4, AVX2, AVX-512, AVX-512 with VNNI and friends; NEON on Arm)
// and each call runs the best one the CPU supports (Highway's dynamic
// dispatch), so the same source gives full vectors at every x86 level. This
// file is compiled for the baseline of its architecture in every build
// (CMakeLists.txt), so that a -march=native build carries the lower targets
// too. The environments that finished are reset by the finish pass of the
// reference kernels.
//
// Trick shared by both kernels: obs already holds the float cos/sin of each
// env's current angles -- every writer of a state writes its observation
// (this step, reset_env, set_state) -- so the sines and cosines of the state
// at the start of the step are read from obs instead of evaluated: Pendulum's
// sin th, and Acrobot's first RK4 stage. Writing the th/theta columns
// directly, without set_state, would leave obs stale and is not supported.
//
// Differences from the float reference, all at float rounding level: fused
// multiply-adds where the target has them (hn::MulAdd); sin/cos within 2 ulp
// (SinCosOf); Pendulum's angle_normalize as
// th - 2 pi round(th / (2 pi)) with a multiplication by 1/(2 pi) (it can pick
// the other end of [-pi, pi] than the reference only where both ends square
// to the same cost); Acrobot uses cos(x - pi/2) = sin x, sin(t1 + t2) and
// cos(t1 + t2) from the angle-sum identities, and one division per derivative
// evaluation instead of three.
//
// Every lane runs the same operations: full vectors, then the last lanes of
// a range one by one with a one-lane vector of the same target, so an env's
// result depends neither on its lane position nor on the batch size. The file
// is compiled with -ffp-contract=off, so that the compiler fuses no product of
// its own.
#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "env_fast.cpp"  // found through this folder, added to the include path
#include <hwy/foreach_target.h>  // IWYU pragma: keep

#include <hwy/highway.h>

#ifndef QSHAPE_KERNELS_ENV_FAST_ONCE
#define QSHAPE_KERNELS_ENV_FAST_ONCE
#include <algorithm>
#include <cstdint>
#include <numbers>

#include "qshape/kernels/env_kernels.hpp"
#include "qshape/kernels/episode_bookkeeping.hpp"

namespace qshape::kernels::env_fast {

constexpr float kPi = std::numbers::pi_v<float>;
constexpr float kTwoPi = 2 * std::numbers::pi_v<float>;
constexpr float kInvTwoPi = 1 / (2 * std::numbers::pi_v<float>);

// sin and cos (docs/kernels.md, "Fast sin and cos").
constexpr float kTwoOverPi = 0x1.45f306p-1f;
constexpr float kRoundShift = 0x1.8p23f;     // 1.5 * 2^23: adding it rounds to an integer
// pi/2 in parts, each the rest of pi/2 after the ones before it: three
// floats (72 bits) with fused multiply-adds; without them, four of 12
// significant bits (so that j times each is exact for j < 2^12) and a float.
constexpr float kPio2F1 = 0x1.921fb6p+0f;
constexpr float kPio2F2 = -0x1.777a5cp-25f;
constexpr float kPio2F3 = -0x1.ee59dap-50f;
constexpr float kPio2B1 = 0x1.922p+0f;
constexpr float kPio2B2 = -0x1.2aep-18f;
constexpr float kPio2B3 = -0x1.deap-31f;
constexpr float kPio2B4 = 0x1.184p-44f;
constexpr float kPio2B5 = 0x1.a62634p-58f;
constexpr float kSin1 = -1.6666654611e-1f;
constexpr float kSin2 = 8.3321608736e-3f;
constexpr float kSin3 = -1.9515295891e-4f;
constexpr float kCos1 = 4.166664568298827e-2f;
constexpr float kCos2 = -1.388731625493765e-3f;
constexpr float kCos3 = 2.443315711809948e-5f;

// Lanes per block. A block runs the arithmetic pass, then the flag pass, then
// resets its finished envs, while its columns are still in L1 (512 lanes x
// 4 bytes x 20 columns = 40 KiB at most).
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

}  // namespace qshape::kernels::env_fast
#endif  // QSHAPE_KERNELS_ENV_FAST_ONCE

HWY_BEFORE_NAMESPACE();
namespace qshape::kernels::env_fast::HWY_NAMESPACE {
namespace hn = hwy::HWY_NAMESPACE;

// body(d, i) for the lanes [begin, end): full vectors, then one lane at a time.
template <class Body>
HWY_INLINE void for_lanes(std::size_t begin, std::size_t end, Body body) {
  const hn::ScalableTag<float> d;
  const std::size_t lanes = hn::Lanes(d);
  std::size_t i = begin;
  for (; i + lanes <= end; i += lanes) body(d, i);
  const hn::CappedTag<float, 1> d1;
  for (; i < end; ++i) body(d1, i);
}

// x clipped to [low, high] as two selects (NaN stays NaN).
template <class V>
HWY_INLINE V Clip(V x, V low, V high) {
  const V lower = hn::IfThenElse(hn::Lt(x, low), low, x);
  return hn::IfThenElse(hn::Gt(lower, high), high, lower);
}

// episode_step[i..] += 1 for the lanes of d.
template <class D>
HWY_INLINE void CountStep(D /* lanes */, std::int32_t* episode_step, std::size_t i) {
  const hn::RebindToSigned<D> di;
  hn::StoreU(hn::Add(hn::LoadU(di, episode_step + i), hn::Set(di, 1)), di, episode_step + i);
}

template <class V>
struct Accel {
  V dd1, dd2;
};

template <class V>
struct SinCos {
  V sin, cos;
};

// sin x and cos x from one shared reduction, within 2 ulp for |x| <= 1000
// (docs/kernels.md, "Fast sin and cos").
template <class D, class V>
HWY_INLINE SinCos<V> SinCosOf(D d, V x) {
  const hn::RebindToUnsigned<D> du;
  const auto sign_bit = hn::Set(du, 0x80000000u);
  const auto sign = hn::And(hn::BitCast(du, x), sign_bit);  // sin is odd, cos even
  const V a = hn::Abs(x);
  const V shifted = hn::MulAdd(a, hn::Set(d, kTwoOverPi), hn::Set(d, kRoundShift));
  const V minus_j = hn::Sub(hn::Set(d, kRoundShift), shifted);
  const auto q = hn::BitCast(du, shifted);  // low bits: j mod 4
  // r = a - j pi/2, one part of pi/2 at a time.
  V r = a;
#if HWY_NATIVE_FMA
  for (const float part : {kPio2F1, kPio2F2, kPio2F3}) r = hn::MulAdd(minus_j, hn::Set(d, part), r);
#else
  for (const float part : {kPio2B1, kPio2B2, kPio2B3, kPio2B4, kPio2B5}) r = hn::MulAdd(minus_j, hn::Set(d, part), r);
#endif
  const V r2 = hn::Mul(r, r);
  const V s = hn::MulAdd(hn::Mul(r, r2),
                         hn::MulAdd(hn::MulAdd(hn::Set(d, kSin3), r2, hn::Set(d, kSin2)), r2, hn::Set(d, kSin1)), r);
  const V c = hn::MulAdd(hn::Mul(r2, r2),
                         hn::MulAdd(hn::MulAdd(hn::Set(d, kCos3), r2, hn::Set(d, kCos2)), r2, hn::Set(d, kCos1)),
                         hn::MulAdd(hn::Set(d, -0.5f), r2, hn::Set(d, 1.0f)));
  // Odd j swaps the polynomials; bit 1 of j (sin) or of j + 1 (cos) flips the sign.
  const auto odd = hn::RebindMask(d, hn::Eq(hn::And(q, hn::Set(du, 1u)), hn::Set(du, 1u)));
  const auto sin_sign = hn::And(hn::Xor(hn::ShiftLeft<30>(q), sign), sign_bit);
  const auto cos_sign = hn::And(hn::ShiftLeft<30>(hn::Add(q, hn::Set(du, 1u))), sign_bit);
  return {hn::BitCast(d, hn::Xor(hn::BitCast(du, hn::IfThenElse(odd, c, s)), sin_sign)),
          hn::BitCast(d, hn::Xor(hn::BitCast(du, hn::IfThenElse(odd, s, c)), cos_sign))};
}

// sin and cos of x[0, n), as the step kernels compute them.
void SinCosArray(const float* x, float* sin, float* cos, std::size_t n) {
  for_lanes(0, n, [&](auto d, std::size_t i) {
    const auto sc = SinCosOf(d, hn::LoadU(d, x + i));
    hn::StoreU(sc.sin, d, sin + i);
    hn::StoreU(sc.cos, d, cos + i);
  });
}

void PendulumStep(PendulumView<float> v, const float* torque, const PendulumParams& p, double torque_low,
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
  const auto body = [&](auto d, std::size_t i) {
    const auto th0 = hn::LoadU(d, th + i);
    const auto thdot0 = hn::LoadU(d, thdot + i);
    const auto u = Clip(hn::LoadU(d, torque + i), hn::Set(d, lo), hn::Set(d, hi));
    // angle_normalize(th0)
    const auto normalized = hn::MulAdd(hn::Set(d, -kTwoPi), hn::Round(hn::Mul(th0, hn::Set(d, kInvTwoPi))), th0);
    const auto cost = hn::MulAdd(normalized, normalized,
                                 hn::MulAdd(hn::Mul(hn::Set(d, 0.1f), thdot0), thdot0,
                                            hn::Mul(hn::Mul(hn::Set(d, 0.001f), u), u)));
    // obs_sin[i] = sin th0
    const auto accel = hn::MulAdd(hn::Set(d, gravity_coef), hn::LoadU(d, obs_sin + i), hn::Mul(hn::Set(d, torque_coef), u));
    const auto thdot1 = Clip(hn::MulAdd(accel, hn::Set(d, dt), thdot0), hn::Set(d, -max_speed), hn::Set(d, max_speed));
    const auto th1 = hn::MulAdd(thdot1, hn::Set(d, dt), th0);
    hn::StoreU(th1, d, th + i);
    hn::StoreU(thdot1, d, thdot + i);
    const auto sc = SinCosOf(d, th1);
    hn::StoreU(sc.cos, d, obs_cos + i);
    hn::StoreU(sc.sin, d, obs_sin + i);
    hn::StoreU(thdot1, d, obs_thdot + i);
    hn::StoreU(hn::Neg(cost), d, reward + i);
    hn::StoreU(hn::Sub(hn::LoadU(d, episode_return + i), cost), d, episode_return + i);
    CountStep(d, episode_step, i);
  };
  for (std::size_t b = begin; b < end; b += kBlock) {
    const std::size_t e = std::min(end, b + kBlock);
    for_lanes(b, e, body);
    if (write_flags<false>(o, nullptr, p.time_limit, b, e)) finish_episodes(v, b, e, pendulum_finish_episodes<float>);
  }
}

// Angular accelerations (ddtheta1, ddtheta2) of the book dynamics under
// torque a, from sin/cos of both angles and the two velocities.
template <class D, class V>
HWY_INLINE Accel<V> AcrobotAccel(D d, const AcrobotCoefs& k, V a, V s1, V c1, V s2, V c2, V w1, V w2) {
  const V d1 = hn::MulAdd(hn::Set(d, k.d1_cos), c2, hn::Set(d, k.d1_const));
  const V d2 = hn::MulAdd(hn::Set(d, k.d2_cos), c2, hn::Set(d, k.d2_const));
  const V phi2 = hn::Mul(hn::Set(d, k.gravity2), hn::MulAdd(s1, c2, hn::Mul(c1, s2)));  // m2 lc2 g cos(t1 + t2 - pi/2)
  // phi1 = -m2 l1 lc2 (w2^2 + 2 w2 w1) sin t2 + (m1 lc1 + m2 l1) g cos(t1 - pi/2) + phi2
  const V phi1 = hn::MulAdd(hn::Mul(hn::Set(d, -k.coupling), s2), hn::Mul(w2, hn::MulAdd(hn::Set(d, 2.0f), w1, w2)),
                            hn::MulAdd(hn::Set(d, k.gravity1), s1, phi2));
  // ddtheta2 = (a + d2/d1 phi1 - m2 l1 lc2 w1^2 s2 - phi2) / (inertia2 - d2^2/d1), numerator and
  // denominator multiplied by d1; one reciprocal 1/(d1 den) serves both divisions.
  const V num = hn::MulAdd(hn::Sub(hn::MulAdd(hn::Mul(hn::Mul(hn::Set(d, -k.coupling), w1), w1), s2, a), phi2), d1,
                           hn::Mul(d2, phi1));
  const V den = hn::MulAdd(hn::Set(d, k.inertia2), d1, hn::Neg(hn::Mul(d2, d2)));
  const V inv = hn::Div(hn::Set(d, 1.0f), hn::Mul(d1, den));
  const V dd2 = hn::Mul(hn::Mul(num, d1), inv);
  const V dd1 = hn::Mul(hn::Mul(hn::Neg(hn::MulAdd(d2, dd2, phi1)), den), inv);
  return {dd1, dd2};
}

// Gymnasium's wrap(x, -pi, pi) as selects: removes at once the whole turns
// that its while loops remove one by one. An x inside [-pi, pi] is returned
// unchanged, and for pi < |x| < 3 pi (one turn, the usual case) the result is
// x - 2 pi or x + 2 pi exactly as the loop computes it.
template <class D, class V>
HWY_INLINE V WrapAngle(D d, V x) {
  const V pi = hn::Set(d, kPi), two_pi = hn::Set(d, kTwoPi);
  const V turns = hn::IfThenElseZero(hn::Gt(hn::Abs(x), pi), hn::Round(hn::Mul(x, hn::Set(d, kInvTwoPi))));
  const V y = hn::MulAdd(hn::Neg(turns), two_pi, x);
  // The rounded turn count can be one short next to an odd multiple of pi.
  const V y1 = hn::IfThenElse(hn::Gt(y, pi), hn::Sub(y, two_pi), y);
  return hn::IfThenElse(hn::Lt(y1, hn::Neg(pi)), hn::Add(y1, two_pi), y1);
}

// RK4's weighted sum k1 + 2 k2 + 2 k3 + k4 of one component.
template <class D, class V>
HWY_INLINE V Rk4Sum(D d, V k1, V k2, V k3, V k4) {
  return hn::MulAdd(hn::Set(d, 2.0f), hn::Add(k2, k3), hn::Add(k1, k4));
}

void AcrobotStep(AcrobotView<float> v, const float* torque, const AcrobotParams& p, std::size_t begin,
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
  const float dt_f = static_cast<float>(p.dt);
  const float max_vel_1 = static_cast<float>(p.max_vel_1);
  const float max_vel_2 = static_cast<float>(p.max_vel_2);
  std::int32_t done[kBlock];  // [block] nonzero where the env reached the goal this step
  std::size_t block = 0;
  const auto body = [&](auto d, std::size_t i) {
    const auto dt = hn::Set(d, dt_f), dt2 = hn::Set(d, dt_f / 2), dt6 = hn::Set(d, dt_f / 6);
    const auto a = hn::LoadU(d, torque + i);
    const auto t1 = hn::LoadU(d, theta1 + i), t2 = hn::LoadU(d, theta2 + i);
    const auto w1 = hn::LoadU(d, dtheta1 + i), w2 = hn::LoadU(d, dtheta2 + i);
    // RK4 over [0, dt]; stage 1 reads sin/cos of the current angles from obs.
    const auto k1 = AcrobotAccel(d, k, a, hn::LoadU(d, obs + n + i), hn::LoadU(d, obs + i),
                                 hn::LoadU(d, obs + 3 * n + i), hn::LoadU(d, obs + 2 * n + i), w1, w2);
    const auto w1b = hn::MulAdd(dt2, k1.dd1, w1), w2b = hn::MulAdd(dt2, k1.dd2, w2);
    const auto b1 = SinCosOf(d, hn::MulAdd(dt2, w1, t1)), b2 = SinCosOf(d, hn::MulAdd(dt2, w2, t2));
    const auto k2 = AcrobotAccel(d, k, a, b1.sin, b1.cos, b2.sin, b2.cos, w1b, w2b);
    const auto w1c = hn::MulAdd(dt2, k2.dd1, w1), w2c = hn::MulAdd(dt2, k2.dd2, w2);
    const auto c1 = SinCosOf(d, hn::MulAdd(dt2, w1b, t1)), c2 = SinCosOf(d, hn::MulAdd(dt2, w2b, t2));
    const auto k3 = AcrobotAccel(d, k, a, c1.sin, c1.cos, c2.sin, c2.cos, w1c, w2c);
    const auto w1d = hn::MulAdd(dt, k3.dd1, w1), w2d = hn::MulAdd(dt, k3.dd2, w2);
    const auto d1 = SinCosOf(d, hn::MulAdd(dt, w1c, t1)), d2 = SinCosOf(d, hn::MulAdd(dt, w2c, t2));
    const auto k4 = AcrobotAccel(d, k, a, d1.sin, d1.cos, d2.sin, d2.cos, w1d, w2d);
    const auto t1n = WrapAngle(d, hn::MulAdd(dt6, Rk4Sum(d, w1, w1b, w1c, w1d), t1));
    const auto t2n = WrapAngle(d, hn::MulAdd(dt6, Rk4Sum(d, w2, w2b, w2c, w2d), t2));
    const auto w1n = Clip(hn::MulAdd(dt6, Rk4Sum(d, k1.dd1, k2.dd1, k3.dd1, k4.dd1), w1), hn::Set(d, -max_vel_1),
                          hn::Set(d, max_vel_1));
    const auto w2n = Clip(hn::MulAdd(dt6, Rk4Sum(d, k1.dd2, k2.dd2, k3.dd2, k4.dd2), w2), hn::Set(d, -max_vel_2),
                          hn::Set(d, max_vel_2));
    const auto e1 = SinCosOf(d, t1n), e2 = SinCosOf(d, t2n);
    const auto cos12 = hn::MulAdd(e1.cos, e2.cos, hn::Neg(hn::Mul(e1.sin, e2.sin)));  // cos(t1 + t2)
    const auto goal = hn::Gt(hn::Sub(hn::Neg(e1.cos), cos12), hn::Set(d, 1.0f));
    hn::StoreU(t1n, d, theta1 + i);
    hn::StoreU(t2n, d, theta2 + i);
    hn::StoreU(w1n, d, dtheta1 + i);
    hn::StoreU(w2n, d, dtheta2 + i);
    hn::StoreU(e1.cos, d, obs + i);
    hn::StoreU(e1.sin, d, obs + n + i);
    hn::StoreU(e2.cos, d, obs + 2 * n + i);
    hn::StoreU(e2.sin, d, obs + 3 * n + i);
    hn::StoreU(w1n, d, obs + 4 * n + i);
    hn::StoreU(w2n, d, obs + 5 * n + i);
    const auto r = hn::IfThenZeroElse(goal, hn::Set(d, -1.0f));
    hn::StoreU(r, d, reward + i);
    hn::StoreU(hn::Add(hn::LoadU(d, episode_return + i), r), d, episode_return + i);
    CountStep(d, episode_step, i);
    const hn::RebindToSigned<decltype(d)> di;
    hn::StoreU(hn::BitCast(di, hn::VecFromMask(d, goal)), di, done + (i - block));
  };
  for (std::size_t b = begin; b < end; b += kBlock) {
    const std::size_t e = std::min(end, b + kBlock);
    block = b;
    for_lanes(b, e, body);
    if (write_flags<true>(o, done, p.time_limit, b, e)) finish_episodes(v, b, e, acrobot_finish_episodes<float>);
  }
}

}  // namespace qshape::kernels::env_fast::HWY_NAMESPACE
HWY_AFTER_NAMESPACE();

#if HWY_ONCE
namespace qshape::kernels {

namespace env_fast {
HWY_EXPORT(SinCosArray);
HWY_EXPORT(PendulumStep);
HWY_EXPORT(AcrobotStep);
}  // namespace env_fast

void sincos_fast(const float* x, float* sin, float* cos, std::size_t n) {
  using namespace env_fast;
  HWY_DYNAMIC_DISPATCH(SinCosArray)(x, sin, cos, n);
}

void pendulum_step_fast(PendulumView<float> v, const float* torque, const PendulumParams& p, double torque_low,
                        double torque_high, std::size_t begin, std::size_t end) {
  using namespace env_fast;
  HWY_DYNAMIC_DISPATCH(PendulumStep)(v, torque, p, torque_low, torque_high, begin, end);
}

void acrobot_step_fast(AcrobotView<float> v, const float* torque, const AcrobotParams& p, std::size_t begin,
                       std::size_t end) {
  using namespace env_fast;
  HWY_DYNAMIC_DISPATCH(AcrobotStep)(v, torque, p, begin, end);
}

}  // namespace qshape::kernels
#endif
