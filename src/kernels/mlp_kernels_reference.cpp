// Reference MLP kernels: plain scalar loops in the summation order stated in
// mlp_kernels.hpp (this file is compiled without fused multiply-add).
#include <cmath>

#include "qshape/kernels/mlp_kernels.hpp"

namespace qshape::kernels {

template <class Scalar>
void dense_forward_reference(MatrixRef<Scalar> y, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> x,
                             ConstVectorRef<Scalar> b, bool relu) {
  for (Eigen::Index j = 0; j < x.cols(); ++j) {
    for (Eigen::Index i = 0; i < w.rows(); ++i) {
      Scalar acc = 0;
      for (Eigen::Index k = 0; k < w.cols(); ++k) acc += w(i, k) * x(k, j);
      acc += b(i);
      y(i, j) = (relu && acc < Scalar(0)) ? Scalar(0) : acc;
    }
  }
}

template <class Scalar>
void dense_param_grad_reference(MatrixRef<Scalar> dw, VectorRef<Scalar> db, ConstMatrixRef<Scalar> dy,
                                ConstMatrixRef<Scalar> x, bool accumulate) {
  for (Eigen::Index i = 0; i < dy.rows(); ++i) {
    for (Eigen::Index k = 0; k < x.rows(); ++k) {
      Scalar acc = 0;
      for (Eigen::Index j = 0; j < dy.cols(); ++j) acc += dy(i, j) * x(k, j);
      dw(i, k) = accumulate ? dw(i, k) + acc : acc;
    }
    Scalar sum = 0;
    for (Eigen::Index j = 0; j < dy.cols(); ++j) sum += dy(i, j);
    db(i) = accumulate ? db(i) + sum : sum;
  }
}

template <class Scalar>
void dense_input_grad_reference(MatrixRef<Scalar> dx, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> dy) {
  for (Eigen::Index j = 0; j < dy.cols(); ++j) {
    for (Eigen::Index k = 0; k < w.cols(); ++k) {
      Scalar acc = 0;
      for (Eigen::Index i = 0; i < w.rows(); ++i) acc += w(i, k) * dy(i, j);
      dx(k, j) = acc;
    }
  }
}

template <class Scalar>
void dense_input_grad_relu_reference(MatrixRef<Scalar> dx, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> dy,
                                     ConstMatrixRef<Scalar> x) {
  dense_input_grad_reference<Scalar>(dx, w, dy);
  for (Eigen::Index j = 0; j < dx.cols(); ++j) {
    for (Eigen::Index k = 0; k < dx.rows(); ++k) {
      if (!(x(k, j) > Scalar(0))) dx(k, j) = 0;
    }
  }
}

template <class Scalar>
void adam_update_reference(Scalar* p, Scalar* m, Scalar* v, const Scalar* g, const AdamCoefficients& c,
                           Eigen::Index n) {
  const auto beta1 = static_cast<Scalar>(c.beta1);
  const auto beta2 = static_cast<Scalar>(c.beta2);
  const auto one_minus_beta1 = static_cast<Scalar>(1.0 - c.beta1);
  const auto one_minus_beta2 = static_cast<Scalar>(1.0 - c.beta2);
  const auto neg_step = static_cast<Scalar>(-c.step);
  const auto eps = static_cast<Scalar>(c.eps);
  for (Eigen::Index i = 0; i < n; ++i) {
    m[i] = beta1 * m[i] + one_minus_beta1 * g[i];
    v[i] = beta2 * v[i] + one_minus_beta2 * g[i] * g[i];
    p[i] = p[i] + neg_step * m[i] / (std::sqrt(v[i]) + eps);
  }
}

#define QSHAPE_INSTANTIATE_MLP_REFERENCE(S)                                                               \
  template void dense_forward_reference<S>(MatrixRef<S>, ConstMatrixRef<S>, ConstMatrixRef<S>,            \
                                           ConstVectorRef<S>, bool);                                     \
  template void dense_param_grad_reference<S>(MatrixRef<S>, VectorRef<S>, ConstMatrixRef<S>,              \
                                              ConstMatrixRef<S>, bool);                                  \
  template void dense_input_grad_reference<S>(MatrixRef<S>, ConstMatrixRef<S>, ConstMatrixRef<S>);        \
  template void dense_input_grad_relu_reference<S>(MatrixRef<S>, ConstMatrixRef<S>, ConstMatrixRef<S>,    \
                                                   ConstMatrixRef<S>);                                   \
  template void adam_update_reference<S>(S*, S*, S*, const S*, const AdamCoefficients&, Eigen::Index);

QSHAPE_INSTANTIATE_MLP_REFERENCE(float)
QSHAPE_INSTANTIATE_MLP_REFERENCE(double)
#undef QSHAPE_INSTANTIATE_MLP_REFERENCE

}  // namespace qshape::kernels
