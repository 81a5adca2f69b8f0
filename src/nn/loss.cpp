#include "qshape/nn/loss.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace qshape {

namespace {

template <class Scalar>
using ConstMatrixRef = Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>;
template <class Scalar>
using MatrixRef = Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>;

std::string shape(Eigen::Index rows, Eigen::Index cols) { return std::to_string(rows) + " x " + std::to_string(cols); }

template <class Scalar>
void check_shapes(const char* name, const ConstMatrixRef<Scalar>& pred, const ConstMatrixRef<Scalar>& target,
                  const MatrixRef<Scalar>& grad) {
  const bool same = target.rows() == pred.rows() && target.cols() == pred.cols() && grad.rows() == pred.rows() &&
                    grad.cols() == pred.cols();
  if (!same || pred.size() == 0) {
    throw std::invalid_argument(std::string(name) + ": pred " + shape(pred.rows(), pred.cols()) + ", target " +
                                shape(target.rows(), target.cols()) + " and grad " + shape(grad.rows(), grad.cols()) +
                                " must share one non-empty shape");
  }
}

// Applies per(d, grad_entry) -> loss_entry to every entry, d = pred - target.
template <class Scalar, class PerEntry>
double reduce_mean(const ConstMatrixRef<Scalar>& pred, const ConstMatrixRef<Scalar>& target, MatrixRef<Scalar> grad,
                   PerEntry per) {
  double sum = 0.0;
  for (Eigen::Index j = 0; j < pred.cols(); ++j) {
    for (Eigen::Index i = 0; i < pred.rows(); ++i) sum += per(pred(i, j) - target(i, j), grad(i, j));
  }
  return sum / static_cast<double>(pred.size());
}

template <class Scalar>
double huber(const ConstMatrixRef<Scalar>& pred, const ConstMatrixRef<Scalar>& target, MatrixRef<Scalar> grad,
             double beta) {
  check_shapes<Scalar>("huber_loss", pred, target, grad);
  if (!(beta > 0.0)) throw std::invalid_argument("huber_loss: beta " + std::to_string(beta) + " must be > 0");
  const auto b = static_cast<Scalar>(beta);
  const auto norm = static_cast<Scalar>(1.0 / static_cast<double>(pred.size()));
  return reduce_mean<Scalar>(pred, target, grad, [b, norm](Scalar d, Scalar& g) {
    const Scalar z = std::abs(d);
    g = d < -b ? -norm : (d > b ? norm : norm * d / b);
    return z < b ? 0.5 * static_cast<double>(d) * static_cast<double>(d) / static_cast<double>(b)
                 : static_cast<double>(z) - 0.5 * static_cast<double>(b);
  });
}

template <class Scalar>
double mse(const ConstMatrixRef<Scalar>& pred, const ConstMatrixRef<Scalar>& target, MatrixRef<Scalar> grad) {
  check_shapes<Scalar>("mse_loss", pred, target, grad);
  const auto two_norm = static_cast<Scalar>(2.0 / static_cast<double>(pred.size()));
  return reduce_mean<Scalar>(pred, target, grad, [two_norm](Scalar d, Scalar& g) {
    g = two_norm * d;
    return static_cast<double>(d) * static_cast<double>(d);
  });
}

}  // namespace

double huber_loss(const Eigen::Ref<const Eigen::MatrixXf>& pred, const Eigen::Ref<const Eigen::MatrixXf>& target,
                  Eigen::Ref<Eigen::MatrixXf> grad, double beta) {
  return huber<float>(pred, target, grad, beta);
}

double huber_loss(const Eigen::Ref<const Eigen::MatrixXd>& pred, const Eigen::Ref<const Eigen::MatrixXd>& target,
                  Eigen::Ref<Eigen::MatrixXd> grad, double beta) {
  return huber<double>(pred, target, grad, beta);
}

double mse_loss(const Eigen::Ref<const Eigen::MatrixXf>& pred, const Eigen::Ref<const Eigen::MatrixXf>& target,
                Eigen::Ref<Eigen::MatrixXf> grad) {
  return mse<float>(pred, target, grad);
}

double mse_loss(const Eigen::Ref<const Eigen::MatrixXd>& pred, const Eigen::Ref<const Eigen::MatrixXd>& target,
                Eigen::Ref<Eigen::MatrixXd> grad) {
  return mse<double>(pred, target, grad);
}

}  // namespace qshape
