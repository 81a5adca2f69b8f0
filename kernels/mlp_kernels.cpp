// Fast MLP kernels: Eigen GEMM for the products (single-threaded, see
// EIGEN_DONT_PARALLELIZE in CMakeLists.txt), one packet pass for bias + ReLU.
#include "mlp_kernels.hpp"

namespace qshape::kernels {

template <class Scalar>
void dense_forward(MatrixRef<Scalar> y, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> x,
                   ConstVectorRef<Scalar> b, bool relu) {
  y.noalias() = w * x;
  // Bias and ReLU in one pass, column by column (a replicate() expression
  // would cost a modulo per coefficient and no vectorisation). max(y, 0) with
  // y first returns y when y is NaN (std::max and the packet max agree on
  // this), so NaN propagates like torch.relu.
  for (Eigen::Index j = 0; j < y.cols(); ++j) {
    if (relu) {
      y.col(j) = (y.col(j) + b).cwiseMax(Scalar(0));
    } else {
      y.col(j) += b;
    }
  }
}

template <class Scalar>
void dense_param_grad(MatrixRef<Scalar> dw, VectorRef<Scalar> db, ConstMatrixRef<Scalar> dy,
                      ConstMatrixRef<Scalar> x, bool accumulate) {
  if (accumulate) {
    dw.noalias() += dy * x.transpose();
    db.noalias() += dy.rowwise().sum();
  } else {
    dw.noalias() = dy * x.transpose();
    db.noalias() = dy.rowwise().sum();
  }
}

template <class Scalar>
void dense_input_grad(MatrixRef<Scalar> dx, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> dy) {
  dx.noalias() = w.transpose() * dy;
}

template <class Scalar>
void dense_input_grad_relu(MatrixRef<Scalar> dx, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> dy,
                           ConstMatrixRef<Scalar> x) {
  dx.noalias() = w.transpose() * dy;
  dx = (x.array() > Scalar(0)).select(dx, Scalar(0));
}

template <class Scalar>
void adam_update(Scalar* p, Scalar* m, Scalar* v, const Scalar* g, const AdamCoefficients& c, Eigen::Index n) {
  using Array = Eigen::Array<Scalar, Eigen::Dynamic, 1>;
  Eigen::Map<Array> pa(p, n), ma(m, n), va(v, n);
  Eigen::Map<const Array> ga(g, n);
  const auto beta1 = static_cast<Scalar>(c.beta1);
  const auto beta2 = static_cast<Scalar>(c.beta2);
  const auto one_minus_beta1 = static_cast<Scalar>(1.0 - c.beta1);
  const auto one_minus_beta2 = static_cast<Scalar>(1.0 - c.beta2);
  const auto eps = static_cast<Scalar>(c.eps);
  const auto neg_step = static_cast<Scalar>(-c.step_size);
  const auto bc2_sqrt = static_cast<Scalar>(c.bias_correction2_sqrt);
  ma = beta1 * ma + one_minus_beta1 * ga;
  va = beta2 * va + one_minus_beta2 * ga * ga;
  pa = pa + neg_step * ma / (va.sqrt() / bc2_sqrt + eps);
}

#define QSHAPE_INSTANTIATE_MLP_KERNELS(S)                                                                 \
  template void dense_forward<S>(MatrixRef<S>, ConstMatrixRef<S>, ConstMatrixRef<S>, ConstVectorRef<S>, \
                                 bool);                                                                 \
  template void dense_param_grad<S>(MatrixRef<S>, VectorRef<S>, ConstMatrixRef<S>, ConstMatrixRef<S>,   \
                                    bool);                                                              \
  template void dense_input_grad<S>(MatrixRef<S>, ConstMatrixRef<S>, ConstMatrixRef<S>);                \
  template void dense_input_grad_relu<S>(MatrixRef<S>, ConstMatrixRef<S>, ConstMatrixRef<S>,            \
                                         ConstMatrixRef<S>);                                            \
  template void adam_update<S>(S*, S*, S*, const S*, const AdamCoefficients&, Eigen::Index);

QSHAPE_INSTANTIATE_MLP_KERNELS(float)
QSHAPE_INSTANTIATE_MLP_KERNELS(double)
#undef QSHAPE_INSTANTIATE_MLP_KERNELS

}  // namespace qshape::kernels
