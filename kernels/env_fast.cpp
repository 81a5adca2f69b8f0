// Placeholder until the SIMD kernels land: the fast entry points run the
// float reference twin.
#include "env_kernels.hpp"

namespace qshape::kernels {

void pendulum_step_fast(PendulumView<float> v, const float* torque, const PendulumParams& p, double torque_low,
                        double torque_high, std::size_t begin, std::size_t end) {
  pendulum_step_reference(v, torque, p, torque_low, torque_high, begin, end);
}

void acrobot_step_fast(AcrobotView<float> v, const float* torque, const AcrobotParams& p, std::size_t begin,
                       std::size_t end) {
  acrobot_step_reference(v, torque, p, begin, end);
}

}  // namespace qshape::kernels
