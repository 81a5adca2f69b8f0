// A dense layer's forward, its two backward products and Adam, each fast kernel beside its plain reference twin
// (docs/kernels.md). Samples are columns, weights (out x in), column-major; outputs first, never aliasing inputs;
// callers name the scalar: dense_forward<float>(...).
#pragma once

#include "qshape/core/eigen.hpp"

namespace qshape::kernels {

// Eigen's default strides, spelled out: clang mangles a defaulted, dependent
// stride differently in different files, which breaks the link of these templates.
template <class Scalar>
using MatrixRef = Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>, 0, Eigen::OuterStride<>>;
template <class Scalar>
using ConstMatrixRef = Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>, 0, Eigen::OuterStride<>>;
template <class Scalar>
using VectorRef = Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>, 0, Eigen::InnerStride<1>>;
template <class Scalar>
using ConstVectorRef = Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>, 0, Eigen::InnerStride<1>>;

// y (out x B) = W (out x in) * x (in x B) + b (out), then ReLU if relu
// (NaN propagates through the ReLU).
template <class Scalar>
void dense_forward(MatrixRef<Scalar> y, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> x,
                   ConstVectorRef<Scalar> b, bool relu);
template <class Scalar>
void dense_forward_reference(MatrixRef<Scalar> y, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> x,
                             ConstVectorRef<Scalar> b, bool relu);

// dW (out x in) = dy (out x B) * x^T (B x in) and db (out) = row sums of dy;
// with accumulate, both are added to the existing values instead.
template <class Scalar>
void dense_param_grad(MatrixRef<Scalar> dw, VectorRef<Scalar> db, ConstMatrixRef<Scalar> dy,
                      ConstMatrixRef<Scalar> x, bool accumulate);
template <class Scalar>
void dense_param_grad_reference(MatrixRef<Scalar> dw, VectorRef<Scalar> db, ConstMatrixRef<Scalar> dy,
                                ConstMatrixRef<Scalar> x, bool accumulate);

// dx (in x B) = W^T (in x out) * dy (out x B).
template <class Scalar>
void dense_input_grad(MatrixRef<Scalar> dx, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> dy);
template <class Scalar>
void dense_input_grad_reference(MatrixRef<Scalar> dx, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> dy);

// As dense_input_grad, then the ReLU backward of the layer that produced x:
// entries where x (in x B, the layer input after its ReLU) is not > 0 are zeroed.
template <class Scalar>
void dense_input_grad_relu(MatrixRef<Scalar> dx, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> dy,
                           ConstMatrixRef<Scalar> x);
template <class Scalar>
void dense_input_grad_relu_reference(MatrixRef<Scalar> dx, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> dy,
                                     ConstMatrixRef<Scalar> x);

// Per-step Adam coefficients, computed in double by the optimiser from the
// step count t: step = lr * sqrt(1 - beta2^t) / (1 - beta1^t) and
// eps = eps_user * sqrt(1 - beta2^t).
struct AdamCoefficients {
  double beta1;
  double beta2;
  double step;
  double eps;
};

// One Adam update over n parameters, torch.optim.Adam's with the coefficients above:
// m = b1*m + (1-b1)*g; v = b2*v + (1-b2)*g*g; p = p + (-step) * m / (sqrt(v) + eps).
// The fast kernel flushes denormals to zero (MXCSR FTZ/DAZ, restored on return); the reference keeps IEEE
// denormals. Why both are exact enough: docs/kernels.md, "Adam".
template <class Scalar>
void adam_update(Scalar* p, Scalar* m, Scalar* v, const Scalar* g, const AdamCoefficients& c, Eigen::Index n);
template <class Scalar>
void adam_update_reference(Scalar* p, Scalar* m, Scalar* v, const Scalar* g, const AdamCoefficients& c,
                           Eigen::Index n);

}  // namespace qshape::kernels
