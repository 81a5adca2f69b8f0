// Multi-layer perceptron on Eigen: Linear layers, ReLU between them, linear
// output, with PyTorch nn.Linear semantics.
//
// Samples are columns: an input batch is (input_size x B), column-major, so
// each layer is one GEMM, y = W x + b. All parameters live in one contiguous
// arena, layer by layer in PyTorch's parameters() order [W_0, b_0, W_1, b_1,
// ...], each W (out x in) column-major; the gradients live in a second arena
// with the same layout. weight(l), bias(l) and their gradient twins are
// Eigen::Map views into the arenas, built on demand, so copying a net is a
// plain copy and never leaves a view dangling.
//
// The training forward keeps every layer's activation in a workspace owned
// by the net, sized for the largest batch seen so far: no allocation per call
// once that batch size has been seen. Per-net work is single-threaded and
// deterministic (see EIGEN_DONT_PARALLELIZE in CMakeLists.txt).
#pragma once

#include "qshape/core/eigen.hpp"
#include <cstdint>
#include <vector>

#include "qshape/core/rng.hpp"

namespace qshape {

// What backward computes. With param_grads, the gradient arena receives
// dLoss/dparams (overwritten, or added to it with accumulate); with
// input_grad, input_gradient() holds dLoss/dInput afterwards.
struct BackwardOptions {
  bool param_grads = true;
  bool accumulate = false;
  bool input_grad = false;
};

// Scratch memory for Mlp::infer: grows to 2 x widest hidden layer x batch and
// is reused by later calls. One scratch per thread.
template <class Scalar>
struct MlpScratch {
  Eigen::Matrix<Scalar, Eigen::Dynamic, 1> buffer;
};

template <class Scalar>
class Mlp {
 public:
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  using MatrixMap = Eigen::Map<Matrix>;
  using ConstMatrixMap = Eigen::Map<const Matrix>;
  using VectorMap = Eigen::Map<Vector>;
  using ConstVectorMap = Eigen::Map<const Vector>;
  using MatrixRef = Eigen::Ref<Matrix>;
  using ConstMatrixRef = Eigen::Ref<const Matrix>;

  // Net with layer sizes {input, hidden..., output} (at least two, all >= 1)
  // and all parameters zero; throws std::invalid_argument otherwise.
  explicit Mlp(std::vector<Eigen::Index> sizes);
  // Same, then reset_parameters(rng).
  Mlp(std::vector<Eigen::Index> sizes, RandomStream& rng);
  // Same, with this parameter arena (also any arena of that layout, e.g. an
  // optimiser moment, to rearrange or store it like weights); throws unless
  // its length is the arena's.
  Mlp(std::vector<Eigen::Index> sizes, const Eigen::Ref<const Vector>& parameters);

  // PyTorch nn.Linear init: every weight and bias of layer l uniform in
  // [-1/sqrt(in_l), 1/sqrt(in_l)), drawn from rng in arena order.
  void reset_parameters(RandomStream& rng);

  // Layer sizes {input, hidden..., output}.
  const std::vector<Eigen::Index>& sizes() const { return sizes_; }
  Eigen::Index input_size() const { return sizes_.front(); }
  Eigen::Index output_size() const { return sizes_.back(); }
  // Width of the last hidden layer; throws std::logic_error without hidden layers.
  Eigen::Index embedding_size() const;
  // Number of Linear layers (sizes().size() - 1).
  int num_layers() const { return static_cast<int>(layers_.size()); }
  // Length of the parameter (and gradient) arena.
  Eigen::Index parameter_count() const { return params_.size(); }

  // The parameter arena (parameter_count()).
  VectorMap parameters() { return VectorMap(params_.data(), params_.size()); }
  ConstVectorMap parameters() const { return ConstVectorMap(params_.data(), params_.size()); }
  // The gradient arena (parameter_count()), same layout as parameters().
  VectorMap gradients() { return VectorMap(grads_.data(), grads_.size()); }
  ConstVectorMap gradients() const { return ConstVectorMap(grads_.data(), grads_.size()); }
  // Sets every gradient to zero.
  void zero_gradients() { grads_.setZero(); }

  // W of layer l (out_l x in_l) and b of layer l (out_l); throws
  // std::out_of_range unless 0 <= l < num_layers().
  MatrixMap weight(int l);
  ConstMatrixMap weight(int l) const;
  VectorMap bias(int l);
  ConstVectorMap bias(int l) const;
  // dLoss/dW and dLoss/db of layer l, views into the gradient arena.
  MatrixMap weight_gradient(int l);
  ConstMatrixMap weight_gradient(int l) const;
  VectorMap bias_gradient(int l);
  ConstVectorMap bias_gradient(int l) const;

  // Training forward of x (input_size x B, B >= 1): returns the output
  // (output_size x B) and caches the activations for backward. The returned
  // view and embedding() live in the workspace and are valid until the next
  // forward; throws std::invalid_argument for an x of another shape.
  ConstMatrixMap forward(const ConstMatrixRef& x);
  // Output of the last forward (output_size x B).
  ConstMatrixMap output() const;
  // Last hidden layer after its ReLU in the last forward (embedding_size x B).
  ConstMatrixMap embedding() const;
  // Batch size of the last forward (0 before the first).
  Eigen::Index batch_size() const { return batch_; }
  // Largest batch the workspace holds without reallocating.
  Eigen::Index batch_capacity() const { return capacity_; }

