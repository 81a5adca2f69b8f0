#include "qshape/nn/adam.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "qshape/kernels/mlp_kernels.hpp"

namespace qshape {

namespace {

void check_learning_rate(double lr) {
  if (!(lr >= 0.0)) throw std::invalid_argument("Adam: learning rate " + std::to_string(lr) + " is negative");
}

void check_options(const AdamOptions& o) {
  check_learning_rate(o.lr);
  if (!(o.eps >= 0.0)) throw std::invalid_argument("Adam: eps " + std::to_string(o.eps) + " is negative");
  if (!(o.beta1 >= 0.0 && o.beta1 < 1.0)) {
    throw std::invalid_argument("Adam: beta1 " + std::to_string(o.beta1) + " is outside [0, 1)");
  }
  if (!(o.beta2 >= 0.0 && o.beta2 < 1.0)) {
    throw std::invalid_argument("Adam: beta2 " + std::to_string(o.beta2) + " is outside [0, 1)");
  }
}

template <class Scalar>
double clip_grad_norm_impl(Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> grads, double max_norm) {
  if (!(max_norm >= 0.0)) {
    throw std::invalid_argument("clip_grad_norm: max_norm " + std::to_string(max_norm) + " is negative or NaN");
  }
  // Sum of squares in chunks: vectorised float within a chunk, double across
  // chunks (a single double reduction would be latency-bound and scalar).
  constexpr Eigen::Index kChunk = 256;
  double sum = 0.0;
  for (Eigen::Index i = 0; i < grads.size(); i += kChunk) {
    sum += static_cast<double>(grads.segment(i, std::min(kChunk, grads.size() - i)).squaredNorm());
  }
  const double norm = std::sqrt(sum);
  const double coef = max_norm / (norm + 1e-6);
  if (coef < 1.0) grads *= static_cast<Scalar>(coef);
  return norm;
}

}  // namespace

template <class Scalar>
Adam<Scalar>::Adam(Eigen::Index parameter_count, const AdamOptions& options) : options_(options) {
  if (parameter_count < 0) {
    throw std::invalid_argument("Adam: parameter count " + std::to_string(parameter_count) + " is negative");
  }
  check_options(options_);
  m_ = Vector::Zero(parameter_count);
  v_ = Vector::Zero(parameter_count);
}

template <class Scalar>
void Adam<Scalar>::step(Eigen::Ref<Vector> params, const Eigen::Ref<const Vector>& grads) {
  if (params.size() != parameter_count() || grads.size() != parameter_count()) {
    throw std::invalid_argument("Adam: params has " + std::to_string(params.size()) + " and grads " +
                                std::to_string(grads.size()) + " entries, expected " +
                                std::to_string(parameter_count()));
  }
  ++t_;
  const auto t = static_cast<double>(t_);
  const double bias_correction1 = 1.0 - std::pow(options_.beta1, t);
  const double bias_correction2_sqrt = std::sqrt(1.0 - std::pow(options_.beta2, t));
  const kernels::AdamCoefficients c{options_.beta1, options_.beta2,
                                    options_.lr * bias_correction2_sqrt / bias_correction1,
                                    options_.eps * bias_correction2_sqrt};
  kernels::adam_update<Scalar>(params.data(), m_.data(), v_.data(), grads.data(), c, parameter_count());
}

template <class Scalar>
void Adam<Scalar>::set_learning_rate(double lr) {
  check_learning_rate(lr);
  options_.lr = lr;
}

template <class Scalar>
void Adam<Scalar>::set_state(const AdamState<Scalar>& state) {
  const auto& m = state.first_moment;
  const auto& v = state.second_moment;
  if (m.size() != parameter_count() || v.size() != parameter_count()) {
    throw std::invalid_argument("Adam: restored moments have " + std::to_string(m.size()) + " and " +
                                std::to_string(v.size()) + " entries, expected " + std::to_string(parameter_count()));
  }
  if (state.step_count < 0) {
    throw std::invalid_argument("Adam: restored step count " + std::to_string(state.step_count) + " is negative");
  }
  if (!m.allFinite() || !v.allFinite() || (v.array() < 0).any()) {
    throw std::invalid_argument("Adam: restored moments hold non-finite values or a negative second moment");
  }
  m_ = m;
  v_ = v;
  t_ = state.step_count;
}

template class Adam<float>;
template class Adam<double>;

double clip_grad_norm(Eigen::Ref<Eigen::VectorXf> grads, double max_norm) {
  return clip_grad_norm_impl<float>(grads, max_norm);
}

double clip_grad_norm(Eigen::Ref<Eigen::VectorXd> grads, double max_norm) {
  return clip_grad_norm_impl<double>(grads, max_norm);
}

}  // namespace qshape
