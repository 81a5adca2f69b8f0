// Regression losses with PyTorch semantics (reduction = "mean" over every
// entry). Each returns the loss value, accumulated in double over the entries
// in column-major order, and writes grad = dLoss/dpred (same shape as pred),
// ready for Mlp::backward. pred, target and grad must have one shape with at
// least one entry, else std::invalid_argument.
#pragma once

#include "qshape/core/eigen.hpp"

namespace qshape {

// torch.nn.functional.smooth_l1_loss(pred, target, beta=beta): per entry,
// with d = pred - target, 0.5 d^2 / beta if |d| < beta, else |d| - 0.5 beta;
// the gradient is d / beta inside and sign(d) outside, divided by the entry
// count. beta must be > 0 (std::invalid_argument otherwise).
double huber_loss(const Eigen::Ref<const Eigen::MatrixXf>& pred, const Eigen::Ref<const Eigen::MatrixXf>& target,
                  Eigen::Ref<Eigen::MatrixXf> grad, double beta = 1.0);
double huber_loss(const Eigen::Ref<const Eigen::MatrixXd>& pred, const Eigen::Ref<const Eigen::MatrixXd>& target,
                  Eigen::Ref<Eigen::MatrixXd> grad, double beta = 1.0);

// torch.nn.functional.mse_loss(pred, target): mean of d^2; gradient 2 d / count.
double mse_loss(const Eigen::Ref<const Eigen::MatrixXf>& pred, const Eigen::Ref<const Eigen::MatrixXf>& target,
                Eigen::Ref<Eigen::MatrixXf> grad);
double mse_loss(const Eigen::Ref<const Eigen::MatrixXd>& pred, const Eigen::Ref<const Eigen::MatrixXd>& target,
                Eigen::Ref<Eigen::MatrixXd> grad);

}  // namespace qshape
