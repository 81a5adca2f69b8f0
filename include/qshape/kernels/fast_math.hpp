// Branch-free float sin and cos for the SIMD step kernels (vectorised inside `#pragma omp simd`; no table, branch
// or libm call): within 2 ulp for |x| <= 1000, usable up to |x| < 2^20, NaN for NaN and +-inf.
// Method and accuracy: docs/kernels.md.
#pragma once

#include <bit>
#include <cmath>
#include <cstdint>

namespace qshape::fast {

struct SinCos {
  float sin;
  float cos;
};

// a * b + c: fused (one rounding) where the target has FMA, two roundings
// otherwise. The choice is made at compile time, so the vectorised and the
// scalar code of one build round alike (implicit contraction could fuse a
// product in one and not the other).
template <class T>
inline T mul_add(T a, T b, T c) {
#if defined(__FMA__)
  return std::fma(a, b, c);
#else
  return a * b + c;
#endif
}

namespace detail {

inline constexpr float kTwoOverPi = 0x1.45f306p-1f;
inline constexpr float kRoundShift = 0x1.8p23f;           // 1.5 * 2^23: adding it rounds to an integer
inline constexpr float kPio2F1 = 0x1.921fb6p+0f;          // pi/2 to float
inline constexpr float kPio2F2 = -0x1.777a5cp-25f;        // pi/2 - kPio2F1, to float
inline constexpr float kPio2F3 = -0x1.ee59dap-50f;        // pi/2 - kPio2F1 - kPio2F2, to float
inline constexpr double kPio2Hi = 0x1.921fb544p+0;        // pi/2 to 33 bits
inline constexpr double kPio2Lo = 0x1.0b4611a626331p-34;  // pi/2 - kPio2Hi, to double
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

// r = a - j pi/2 for a >= 0 and j = the integer nearest a 2/pi (docs/kernels.md, step 3).
inline float reduce_quadrant(float a, float j) {
#if defined(__FMA__)
  return std::fma(-j, kPio2F3, std::fma(-j, kPio2F2, std::fma(-j, kPio2F1, a)));
#else
  const double jd = j;
  return static_cast<float>((static_cast<double>(a) - jd * kPio2Hi) - jd * kPio2Lo);
#endif
}

}  // namespace detail

// sin x and cos x, each within 2 ulp for |x| <= 1000 (one shared reduction).
// Every product that meets a sum is an explicit mul_add, so the result does
// not depend on the including file's -ffp-contract.
inline SinCos sincos(float x) {
  using namespace detail;
  const std::uint32_t sign = std::bit_cast<std::uint32_t>(x) & 0x80000000u;  // sin is odd, cos even
  const float a = std::fabs(x);
  const float shifted = mul_add(a, kTwoOverPi, kRoundShift);
  const float j = shifted - kRoundShift;
  const std::uint32_t q = std::bit_cast<std::uint32_t>(shifted);  // low bits: j mod 4
  const float r = reduce_quadrant(a, j);
  const float r2 = r * r;
  const float s = mul_add(r * r2, mul_add(mul_add(kSin3, r2, kSin2), r2, kSin1), r);
  const float c = mul_add(r2 * r2, mul_add(mul_add(kCos3, r2, kCos2), r2, kCos1), mul_add(-0.5f, r2, 1.0f));
  const std::uint32_t odd = 0u - (q & 1u);
  return {flip_sign(select_bits(odd, c, s), (q << 30) ^ sign), flip_sign(select_bits(odd, s, c), (q + 1u) << 30)};
}

// sin x within 2 ulp for |x| <= 1000.
inline float sin(float x) { return sincos(x).sin; }

// cos x within 2 ulp for |x| <= 1000.
inline float cos(float x) { return sincos(x).cos; }

}  // namespace qshape::fast
