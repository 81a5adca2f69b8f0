// Branch-free float sin and cos for the SIMD step kernels.
//
// Plain C++ that GCC vectorises inside `#pragma omp simd` loops: no table, no
// branch, no libm call. Method (Cephes/SLEEF style):
//   1. Quadrant: j = nearest integer to x * 2/pi, by the 1.5 * 2^23 shift
//      trick; the low two bits of the shifted float's bit pattern are j mod 4.
//   2. Cody-Waite reduction r = x - j * pi/2 with pi/2 in three parts: x itself
//      (exact in double) and pi/2 = kPio2Hi + kPio2Lo (+ 3.5e-27). kPio2Hi has
//      33 significant bits, so j * kPio2Hi is exact for |j| < 2^20 and
//      x - j * kPio2Hi is exact (Sterbenz); the one rounding left is at
//      double precision. The subtraction runs in double because a float
//      reduction cannot be accurate near the zeros of sin: for |x| <= 1000 the
//      closest float to a multiple of pi/2 (x = 252.898209) leaves
//      |r| = 4.2e-9, whose float ulp is 4.4e-16, so pi/2 must be carried to
//      more than 60 bits with exact products -- beyond three float parts.
//      Two float-to-double widenings and one narrowing per call are the cost.
//   3. Minimax polynomials on [-pi/4, pi/4] (Cephes sinf/cosf coefficients),
//      evaluated in float: sin r = r + r^3 P(r^2), cos r = 1 - r^2/2 + r^4 Q(r^2).
//   4. Quadrant select with integer bit operations: odd j swaps the two
//      polynomials, bit 1 of j (sin) or of j + 1 (cos) flips the sign.
// Accuracy: at most 2 ulp against the correctly rounded result for
// |x| <= 1000 (tests/test_env_fast.cpp sweeps it), usable up to |x| < 2^20
// (about 1.6e6), where j * kPio2Hi stays exact. NaN and +-inf give NaN. The
// result does not depend on whether the compiler contracts a * b + c into a
// fused multiply-add: every product in step 2 is exact, and the polynomial
// error bound holds either way.
#pragma once

#include <bit>
#include <cstdint>

namespace qshape::fast {

struct SinCos {
  float sin;
  float cos;
};

namespace detail {

inline constexpr float kTwoOverPi = 0x1.45f306p-1f;
inline constexpr float kRoundShift = 0x1.8p23f;            // 1.5 * 2^23: adding it rounds to an integer
inline constexpr double kPio2Hi = 0x1.921fb544p+0;         // pi/2 to 33 bits
inline constexpr double kPio2Lo = 0x1.0b4611a626331p-34;   // pi/2 - kPio2Hi, to double
inline constexpr float kSin1 = -1.6666654611e-1f;
inline constexpr float kSin2 = 8.3321608736e-3f;
inline constexpr float kSin3 = -1.9515295891e-4f;
inline constexpr float kCos1 = 4.166664568298827e-2f;
inline constexpr float kCos2 = -1.388731625493765e-3f;
inline constexpr float kCos3 = 2.443315711809948e-5f;

// a where mask is all ones, b where it is zero (mask is 0 or 0xFFFFFFFF).
inline float select_bits(std::uint32_t mask, float a, float b) {
  return std::bit_cast<float>((std::bit_cast<std::uint32_t>(a) & mask) | (std::bit_cast<std::uint32_t>(b) & ~mask));
}

// x with its sign bit flipped where bit 31 of `sign` is set.
inline float flip_sign(float x, std::uint32_t sign) {
  return std::bit_cast<float>(std::bit_cast<std::uint32_t>(x) ^ (sign & 0x80000000u));
}

}  // namespace detail

// sin x and cos x, each within 2 ulp for |x| <= 1000 (one shared reduction).
inline SinCos sincos(float x) {
  using namespace detail;
  const float shifted = x * kTwoOverPi + kRoundShift;
  const float j = shifted - kRoundShift;
  const std::uint32_t q = std::bit_cast<std::uint32_t>(shifted);  // low bits: j mod 4
  const double jd = j;
  const float r = static_cast<float>((static_cast<double>(x) - jd * kPio2Hi) - jd * kPio2Lo);
  const float r2 = r * r;
  const float s = r + r * r2 * (kSin1 + r2 * (kSin2 + r2 * kSin3));
  const float c = 1.0f - 0.5f * r2 + r2 * r2 * (kCos1 + r2 * (kCos2 + r2 * kCos3));
  const std::uint32_t odd = 0u - (q & 1u);
  return {flip_sign(select_bits(odd, c, s), q << 30), flip_sign(select_bits(odd, s, c), (q + 1u) << 30)};
}

// sin x within 2 ulp for |x| <= 1000.
inline float sin(float x) { return sincos(x).sin; }

// cos x within 2 ulp for |x| <= 1000.
inline float cos(float x) { return sincos(x).cos; }

}  // namespace qshape::fast