  // Backward of the last forward given d_output = dLoss/dOutput
  // (output_size x B); see BackwardOptions. Throws std::logic_error before
  // any forward and std::invalid_argument for a d_output of another shape.
  void backward(const ConstMatrixRef& d_output, const BackwardOptions& options = {});
  // dLoss/dInput (input_size x B) of the last backward, valid until the next
  // forward or backward; throws std::logic_error unless the last backward
  // since the last forward ran with input_grad.
  ConstMatrixMap input_gradient() const;

  // Inference forward without cache: out (output_size x B) = net(x) for x
  // (input_size x B). Leaves the workspace untouched, so a const net can be
  // evaluated (target network, acting) from several threads, one scratch each.
  void infer(const ConstMatrixRef& x, MatrixRef out, MlpScratch<Scalar>& scratch) const;
  // Same, and also writes the last hidden layer after its ReLU into
  // embedding (embedding_size x B).
  void infer(const ConstMatrixRef& x, MatrixRef out, MatrixRef embedding, MlpScratch<Scalar>& scratch) const;

 private:
  struct Layer {
    Eigen::Index in;
    Eigen::Index out;
    Eigen::Index weight_offset;  // into the arenas; W is out x in, column-major
    Eigen::Index bias_offset;    // b is out
  };

  const Layer& layer(int l) const;
  void check_input(const ConstMatrixRef& x) const;
  void reserve(Eigen::Index batch);
  // Activation l of the last forward (sizes_[l] x batch_): 0 is the input,
  // num_layers() is the output, the others are hidden layers after ReLU.
  MatrixMap activation(int l);
  ConstMatrixMap activation(int l) const;
  void infer_impl(const ConstMatrixRef& x, MatrixRef out, MatrixRef* embedding, MlpScratch<Scalar>& scratch) const;

  std::vector<Eigen::Index> sizes_;  // num_layers() + 1
  std::vector<Layer> layers_;        // num_layers()
  Eigen::Index max_width_ = 0;       // widest entry of sizes_
  Vector params_;                    // parameter_count()
  Vector grads_;                     // parameter_count()

  // Workspace, capacity_ columns per row of every buffer:
  //   [activation 0 | ... | activation L | delta ping | delta pong]
  // activation l is sizes_[l] x capacity_ (column-major, so its first batch_
  // columns are contiguous); each delta buffer is max_width_ x capacity_.
  Vector work_;
  std::vector<Eigen::Index> activation_offsets_;  // num_layers() + 1, into work_
  Eigen::Index delta_offset_ = 0;                 // ping; pong follows at + max_width_ * capacity_
  Eigen::Index capacity_ = 0;
  Eigen::Index batch_ = 0;
  Eigen::Index input_grad_offset_ = -1;  // into work_, or -1 if the last backward did not compute it
};

// target <- online, parameter for parameter (one arena copy); throws
// std::invalid_argument if the layer sizes differ.
template <class Scalar>
void hard_update(Mlp<Scalar>& target, const Mlp<Scalar>& online);

// SB3 polyak_update: target <- (1 - tau) * target + tau * online over the
// parameter arena, tau in [0, 1]; throws std::invalid_argument if the layer
// sizes differ or tau is outside [0, 1].
template <class Scalar>
void polyak_update(Mlp<Scalar>& target, const Mlp<Scalar>& online, double tau);

// y <- tanh(y) entry by entry with std::tanh (Eigen's packet tanh is a
// coarser approximation).
template <class Scalar>
void tanh_in_place(Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>> y);

// y (outputs x B) = tanh(net(x)) for x (inputs x B): a tanh-squashed
// policy's actions in [-1, 1].
template <class Scalar>
void infer_tanh(const Mlp<Scalar>& net, const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& x,
                Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>> y, MlpScratch<Scalar>& scratch);

extern template class Mlp<float>;
extern template class Mlp<double>;
extern template void hard_update<float>(Mlp<float>&, const Mlp<float>&);
extern template void hard_update<double>(Mlp<double>&, const Mlp<double>&);
extern template void polyak_update<float>(Mlp<float>&, const Mlp<float>&, double);
extern template void polyak_update<double>(Mlp<double>&, const Mlp<double>&, double);
extern template void tanh_in_place<float>(Eigen::Ref<Eigen::MatrixXf>);
extern template void tanh_in_place<double>(Eigen::Ref<Eigen::MatrixXd>);
extern template void infer_tanh<float>(const Mlp<float>&, const Eigen::Ref<const Eigen::MatrixXf>&,
                                       Eigen::Ref<Eigen::MatrixXf>, MlpScratch<float>&);
extern template void infer_tanh<double>(const Mlp<double>&, const Eigen::Ref<const Eigen::MatrixXd>&,
                                        Eigen::Ref<Eigen::MatrixXd>, MlpScratch<double>&);

}  // namespace qshape
