#include "qshape/core/rng.hpp"

#include <cmath>
#include <numbers>

namespace qshape {

double RandomStream::next_normal() {
  // 1 - u lies in (0, 1], so the logarithm is finite.
  const double u1 = 1.0 - next_unit();
  const double u2 = next_unit();
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
}

}  // namespace qshape
