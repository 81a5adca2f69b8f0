// The fast float path (src/kernels/env_fast.cpp) against its references, at
// every Highway target the CPU supports: fast sin/cos against double libm,
// the fast step kernels against the float reference twin and the double
// reference on single steps, episode statistics under a random policy, the
// batch step's independence from the thread count and the batch size, and
// the targets against each other.
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <sstream>
#include <string>
#include <type_traits>
#include <vector>

#include "qshape/kernels/env_kernels.hpp"
#include "qshape/envs/acrobot.hpp"
#include "qshape/envs/pendulum.hpp"
#include "qshape/core/rng.hpp"
#include "kernel_targets.hpp"

namespace qshape {
namespace {

constexpr double kEps = std::numeric_limits<float>::epsilon();  // 2^-23: one float ulp at 1
constexpr double kPi = std::numbers::pi;

// ASan + UBSan runs are about 5x slower: the long tests shrink there.
#if defined(__SANITIZE_ADDRESS__)
constexpr bool kSanitized = true;
#else
constexpr bool kSanitized = false;
#endif

// Random single steps per environment (at least): a million in Release
// (Pendulum: a million states; Acrobot: a third of a million states, each
// with every action), a quarter of that under the sanitizers.
constexpr std::size_t kSingleSteps = kSanitized ? std::size_t{1} << 18 : 1'000'000;
constexpr std::size_t kRound = 1 << 16;  // envs per batch stepped at once

// ---------------------------------------------------------------- fast math

// Spacing of the floats at the magnitude of y: the ulp of the float nearest y.
double float_ulp(double y) {
  const double a = std::fabs(y);
  if (a < std::numeric_limits<float>::min()) return std::ldexp(1.0, -149);
  int e;
  std::frexp(a, &e);  // a = f 2^e with f in [0.5, 1)
  return std::ldexp(1.0, e - 24);
}

struct UlpMax {
  double sin = 0, cos = 0;
  float sin_at = 0, cos_at = 0;
};

// Largest error, in ulps of the exact value (double libm), of the kernels'
// sin/cos over xs at the current target.
// 2 ulp; 2.5 on a target without fused multiply-adds (SSE4), whose float
// reduction rounds r up to four times (docs/kernels.md).
double ulp_bound(std::int64_t target) { return test::target_has_fma(target) ? 2.0 : 2.5; }

UlpMax max_ulp_error(const std::vector<float>& xs) {
  const std::size_t n = xs.size();
  std::vector<float> s(n), c(n);
  kernels::sincos_fast(xs.data(), s.data(), c.data(), n);
  UlpMax m;
  for (std::size_t i = 0; i < n; ++i) {
    const double want_s = std::sin(static_cast<double>(xs[i])), want_c = std::cos(static_cast<double>(xs[i]));
    const double es = std::fabs(s[i] - want_s) / float_ulp(want_s), ec = std::fabs(c[i] - want_c) / float_ulp(want_c);
    if (es > m.sin) m = {es, m.cos, xs[i], m.cos_at};
    if (ec > m.cos) m = {m.sin, ec, m.sin_at, xs[i]};
  }
  return m;
}

TEST(FastMath, SinCosWithinTheirUlpBoundOnADenseSweep) {
  // 2^22 evenly spaced points of [-1000, 1000], plus the floats nearest every
  // multiple of pi/2 there and four neighbours each side: where |r| of the
  // range reduction is smallest and its error would show.
  std::vector<float> xs;
  const std::size_t points = std::size_t{1} << 22;
  for (std::size_t k = 0; k < points; ++k)
    xs.push_back(static_cast<float>(-1000.0 + 2000.0 * static_cast<double>(k) / static_cast<double>(points - 1)));
  for (int k = -636; k <= 636; ++k) {
    float x = static_cast<float>(k * kPi / 2);
    for (int d = 0; d < 4; ++d) x = std::nextafter(x, -2000.0f);
    for (int d = 0; d < 9; ++d, x = std::nextafter(x, 2000.0f)) xs.push_back(x);
  }
  test::for_each_kernel_target([&](std::int64_t target) {
    const UlpMax m = max_ulp_error(xs);
    EXPECT_LE(m.sin, ulp_bound(target)) << "sin at x = " << m.sin_at;
    EXPECT_LE(m.cos, ulp_bound(target)) << "cos at x = " << m.cos_at;
  });
}

TEST(FastMath, SinCosWithinTheirUlpBoundOnRandomValues) {
  // 2^20 uniform values of [-1000, 1000] and 2^20 of log-uniform magnitude in
  // [1e-8, 1000] with a random sign (small arguments test relative accuracy).
  RandomStream rng(stream_key(1, 0, 100));
  std::vector<float> xs;
  for (int k = 0; k < (1 << 20); ++k) xs.push_back(static_cast<float>(rng.next_uniform(-1000, 1000)));
  for (int k = 0; k < (1 << 20); ++k) {
    const double magnitude = std::exp(rng.next_uniform(std::log(1e-8), std::log(1000.0)));
    xs.push_back(static_cast<float>(rng.next_unit() < 0.5 ? -magnitude : magnitude));
  }
  test::for_each_kernel_target([&](std::int64_t target) {
    const UlpMax m = max_ulp_error(xs);
    EXPECT_LE(m.sin, ulp_bound(target)) << "sin at x = " << m.sin_at;
    EXPECT_LE(m.cos, ulp_bound(target)) << "cos at x = " << m.cos_at;
  });
}

TEST(FastMath, SignedZerosAndNonFiniteValues) {
  test::for_each_kernel_target([](std::int64_t) {
    const std::vector<float> xs{0.0f, -0.0f, std::numeric_limits<float>::quiet_NaN(),
                                std::numeric_limits<float>::infinity(), -std::numeric_limits<float>::infinity()};
    std::vector<float> s(xs.size()), c(xs.size());
    kernels::sincos_fast(xs.data(), s.data(), c.data(), xs.size());
    EXPECT_EQ(std::bit_cast<std::uint32_t>(s[0]), std::bit_cast<std::uint32_t>(0.0f));
    EXPECT_EQ(std::bit_cast<std::uint32_t>(s[1]), std::bit_cast<std::uint32_t>(-0.0f));
    EXPECT_EQ(c[0], 1.0f);
    EXPECT_EQ(c[1], 1.0f);
    for (std::size_t i = 2; i < xs.size(); ++i) {
      EXPECT_TRUE(std::isnan(s[i])) << xs[i];
      EXPECT_TRUE(std::isnan(c[i])) << xs[i];
    }
  });
}

TEST(FastMath, EveryLoopTailGivesTheOneLaneResult) {
  // Lengths 0..67 from two start offsets cover the full vectors and the lane
  // by lane tail; lanes must equal a call on that one value bit for bit, and
  // nothing past the end may be written.
  constexpr float kGuard = 12345.0f;
  test::for_each_kernel_target([&](std::int64_t) {
    RandomStream rng(stream_key(2, 0, 100));
    for (std::size_t offset : {0, 1})
      for (std::size_t len = 0; len <= 67; ++len) {
        std::vector<float> x(offset + len), s(offset + len + 8, kGuard), c(offset + len + 8, kGuard);
        for (float& v : x) v = static_cast<float>(rng.next_uniform(-100, 100));
        kernels::sincos_fast(x.data() + offset, s.data() + offset, c.data() + offset, len);
        for (std::size_t i = offset; i < offset + len; ++i) {
          float want_s, want_c;
          kernels::sincos_fast(&x[i], &want_s, &want_c, 1);
          ASSERT_EQ(std::bit_cast<std::uint32_t>(s[i]), std::bit_cast<std::uint32_t>(want_s)) << len << " " << i;
          ASSERT_EQ(std::bit_cast<std::uint32_t>(c[i]), std::bit_cast<std::uint32_t>(want_c)) << len << " " << i;
        }
        for (std::size_t i = offset + len; i < offset + len + 8; ++i)
          ASSERT_TRUE(s[i] == kGuard && c[i] == kGuard) << len;
      }
  });
}

// ------------------------------------------------------- single-step kernels

PendulumView<float> view_of(PendulumBatch<float>& b) {
  return {b.th.data(), b.thdot.data(), &b.out, b.size(), b.seed()};
}
AcrobotView<float> view_of(AcrobotBatch<float>& b) {
  return {b.theta1.data(), b.theta2.data(), b.dtheta1.data(), b.dtheta2.data(), &b.out, b.size(), b.seed()};
}

// Worst ratio |got - want| / tolerance over a comparison, with the env that had it.
struct Worst {
  double ratio = 0;
  std::string where;
  void update(double got, double want, double tolerance, const std::string& what, std::size_t env) {
    const double r = std::fabs(got - want) / tolerance;
    if (!(r <= ratio)) {  // NaN counts as worst
      ratio = std::isnan(r) ? std::numeric_limits<double>::infinity() : r;
      std::ostringstream s;
      s << what << " of env " << env << ": got " << got << ", want " << want << ", tolerance " << tolerance;
      where = s.str();
    }
  }
};

// Pendulum tolerances. Fast and reference evaluate the same formulas in
// float, differently rounded (fused multiply-adds, sin within 2 ulp instead
// of 0.5, th - 2 pi rint(th / 2 pi) for angle_normalize). Each result is a
// handful of roundings of terms no larger than the state itself:
//   thdot' = clip(thdot + (15 sin th + 3 u) 0.05): terms <= |thdot| + 0.75 + 0.3,
//     three roundings and the sin error (2 ulp x 0.75): 4 eps (1 + |thdot|);
//   th' = th + 0.05 thdot': 4 eps (1 + |th|), the same form for the angle;
//   cos th', sin th': the angle's error passed on 1:1, plus 2 ulp: + 4 eps;
//   reward = -(n^2 + 0.1 thdot^2 + 0.001 u^2) with n = angle_normalize(th):
//     n is th minus a multiple of 2 pi, exact to 2 eps (|th| + pi), and
//     d(n^2) = 2 |n| dn <= 2 pi dn; the sum (<= 16.3) adds a few eps:
//     16 eps (4 + |th|).
// The double reference is exact at this scale, so the same bounds hold for it.
struct PendulumCase {
  std::vector<float> th, thdot, torque;
};

PendulumCase random_pendulum_case(std::size_t n, std::uint64_t key) {
  RandomStream rng(key);
  PendulumCase c;
  for (std::size_t i = 0; i < n; ++i) {
    c.th.push_back(static_cast<float>(rng.next_uniform(-20, 20)));
    c.thdot.push_back(static_cast<float>(rng.next_uniform(-8, 8)));
    c.torque.push_back(static_cast<float>(rng.next_uniform(-2.5, 2.5)));  // beyond +-2: clipping
  }
  return c;
}

template <class Real>
void set_pendulum_states(PendulumBatch<Real>& b, const PendulumCase& c) {
  for (std::size_t i = 0; i < b.size(); ++i) b.set_state(i, c.th[i], c.thdot[i]);
}

// Compares one stepped Pendulum batch with another, env by env.
template <class Real>
void compare_pendulum(const PendulumBatch<float>& fast, const PendulumBatch<Real>& want, const PendulumCase& c,
                      Worst& worst) {
  const std::size_t n = fast.size();
  for (std::size_t i = 0; i < n; ++i) {
    const double tol_th = 4 * kEps * (1 + std::fabs(c.th[i]));
    const double tol_thdot = 4 * kEps * (1 + std::fabs(c.thdot[i]));
    worst.update(fast.th[i], want.th[i], tol_th, "th", i);
    worst.update(fast.thdot[i], want.thdot[i], tol_thdot, "thdot", i);
    worst.update(fast.out.obs[i], want.out.obs[i], tol_th + 4 * kEps, "cos th", i);
    worst.update(fast.out.obs[n + i], want.out.obs[n + i], tol_th + 4 * kEps, "sin th", i);
    worst.update(fast.out.obs[2 * n + i], want.out.obs[2 * n + i], tol_thdot, "obs thdot", i);
    worst.update(fast.out.reward[i], want.out.reward[i], 16 * kEps * (4 + std::fabs(c.th[i])), "reward", i);
    worst.update(fast.out.episode_return[i], want.out.episode_return[i], 16 * kEps * (4 + std::fabs(c.th[i])),
                 "episode_return", i);
    EXPECT_EQ(fast.out.episode_step[i], 1);
    EXPECT_EQ(fast.out.terminated[i] | fast.out.truncated[i], 0);
  }
}

// A fast batch, its float twin and the double reference of one size, reused
// for many single steps (set_state starts every env afresh).
struct PendulumTrio {
  explicit PendulumTrio(std::size_t n) : fast(n, 1), twin(n, 1), ref(n, 1) {}
  PendulumBatch<float> fast, twin;
  PendulumBatch<double> ref;
};

// Steps the trio once from case c and compares the fast batch with both others.
void check_pendulum_step(PendulumTrio& b, const PendulumCase& c, Worst& vs_twin, Worst& vs_double) {
  const std::size_t n = b.fast.size();
  const PendulumParams p;
  set_pendulum_states(b.fast, c);
  set_pendulum_states(b.twin, c);
  set_pendulum_states(b.ref, c);
  b.fast.step(c.torque.data());
  kernels::pendulum_step_reference(view_of(b.twin), c.torque.data(), p, -p.max_torque, p.max_torque, 0, n);
  const std::vector<double> torque(c.torque.begin(), c.torque.end());
  b.ref.step(torque.data());
  compare_pendulum(b.fast, b.twin, c, vs_twin);
  compare_pendulum(b.fast, b.ref, c, vs_double);
}

TEST(EnvFast, PendulumMatchesBothReferencesOnAMillionRandomStates) {
  test::for_each_kernel_target([&](std::int64_t) {
    PendulumTrio trio(kRound);
    Worst vs_twin, vs_double;
    for (std::size_t r = 0; r * kRound < kSingleSteps; ++r)
      check_pendulum_step(trio, random_pendulum_case(kRound, stream_key(3, r, 100)), vs_twin, vs_double);
    EXPECT_LE(vs_twin.ratio, 1.0) << vs_twin.where;
    EXPECT_LE(vs_double.ratio, 1.0) << vs_double.where;
  });
}

TEST(EnvFast, PendulumMatchesTheTwinAtEveryTailLength) {
  test::for_each_kernel_target([&](std::int64_t) {
    for (std::size_t n : {1, 15, 16, 17, 63, 64, 65, 1000}) {
      PendulumTrio trio(n);
      Worst vs_twin, vs_double;
      check_pendulum_step(trio, random_pendulum_case(n, stream_key(4, n, 100)), vs_twin, vs_double);
      EXPECT_LE(vs_twin.ratio, 1.0) << "n = " << n << ": " << vs_twin.where;
      EXPECT_LE(vs_double.ratio, 1.0) << "n = " << n << ": " << vs_double.where;
    }
  });
}

// Acrobot tolerances. Float rounding errors inside one RK4 step are
// amplified by the step map's sensitivity to its inputs, and that grows
// steeply with the speed V = |dtheta1| + |dtheta2|: near rest a relative
// input change of 1e-7 moves the velocities by about 1e-6, at V near
// 40 rad/s (8 rad of motion within the 0.2 s step) by up to 0.03 rad/s. A
// fixed tolerance would be loose at rest or fail at speed, so the tolerance
// is measured with the states under test: the double reference steps every
// state once more from a start moved by one float rounding (each component
// by eps times its scale, 1 for angles and 1 + |dtheta| for velocities, with
// a random sign), and in every speed band of 2 rad/s the largest change of
// the angles and of the velocities is the band's sensitivity. The fast kernel and the float twin make roundings of
// that size in every intermediate value of the four derivative evaluations,
// so their errors against the double reference are of the order of that
// sensitivity (at most 1.4 times it over the million steps). Tolerance: four
// times the band's sensitivity, plus 16 eps (4 + V) for roundings that the
// dynamics do not amplify (a small band's sensitivity can be a few eps). The
// sin/cos observations are held to the angle tolerance plus 4 eps (their own
// 2 ulp), the velocity observations to the velocity tolerance. The same
// tolerance holds against the twin, which has errors of the same size.
constexpr double kSpeedBand = 2.0;  // rad/s
constexpr std::size_t kBands = 21;  // V <= 4 pi + 9 pi = 40.8 rad/s

std::size_t speed_band(double dtheta1, double dtheta2) {
  return std::min(kBands - 1, static_cast<std::size_t>((std::fabs(dtheta1) + std::fabs(dtheta2)) / kSpeedBand));
}

// Largest angle-like and velocity-like value seen in each speed band.
struct BandMax {
  std::array<double, kBands> angle{}, velocity{};
  void add(std::size_t band, double a, double v) {
    angle[band] = std::max(angle[band], std::isnan(a) ? std::numeric_limits<double>::infinity() : a);
    velocity[band] = std::max(velocity[band], std::isnan(v) ? std::numeric_limits<double>::infinity() : v);
  }
};

// Band 0's sensitivity over the million steps: 1.8 eps (angles), 5.6 eps (velocities).
constexpr double kRestSensitivity = 8 * kEps;

double floor_tolerance(std::size_t band) { return 16 * kEps * (4 + kSpeedBand * static_cast<double>(band + 1)); }
double angle_tolerance(const BandMax& sensitivity, std::size_t band) {
  return 4 * sensitivity.angle[band] + floor_tolerance(band);
}
double velocity_tolerance(const BandMax& sensitivity, std::size_t band) {
  return 4 * sensitivity.velocity[band] + floor_tolerance(band);
}

// Angles compared on the circle: two kernels may wrap an angle next to +-pi
// to opposite ends.
double angle_gap(double a, double b) { return std::fabs(std::remainder(a - b, 2 * kPi)); }

struct AcrobotCase {
  std::vector<float> theta1, theta2, dtheta1, dtheta2;
  std::vector<std::int32_t> action;
};

// `states` random states, each three times, once with each action.
AcrobotCase random_acrobot_case(std::size_t states, double max_vel_1, double max_vel_2, std::uint64_t key) {
  RandomStream rng(key);
  AcrobotCase c;
  for (std::size_t s = 0; s < states; ++s) {
    const auto t1 = static_cast<float>(rng.next_uniform(-kPi, kPi));
    const auto t2 = static_cast<float>(rng.next_uniform(-kPi, kPi));
    const auto w1 = static_cast<float>(rng.next_uniform(-max_vel_1, max_vel_1));
    const auto w2 = static_cast<float>(rng.next_uniform(-max_vel_2, max_vel_2));
    for (std::int32_t a = 0; a < 3; ++a) {
      c.theta1.push_back(t1);
      c.theta2.push_back(t2);
      c.dtheta1.push_back(w1);
      c.dtheta2.push_back(w2);
      c.action.push_back(a);
    }
  }
  return c;
}

// Value of env i's state column k after the step (final_state where the
// step ended the episode, since the env was then reset).
template <class Real>
double acrobot_state_after(const AcrobotBatch<Real>& b, std::size_t k, std::size_t i) {
  const Column<Real>* columns[4] = {&b.theta1, &b.theta2, &b.dtheta1, &b.dtheta2};
  const bool done = b.out.terminated[i] | b.out.truncated[i];
  return done ? b.out.final_state[k * b.size() + i] : (*columns[k])[i];
}

// A termination flag on which fast and a reference disagree: the env's speed
// band and the distance of the reference's -cos t1 - cos(t1 + t2) from 1.
struct FlagDisagreement {
  std::size_t band;
  double distance;
};

// Accumulated comparisons of the fast kernel with one reference.
struct AcrobotComparison {
  BandMax error;
  std::vector<FlagDisagreement> flags;
};

// Adds env-by-env errors of `fast` against `want` after one step from case c.
template <class Real>
void compare_acrobot(const AcrobotBatch<float>& fast, const AcrobotBatch<Real>& want, const AcrobotCase& c,
                     AcrobotComparison& cmp) {
  const std::size_t n = fast.size();
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t band = speed_band(c.dtheta1[i], c.dtheta2[i]);
    if (fast.out.terminated[i] != want.out.terminated[i]) {
      const double t1 = acrobot_state_after(want, 0, i), t2 = acrobot_state_after(want, 1, i);
      cmp.flags.push_back({band, std::fabs(-std::cos(t1) - std::cos(t1 + t2) - 1)});
      continue;
    }
    EXPECT_EQ(fast.out.truncated[i], 0);
    const bool done = fast.out.terminated[i];
    EXPECT_EQ(fast.out.reward[i], done ? 0.0f : -1.0f);
    const Real* obs_want = done ? want.out.final_obs.data() : want.out.obs.data();
    const float* obs_fast = done ? fast.out.final_obs.data() : fast.out.obs.data();
    double angle = std::max(angle_gap(acrobot_state_after(fast, 0, i), acrobot_state_after(want, 0, i)),
                            angle_gap(acrobot_state_after(fast, 1, i), acrobot_state_after(want, 1, i)));
    for (std::size_t k = 0; k < 4; ++k)
      angle = std::max(angle, std::fabs(double{obs_fast[k * n + i]} - double{obs_want[k * n + i]}) - 4 * kEps);
    double velocity = 0;
    for (std::size_t k = 2; k < 4; ++k)
      velocity = std::max(velocity, std::fabs(acrobot_state_after(fast, k, i) - acrobot_state_after(want, k, i)));
    for (std::size_t k = 4; k < 6; ++k)
      velocity = std::max(velocity, std::fabs(double{obs_fast[k * n + i]} - double{obs_want[k * n + i]}));
    cmp.error.add(band, angle, velocity);
  }
}

// The fast batch, its float twin, the double reference and the double
// reference started one rounding away, all of one size.
struct AcrobotQuad {
  explicit AcrobotQuad(std::size_t n) : fast(n, 1), twin(n, 1), ref(n, 1), moved(n, 1) {}
  AcrobotBatch<float> fast, twin;
  AcrobotBatch<double> ref, moved;
};

struct AcrobotRun {
  BandMax sensitivity;
  AcrobotComparison vs_twin, vs_double;
  std::size_t steps = 0, terminations = 0;
};

// Steps all four batches once from case c and accumulates sensitivity and errors.
void run_acrobot_step(AcrobotQuad& q, const AcrobotCase& c, std::uint64_t key, AcrobotRun& run) {
  const std::size_t n = q.fast.size();
  const AcrobotParams p;
  RandomStream rng(key);
  const auto moved = [&](double x, double scale) { return x + (rng.next_unit() < 0.5 ? -kEps : kEps) * scale; };
  for (std::size_t i = 0; i < n; ++i) {
    const double t1 = c.theta1[i], t2 = c.theta2[i], w1 = c.dtheta1[i], w2 = c.dtheta2[i];
    q.fast.set_state(i, t1, t2, w1, w2);
    q.twin.set_state(i, t1, t2, w1, w2);
    q.ref.set_state(i, t1, t2, w1, w2);
    q.moved.set_state(i, moved(t1, 1), moved(t2, 1), moved(w1, 1 + std::fabs(w1)), moved(w2, 1 + std::fabs(w2)));
  }
  q.fast.step(c.action.data());
  std::vector<float> torque;
  for (std::int32_t a : c.action) torque.push_back(static_cast<float>(a - 1));  // {-1, 0, +1}
  kernels::acrobot_step_reference(view_of(q.twin), torque.data(), p, 0, n);
  q.ref.step(c.action.data());
  q.moved.step(c.action.data());
  for (std::size_t i = 0; i < n; ++i) {
    run.terminations += q.ref.out.terminated[i];
    if (q.ref.out.terminated[i] | q.moved.out.terminated[i]) continue;
    run.sensitivity.add(
        speed_band(c.dtheta1[i], c.dtheta2[i]),
        std::max(angle_gap(q.ref.theta1[i], q.moved.theta1[i]), angle_gap(q.ref.theta2[i], q.moved.theta2[i])),
        std::max(std::fabs(q.ref.dtheta1[i] - q.moved.dtheta1[i]), std::fabs(q.ref.dtheta2[i] - q.moved.dtheta2[i])));
  }
  compare_acrobot(q.fast, q.twin, c, run.vs_twin);
  compare_acrobot(q.fast, q.ref, c, run.vs_double);
  run.steps += n;
}

// Errors within the band tolerances. Termination flags may differ only where
// the reference's -cos t1 - cos(t1 + t2) is within three angle tolerances of
// the threshold 1 (it moves by at most |d t1| + |d(t1 + t2)|), and rarely: a
// disagreement needs the kernels' actual errors (about 1e-6 rad below
// 20 rad/s) to straddle the threshold, so at most 1e-5 of the steps.
void expect_within_tolerance(const AcrobotRun& run, const AcrobotComparison& cmp, const char* what) {
  for (std::size_t b = 0; b < kBands; ++b) {
    EXPECT_LE(cmp.error.angle[b], angle_tolerance(run.sensitivity, b)) << what << ", angles, speed band " << b;
    EXPECT_LE(cmp.error.velocity[b], velocity_tolerance(run.sensitivity, b))
        << what << ", velocities, speed band " << b;
  }
  for (const FlagDisagreement& f : cmp.flags)
    EXPECT_LE(f.distance, 3 * angle_tolerance(run.sensitivity, f.band)) << what << ", speed band " << f.band;
  EXPECT_LE(static_cast<double>(cmp.flags.size()), 1e-5 * static_cast<double>(run.steps) + 3) << what;
}

TEST(EnvFast, AcrobotMatchesBothReferencesOnAMillionRandomStepsWithEveryAction) {
  test::for_each_kernel_target([&](std::int64_t) {
    const AcrobotParams p;
    const std::size_t states_per_round = kRound / 3;
    AcrobotQuad quad(3 * states_per_round);
    AcrobotRun run;
    for (std::size_t r = 0; 3 * r * states_per_round < kSingleSteps; ++r)
      run_acrobot_step(quad, random_acrobot_case(states_per_round, p.max_vel_1, p.max_vel_2, stream_key(5, r, 100)),
                       stream_key(5, r, 101), run);
    expect_within_tolerance(run, run.vs_twin, "vs twin");
    expect_within_tolerance(run, run.vs_double, "vs double");
    EXPECT_GT(run.terminations, run.steps / 100);  // the goal test was exercised
  });
}

TEST(EnvFast, AcrobotMatchesTheTwinAtEveryTailLength) {
  test::for_each_kernel_target([&](std::int64_t) {
    // Every batch size around the vector width, at speeds below 2 rad/s
    // (speed band 0, sensitivity below kRestSensitivity): lane coverage, not
    // accuracy, is the point here.
    for (std::size_t n : {1, 15, 16, 17, 63, 64, 65, 1000}) {
      AcrobotCase c = random_acrobot_case((n + 2) / 3, 1.0, 1.0, stream_key(6, n, 100));
      for (auto* column : {&c.theta1, &c.theta2, &c.dtheta1, &c.dtheta2}) column->resize(n);
      c.action.resize(n);
      AcrobotQuad quad(n);
      AcrobotRun run;
      run_acrobot_step(quad, c, stream_key(6, n, 101), run);
      const double tolerance = 4 * kRestSensitivity + floor_tolerance(0);
      EXPECT_LE(run.vs_twin.error.angle[0], tolerance) << "n = " << n;
      EXPECT_LE(run.vs_twin.error.velocity[0], tolerance) << "n = " << n;
      EXPECT_LE(run.vs_double.error.angle[0], tolerance) << "n = " << n;
      EXPECT_LE(run.vs_double.error.velocity[0], tolerance) << "n = " << n;
      EXPECT_TRUE(run.vs_twin.flags.empty()) << "n = " << n;
    }
  });
}

// ---------------------------------------------------- episode statistics

// Uniform random policy: env i's action at step t from draw t of stream
// (seed, i); Pendulum torques in [-2, 2), Acrobot indices in {0, 1, 2}.
constexpr std::uint64_t kPolicyDomain = 101;

template <class Real>
void random_actions(const PendulumBatch<Real>& b, std::uint64_t seed, std::uint64_t t, std::vector<Real>& actions) {
  actions.resize(b.size());
  for (std::size_t i = 0; i < b.size(); ++i)
    actions[i] = static_cast<Real>(uniform(stream_key(seed, i, kPolicyDomain), t, -2.0, 2.0));
}

template <class Real>
void random_actions(const AcrobotBatch<Real>& b, std::uint64_t seed, std::uint64_t t,
                    std::vector<std::int32_t>& actions) {
  actions.resize(b.size());
  for (std::size_t i = 0; i < b.size(); ++i)
    actions[i] = static_cast<std::int32_t>(((random_bits(stream_key(seed, i, kPolicyDomain), t) >> 32) * 3) >> 32);
}

struct MeanAndError {
  double mean = 0, standard_error = 0;
};

MeanAndError summarise(const std::vector<double>& x) {
  double sum = 0, sum2 = 0;
  for (double v : x) sum += v;
  const double mean = sum / static_cast<double>(x.size());
  for (double v : x) sum2 += (v - mean) * (v - mean);
  const double variance = sum2 / static_cast<double>(x.size() - 1);
  return {mean, std::sqrt(variance / static_cast<double>(x.size()))};
}

struct EpisodeStats {
  MeanAndError episode_return, length;
  std::size_t episodes = 0;
};

// Completed episodes of `steps` steps of a batch of n envs under the random
// policy of `seed` (the batch is seeded with it too).
template <class Batch, class Action>
EpisodeStats random_policy_episodes(std::size_t n, std::size_t steps, std::uint64_t seed) {
  Batch batch(n, seed);
  std::vector<Action> actions;
  std::vector<double> returns, lengths;
  for (std::size_t t = 0; t < steps; ++t) {
    random_actions(batch, seed, t, actions);
    batch.step(actions.data());
    for (std::size_t i = 0; i < n; ++i)
      if (batch.out.terminated[i] | batch.out.truncated[i]) {
        returns.push_back(batch.out.final_return[i]);
        lengths.push_back(batch.out.final_length[i]);
      }
  }
  return {summarise(returns), summarise(lengths), returns.size()};
}

// |a - b| < 4 standard errors of the difference of two independent means
// (the float and double runs use different seeds).
void expect_same_mean(const MeanAndError& a, const MeanAndError& b, const char* what) {
  const double se = std::hypot(a.standard_error, b.standard_error);
  EXPECT_LE(std::fabs(a.mean - b.mean), 4 * se)
      << what << ": " << a.mean << " +- " << a.standard_error << " vs " << b.mean << " +- " << b.standard_error;
}

// Random-policy runs: envs x steps, halved in both under the sanitizers.
constexpr std::size_t kStatsDivisor = kSanitized ? 2 : 1;

TEST(EnvFast, PendulumRandomPolicyEpisodesMatchTheDoubleReference) {
  const std::size_t envs = 2000 / kStatsDivisor, steps = 600 / kStatsDivisor;
  const auto fast = random_policy_episodes<PendulumBatch<float>, float>(envs, steps, 11);
  const auto ref = random_policy_episodes<PendulumBatch<double>, double>(envs, steps, 12);
  ASSERT_EQ(fast.episodes, envs * (steps / 200));
  ASSERT_EQ(ref.episodes, envs * (steps / 200));
  expect_same_mean(fast.episode_return, ref.episode_return, "return");
  EXPECT_EQ(fast.length.mean, 200);
  EXPECT_EQ(ref.length.mean, 200);
}

TEST(EnvFast, AcrobotRandomPolicyEpisodesMatchTheDoubleReference) {
  const std::size_t envs = 1000 / kStatsDivisor, steps = 1500 / kStatsDivisor;
  const auto fast = random_policy_episodes<AcrobotBatch<float>, std::int32_t>(envs, steps, 11);
  const auto ref = random_policy_episodes<AcrobotBatch<double>, std::int32_t>(envs, steps, 12);
  ASSERT_GE(fast.episodes, envs * (steps / 500));  // episodes last at most 500 steps
  ASSERT_GE(ref.episodes, envs * (steps / 500));
  expect_same_mean(fast.episode_return, ref.episode_return, "return");
  expect_same_mean(fast.length, ref.length, "length");
}

// -------------------------------------------- threads and batch splits

template <class Real>
std::vector<const Real*> state_columns(const PendulumBatch<Real>& b) {
  return {b.th.data(), b.thdot.data()};
}
template <class Real>
std::vector<const Real*> state_columns(const AcrobotBatch<Real>& b) {
  return {b.theta1.data(), b.theta2.data(), b.dtheta1.data(), b.dtheta2.data()};
}

template <class T>
std::uint64_t bits(T x) {
  if constexpr (sizeof(T) == 8)
    return std::bit_cast<std::uint64_t>(x);
  else if constexpr (sizeof(T) == 4)
    return std::bit_cast<std::uint32_t>(x);
  else
    return x;
}

// Every column value of env i, as bit patterns.
template <class Batch>
std::vector<std::uint64_t> env_record(const Batch& b, std::size_t i) {
  const std::size_t n = b.size(), obs_dim = Batch::kObsDim;
  const auto& o = b.out;
  std::vector<std::uint64_t> r;
  const auto states = state_columns(b);
  for (std::size_t k = 0; k < states.size(); ++k) {
    r.push_back(bits(states[k][i]));
    r.push_back(bits(o.final_state[k * n + i]));
  }
  for (std::size_t k = 0; k < obs_dim; ++k) {
    r.push_back(bits(o.obs[k * n + i]));
    r.push_back(bits(o.final_obs[k * n + i]));
  }
  for (std::uint64_t v :
       {bits(o.reward[i]), bits(o.terminated[i]), bits(o.truncated[i]), bits(o.episode_step[i]),
        bits(o.episode_return[i]), bits(o.final_return[i]), bits(o.final_length[i]), bits(o.rng_counter[i])})
    r.push_back(v);
  return r;
}

// Runs `steps` steps of a batch of n envs (seed 5, random policy of seed 6)
// whose episodes start 1 to 7 steps before the time limit, so that every env
// resets early on; returns the records of its first m envs.
template <class Batch, class Action>
std::vector<std::vector<std::uint64_t>> run_staggered(std::size_t n, std::size_t m, std::size_t steps) {
  Batch batch(n, 5);
  const int limit = batch.params().time_limit;
  for (std::size_t i = 0; i < n; ++i) batch.out.episode_step[i] = limit - 1 - static_cast<int>(i % 7);
  std::vector<Action> actions;
  for (std::size_t t = 0; t < steps; ++t) {
    random_actions(batch, 6, t, actions);
    batch.step(actions.data());
  }
  std::vector<std::vector<std::uint64_t>> records;
  for (std::size_t i = 0; i < m; ++i) records.push_back(env_record(batch, i));
  return records;
}

// Runs f with `threads` OpenMP threads.
template <class F>
auto with_threads(int threads, F f) {
  const int previous = omp_get_max_threads();
  omp_set_num_threads(threads);
  auto result = f();
  omp_set_num_threads(previous);
  return result;
}

template <class Batch>
class EnvSplit : public ::testing::Test {};
using AllBatches =
    ::testing::Types<PendulumBatch<float>, PendulumBatch<double>, AcrobotBatch<float>, AcrobotBatch<double>>;
TYPED_TEST_SUITE(EnvSplit, AllBatches);

template <class Batch>
using ActionOf =
    std::conditional_t<std::is_same_v<Batch, PendulumBatch<float>>, float,
                       std::conditional_t<std::is_same_v<Batch, PendulumBatch<double>>, double, std::int32_t>>;

TYPED_TEST(EnvSplit, OneAndTwoThreadsGiveBitIdenticalColumns) {
  test::for_each_kernel_target([&](std::int64_t) {
    constexpr std::size_t n = 20000;  // large enough for two chunks
    const auto one = with_threads(1, [] { return run_staggered<TypeParam, ActionOf<TypeParam>>(n, n, 8); });
    const auto two = with_threads(2, [] { return run_staggered<TypeParam, ActionOf<TypeParam>>(n, n, 8); });
    for (std::size_t i = 0; i < n; ++i) ASSERT_EQ(one[i], two[i]) << "env " << i;
    std::size_t finished = 0;
    for (const auto& r : one) finished += r[r.size() - 2] > 0;  // final_length: the env finished an episode
    EXPECT_EQ(finished, n);
  });
}

TYPED_TEST(EnvSplit, AnEnvDoesNotDependOnTheBatchSize) {
  test::for_each_kernel_target([&](std::int64_t) {
    constexpr std::size_t m = 37;
    const auto small = run_staggered<TypeParam, ActionOf<TypeParam>>(m, m, 8);
    for (std::size_t n : {std::size_t{1000}, std::size_t{20000}}) {
      const auto large = run_staggered<TypeParam, ActionOf<TypeParam>>(n, m, 8);
      for (std::size_t i = 0; i < m; ++i) ASSERT_EQ(small[i], large[i]) << "env " << i << " of " << n;
    }
  });
}

// The targets with fused multiply-adds run the same operations in the same
// order, so they step bit for bit alike; a target without them (SSE4) rounds
// differently and stays within the Pendulum tolerances of the best target.
TEST(EnvFast, TargetsWithFusedMultiplyAddsStepBitForBitAlike) {
  const std::vector<std::int64_t> targets = test::kernel_test_targets();
  hwy::SetSupportedTargetsForTest(targets.front());
  const auto pendulum = run_staggered<PendulumBatch<float>, float>(1000, 1000, 8);
  const auto acrobot = run_staggered<AcrobotBatch<float>, std::int32_t>(1000, 1000, 8);
  const PendulumCase c = random_pendulum_case(kRound, stream_key(7, 0, 100));
  PendulumTrio best(kRound);
  set_pendulum_states(best.fast, c);
  best.fast.step(c.torque.data());
  for (const std::int64_t target : targets) {
    hwy::SetSupportedTargetsForTest(target);
    SCOPED_TRACE(std::string("Highway target ") + hwy::TargetName(target));
    if (test::target_has_fma(target)) {
      EXPECT_EQ((run_staggered<PendulumBatch<float>, float>(1000, 1000, 8)), pendulum);
      EXPECT_EQ((run_staggered<AcrobotBatch<float>, std::int32_t>(1000, 1000, 8)), acrobot);
    } else {
      PendulumTrio other(kRound);
      set_pendulum_states(other.fast, c);
      other.fast.step(c.torque.data());
      Worst worst;
      compare_pendulum(other.fast, best.fast, c, worst);
      EXPECT_LE(worst.ratio, 2.0) << worst.where;  // both within 1 of the exact step
    }
  }
  hwy::SetSupportedTargetsForTest(0);
}

}  // namespace
}  // namespace qshape
