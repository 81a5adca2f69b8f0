// Hot pieces of the MLP layer: one dense layer forward, its two backward
// products, and the Adam update, each as a fast kernel (mlp_kernels.cpp: for
// float on AVX-512, blocked register-tile micro-kernels with bias + ReLU or
// the ReLU-backward mask fused into the one store of each output tile, and a
// one-pass Adam; otherwise Eigen GEMM / packet expressions) beside its plain
// reference twin (scalar loops, no fused multiply-add,
// mlp_kernels_reference.cpp). Tests check one against the other, at sizes
// that run every loop tail and block boundary. The fast kernels sum in their
// own (fixed, thread-independent) order, so results agree with the
// reference to rounding, not bit for bit.
//
// Samples are columns: an activation is (features x batch), column-major; a
// weight matrix is (out x in), column-major; a bias is (out). Outputs come
// first, then inputs. Output buffers must not alias inputs. Callers name the
// scalar explicitly (dense_forward<float>(...)): Eigen maps do not deduce it.
//
// Reference summation order: every dot product over the inner index k runs
// k = 0, 1, ... in ascending order from 0, and the bias is added last; a bias
// gradient sums the batch columns j = 0, 1, ... in ascending order.
#pragma once

#include "qshape/core/eigen.hpp"

namespace qshape::kernels {

template <class Scalar>
using MatrixRef = Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>;
template <class Scalar>
using ConstMatrixRef = Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>;
template <class Scalar>
using VectorRef = Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>;
template <class Scalar>
using ConstVectorRef = Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>;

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

// One Adam update over n parameters:
// m = b1*m + (1-b1)*g; v = b2*v + (1-b2)*g*g; p = p + (-step) * m / (sqrt(v) + eps).
// With the coefficients above this is torch.optim.Adam's
// p -= lr * m_hat / (sqrt(v_hat) + eps_user), m_hat = m / (1 - b1^t),
// v_hat = v / (1 - b2^t), with both bias corrections folded into the scalars
// (as torch's own capturable variant does), which costs one division per
// parameter instead of two.
// The fast AVX-512 kernel divides as a multiplication by a Newton-refined
// reciprocal (within one ulp of the division; exact where the divisor is 0
// or infinite). The fast kernel runs with denormals flushed to zero (MXCSR FTZ/DAZ, restored
// on return): the moments of a unit that stopped receiving gradient decay
// through the denormal range, where x86 arithmetic is about 4x slower per
// element and makes Adam the dearest part of an update. A moment below
// 1.2e-38 moves a parameter by less than 1.2e-37 * lr / eps_user (1.2e-29 * lr
// for eps_user = 1e-8), so flushing it changes nothing unless |p| is itself
// that small; the reference keeps IEEE denormals.
template <class Scalar>
void adam_update(Scalar* p, Scalar* m, Scalar* v, const Scalar* g, const AdamCoefficients& c, Eigen::Index n);
template <class Scalar>
void adam_update_reference(Scalar* p, Scalar* m, Scalar* v, const Scalar* g, const AdamCoefficients& c,
                           Eigen::Index n);

}  // namespace qshape::kernels
