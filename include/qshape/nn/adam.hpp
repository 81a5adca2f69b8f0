// The optimiser side of training, with PyTorch semantics: torch.optim.Adam
// (no weight decay, no amsgrad) and torch.nn.utils.clip_grad_norm_, both over
// one flat parameter/gradient arena (Mlp::parameters(), Mlp::gradients()).
#pragma once

#include "qshape/core/eigen.hpp"
#include <cstdint>

namespace qshape {

// torch.optim.Adam hyperparameters (its defaults).
struct AdamOptions {
  double lr = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
};

// What Adam carries between steps: the first moment m (torch's exp_avg) and
// second moment v (exp_avg_sq), each in the parameter arena's order, and the
// step count t (torch's state["step"]).
template <class Scalar>
struct AdamState {
  Eigen::Matrix<Scalar, Eigen::Dynamic, 1> first_moment;
  Eigen::Matrix<Scalar, Eigen::Dynamic, 1> second_moment;
  std::int64_t step_count = 0;
};

// Adam state for one arena: first and second moments (each one contiguous
// arena the length of the parameters) and the step count.
template <class Scalar>
class Adam {
 public:
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;

  // Zero moments for parameter_count (>= 0) parameters; throws
  // std::invalid_argument for a negative count, lr < 0, eps < 0 or a beta
  // outside [0, 1) (torch's checks).
  Adam(Eigen::Index parameter_count, const AdamOptions& options = {});

  // One step, t <- t + 1: m = b1 m + (1-b1) g; v = b2 v + (1-b2) g^2;
  // params -= lr * m_hat / (sqrt(v_hat) + eps) with m_hat = m / (1 - b1^t),
  // v_hat = v / (1 - b2^t) (bias corrections folded into two scalars, and
  // denormal moments flushed to zero: see adam_update in mlp_kernels.hpp).
  // Throws std::invalid_argument unless params and grads both have
  // parameter_count() entries.
  void step(Eigen::Ref<Vector> params, const Eigen::Ref<const Vector>& grads);

  // Length of the moment arenas.
  Eigen::Index parameter_count() const { return m_.size(); }
  // Steps taken so far (torch's state["step"]).
  std::int64_t step_count() const { return t_; }
  const AdamOptions& options() const { return options_; }
  // Changes the learning rate for later steps (SB3 schedules); throws
  // std::invalid_argument for lr < 0.
  void set_learning_rate(double lr);
  // First moment m (exp_avg) and second moment v (exp_avg_sq), parameter_count() each.
  const Vector& first_moment() const { return m_; }
  const Vector& second_moment() const { return v_; }
  AdamState<Scalar> state() const { return {m_, v_, t_}; }
  // Restores a saved state (a source's, or a checkpoint's); throws
  // std::invalid_argument if a moment has the wrong length, step_count < 0
  // or a moment is not finite (v must also be >= 0).
  void set_state(const AdamState<Scalar>& state);

 private:
  AdamOptions options_;
  Vector m_;  // parameter_count()
  Vector v_;  // parameter_count()
  std::int64_t t_ = 0;
};

// torch.nn.utils.clip_grad_norm_ over one arena: returns the total L2 norm of
// grads (squares summed in float over 256-entry chunks, in order, and the
// chunks in double) and, if max_norm / (norm + 1e-6) < 1, scales
// grads by that factor. Throws std::invalid_argument for max_norm < 0 or NaN.
double clip_grad_norm(Eigen::Ref<Eigen::VectorXf> grads, double max_norm);
double clip_grad_norm(Eigen::Ref<Eigen::VectorXd> grads, double max_norm);

extern template class Adam<float>;
extern template class Adam<double>;

}  // namespace qshape
