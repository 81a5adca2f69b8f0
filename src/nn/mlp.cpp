#include "qshape/nn/mlp.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

#include "qshape/kernels/mlp_kernels.hpp"

namespace qshape {

namespace {

// A read-only (rows x cols) view with any column stride.
template <class Scalar>
using StridedConstMap =
    Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>, Eigen::Unaligned, Eigen::OuterStride<>>;

std::string format_sizes(const std::vector<Eigen::Index>& sizes) {
  std::ostringstream out;
  out << '{';
  for (std::size_t i = 0; i < sizes.size(); ++i) out << (i ? ", " : "") << sizes[i];
  out << '}';
  return out.str();
}

std::string format_shape(Eigen::Index rows, Eigen::Index cols) {
  return std::to_string(rows) + " x " + std::to_string(cols);
}

}  // namespace

template <class Scalar>
Mlp<Scalar>::Mlp(std::vector<Eigen::Index> sizes) : sizes_(std::move(sizes)) {
  if (sizes_.size() < 2) {
    throw std::invalid_argument("Mlp: need at least {input, output} layer sizes, got " + format_sizes(sizes_));
  }
  for (std::size_t i = 0; i < sizes_.size(); ++i) {
    if (sizes_[i] < 1) {
      throw std::invalid_argument("Mlp: layer size " + std::to_string(sizes_[i]) + " at position " +
                                  std::to_string(i) + " of " + format_sizes(sizes_) + " is not positive");
    }
  }
  Eigen::Index offset = 0;
  for (std::size_t l = 0; l + 1 < sizes_.size(); ++l) {
    const Eigen::Index in = sizes_[l];
    const Eigen::Index out = sizes_[l + 1];
    layers_.push_back(Layer{in, out, offset, offset + out * in});
    offset += out * in + out;
  }
  max_width_ = *std::max_element(sizes_.begin(), sizes_.end());
  params_ = Vector::Zero(offset);
  grads_ = Vector::Zero(offset);
  activation_offsets_.assign(sizes_.size(), 0);
}

template <class Scalar>
Mlp<Scalar>::Mlp(std::vector<Eigen::Index> sizes, RandomStream& rng) : Mlp(std::move(sizes)) {
  reset_parameters(rng);
}

template <class Scalar>
Mlp<Scalar>::Mlp(std::vector<Eigen::Index> sizes, const Eigen::Ref<const Vector>& parameters) : Mlp(std::move(sizes)) {
  if (parameters.size() != parameter_count())
    throw std::invalid_argument("Mlp: " + std::to_string(parameters.size()) + " parameters for an arena of " +
                                std::to_string(parameter_count()));
  params_ = parameters;
}

template <class Scalar>
void Mlp<Scalar>::reset_parameters(RandomStream& rng) {
  for (const Layer& ly : layers_) {
    // kaiming_uniform_(a = sqrt(5)) gives the weights the same bound as the bias.
    const double bound = 1.0 / std::sqrt(static_cast<double>(ly.in));
    const Eigen::Index end = ly.bias_offset + ly.out;
    for (Eigen::Index i = ly.weight_offset; i < end; ++i) {
      params_[i] = static_cast<Scalar>(rng.next_uniform(-bound, bound));
    }
  }
}

template <class Scalar>
Eigen::Index Mlp<Scalar>::embedding_size() const {
  if (sizes_.size() < 3) {
    throw std::logic_error("Mlp: net " + format_sizes(sizes_) + " has no hidden layer, so no embedding");
  }
  return sizes_[sizes_.size() - 2];
}

template <class Scalar>
const typename Mlp<Scalar>::Layer& Mlp<Scalar>::layer(int l) const {
  if (l < 0 || l >= num_layers()) {
    throw std::out_of_range("Mlp: layer " + std::to_string(l) + " out of range [0, " +
                            std::to_string(num_layers()) + ")");
  }
  return layers_[static_cast<std::size_t>(l)];
}

template <class Scalar>
typename Mlp<Scalar>::MatrixMap Mlp<Scalar>::weight(int l) {
  const Layer& ly = layer(l);
  return MatrixMap(params_.data() + ly.weight_offset, ly.out, ly.in);
}

template <class Scalar>
typename Mlp<Scalar>::ConstMatrixMap Mlp<Scalar>::weight(int l) const {
  const Layer& ly = layer(l);
  return ConstMatrixMap(params_.data() + ly.weight_offset, ly.out, ly.in);
}

template <class Scalar>
typename Mlp<Scalar>::VectorMap Mlp<Scalar>::bias(int l) {
  const Layer& ly = layer(l);
  return VectorMap(params_.data() + ly.bias_offset, ly.out);
}

template <class Scalar>
typename Mlp<Scalar>::ConstVectorMap Mlp<Scalar>::bias(int l) const {
  const Layer& ly = layer(l);
  return ConstVectorMap(params_.data() + ly.bias_offset, ly.out);
}

template <class Scalar>
typename Mlp<Scalar>::MatrixMap Mlp<Scalar>::weight_gradient(int l) {
  const Layer& ly = layer(l);
  return MatrixMap(grads_.data() + ly.weight_offset, ly.out, ly.in);
}

template <class Scalar>
typename Mlp<Scalar>::ConstMatrixMap Mlp<Scalar>::weight_gradient(int l) const {
  const Layer& ly = layer(l);
  return ConstMatrixMap(grads_.data() + ly.weight_offset, ly.out, ly.in);
}

template <class Scalar>
typename Mlp<Scalar>::VectorMap Mlp<Scalar>::bias_gradient(int l) {
  const Layer& ly = layer(l);
  return VectorMap(grads_.data() + ly.bias_offset, ly.out);
}

template <class Scalar>
typename Mlp<Scalar>::ConstVectorMap Mlp<Scalar>::bias_gradient(int l) const {
  const Layer& ly = layer(l);
  return ConstVectorMap(grads_.data() + ly.bias_offset, ly.out);
}

template <class Scalar>
void Mlp<Scalar>::check_input(const ConstMatrixRef& x) const {
  if (x.rows() != input_size() || x.cols() < 1) {
    throw std::invalid_argument("Mlp " + format_sizes(sizes_) + ": input is " + format_shape(x.rows(), x.cols()) +
                                ", expected " + std::to_string(input_size()) + " x B with B >= 1");
  }
}

template <class Scalar>
void Mlp<Scalar>::reserve(Eigen::Index batch) {
  if (batch <= capacity_) return;
  Eigen::Index offset = 0;
  for (std::size_t l = 0; l < sizes_.size(); ++l) {
    activation_offsets_[l] = offset;
    offset += sizes_[l] * batch;
  }
  delta_offset_ = offset;
  offset += 2 * max_width_ * batch;
  work_.resize(offset);
  capacity_ = batch;
}

template <class Scalar>
typename Mlp<Scalar>::MatrixMap Mlp<Scalar>::activation(int l) {
  const auto i = static_cast<std::size_t>(l);
  return MatrixMap(work_.data() + activation_offsets_[i], sizes_[i], batch_);
}

template <class Scalar>
typename Mlp<Scalar>::ConstMatrixMap Mlp<Scalar>::activation(int l) const {
  const auto i = static_cast<std::size_t>(l);
  return ConstMatrixMap(work_.data() + activation_offsets_[i], sizes_[i], batch_);
}

template <class Scalar>
typename Mlp<Scalar>::ConstMatrixMap Mlp<Scalar>::forward(const ConstMatrixRef& x) {
  check_input(x);
  reserve(x.cols());
  batch_ = x.cols();
  input_grad_offset_ = -1;
  // The input is a few rows high (observations, critic inputs), where an
  // Eigen block assignment runs scalar: copy it as one flat run if it is
  // contiguous, column by column otherwise.
  Scalar* in = work_.data() + activation_offsets_[0];
  const Eigen::Index rows = x.rows();
  if (x.outerStride() == rows) {
    std::copy_n(x.data(), rows * batch_, in);
  } else {
    for (Eigen::Index j = 0; j < batch_; ++j) std::copy_n(x.data() + j * x.outerStride(), rows, in + j * rows);
  }
  for (int l = 0; l < num_layers(); ++l) {
    kernels::dense_forward<Scalar>(activation(l + 1), weight(l), activation(l), bias(l), l + 1 < num_layers());
  }
  return output();
}

template <class Scalar>
typename Mlp<Scalar>::ConstMatrixMap Mlp<Scalar>::output() const {
  return activation(num_layers());
}

template <class Scalar>
typename Mlp<Scalar>::ConstMatrixMap Mlp<Scalar>::embedding() const {
  (void)embedding_size();  // throws without a hidden layer
  return activation(num_layers() - 1);
}

template <class Scalar>
void Mlp<Scalar>::backward(const ConstMatrixRef& d_output, const BackwardOptions& options) {
  if (batch_ == 0) throw std::logic_error("Mlp " + format_sizes(sizes_) + ": backward before any forward");
  if (d_output.rows() != output_size() || d_output.cols() != batch_) {
    throw std::invalid_argument("Mlp " + format_sizes(sizes_) + ": d_output is " +
                                format_shape(d_output.rows(), d_output.cols()) + ", expected " +
                                format_shape(output_size(), batch_) + " (the last forward's batch)");
  }
  // delta = dLoss/d(pre-activation) of the current layer; it starts as the
  // caller's d_output (the output layer is linear) and then alternates
  // between the ping and pong buffers.
  const Scalar* delta = d_output.data();
  Eigen::Index delta_stride = d_output.outerStride();
  Scalar* buffers[2] = {work_.data() + delta_offset_, work_.data() + delta_offset_ + max_width_ * capacity_};
  input_grad_offset_ = -1;
  for (int l = num_layers() - 1; l >= 0; --l) {
    const Layer& ly = layers_[static_cast<std::size_t>(l)];
    const StridedConstMap<Scalar> dy(delta, ly.out, batch_, Eigen::OuterStride<>(delta_stride));
    if (options.param_grads) {
      kernels::dense_param_grad<Scalar>(weight_gradient(l), bias_gradient(l), dy, activation(l),
                                        options.accumulate);
    }
    if (l == 0 && !options.input_grad) break;
    Scalar* next = buffers[l % 2];
    MatrixMap dx(next, ly.in, batch_);
    if (l > 0) {
      kernels::dense_input_grad_relu<Scalar>(dx, weight(l), dy, activation(l));
    } else {
      kernels::dense_input_grad<Scalar>(dx, weight(l), dy);
      input_grad_offset_ = next - work_.data();
    }
    delta = next;
    delta_stride = ly.in;
  }
}

template <class Scalar>
typename Mlp<Scalar>::ConstMatrixMap Mlp<Scalar>::input_gradient() const {
  if (input_grad_offset_ < 0) {
    throw std::logic_error("Mlp " + format_sizes(sizes_) +
                           ": no input gradient (run backward with input_grad after the last forward)");
  }
  return ConstMatrixMap(work_.data() + input_grad_offset_, input_size(), batch_);
}

template <class Scalar>
void Mlp<Scalar>::infer_impl(const ConstMatrixRef& x, MatrixRef out, MatrixRef* embedding,
                             MlpScratch<Scalar>& scratch) const {
  check_input(x);
  const Eigen::Index batch = x.cols();
  if (out.rows() != output_size() || out.cols() != batch) {
    throw std::invalid_argument("Mlp " + format_sizes(sizes_) + ": out is " + format_shape(out.rows(), out.cols()) +
                                ", expected " + format_shape(output_size(), batch));
  }
  if (embedding != nullptr && (embedding->rows() != embedding_size() || embedding->cols() != batch)) {
    throw std::invalid_argument("Mlp " + format_sizes(sizes_) + ": embedding is " +
                                format_shape(embedding->rows(), embedding->cols()) + ", expected " +
                                format_shape(embedding_size(), batch));
  }
  // Hidden layer l goes to half l % 2 of the scratch (max_width_ x batch
  // each), or to embedding if it is the last hidden layer and one is wanted.
  const Eigen::Index half = max_width_ * batch;
  if (scratch.buffer.size() < 2 * half) scratch.buffer.resize(2 * half);
  const int last = num_layers() - 1;
  const Scalar* input = x.data();
  Eigen::Index input_stride = x.outerStride();
  for (int l = 0; l <= last; ++l) {
    const Layer& ly = layers_[static_cast<std::size_t>(l)];
    const StridedConstMap<Scalar> layer_input(input, ly.in, batch, Eigen::OuterStride<>(input_stride));
    if (l == last) {
      kernels::dense_forward<Scalar>(out, weight(l), layer_input, bias(l), false);
      break;
    }
    MatrixRef y = (embedding != nullptr && l == last - 1)
                      ? *embedding
                      : MatrixRef(MatrixMap(scratch.buffer.data() + (l % 2) * half, ly.out, batch));
    kernels::dense_forward<Scalar>(y, weight(l), layer_input, bias(l), true);
    input = y.data();
    input_stride = y.outerStride();
  }
}

template <class Scalar>
void Mlp<Scalar>::infer(const ConstMatrixRef& x, MatrixRef out, MlpScratch<Scalar>& scratch) const {
  infer_impl(x, out, nullptr, scratch);
}

template <class Scalar>
void Mlp<Scalar>::infer(const ConstMatrixRef& x, MatrixRef out, MatrixRef embedding,
                        MlpScratch<Scalar>& scratch) const {
  infer_impl(x, out, &embedding, scratch);
}

template <class Scalar>
void hard_update(Mlp<Scalar>& target, const Mlp<Scalar>& online) {
  if (target.sizes() != online.sizes()) {
    throw std::invalid_argument("hard_update: target " + format_sizes(target.sizes()) + " and online " +
                                format_sizes(online.sizes()) + " differ in shape");
  }
  target.parameters() = online.parameters();
}

template <class Scalar>
void polyak_update(Mlp<Scalar>& target, const Mlp<Scalar>& online, double tau) {
  if (target.sizes() != online.sizes()) {
    throw std::invalid_argument("polyak_update: target " + format_sizes(target.sizes()) + " and online " +
                                format_sizes(online.sizes()) + " differ in shape");
  }
  if (!(tau >= 0.0 && tau <= 1.0)) {
    throw std::invalid_argument("polyak_update: tau " + std::to_string(tau) + " is outside [0, 1]");
  }
  // SB3: target.mul_(1 - tau).add_(online, alpha = tau), in one pass.
  const auto keep = static_cast<Scalar>(1.0 - tau);
  const auto take = static_cast<Scalar>(tau);
  auto t = target.parameters();
  t = keep * t + take * online.parameters();
}

// Eigen's packet tanh is also where GCC 12 warns falsely inside its AVX-512
// code (GCC bug 105593).
template <class Scalar>
void tanh_in_place(Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>> y) {
  const Eigen::Index rows = y.rows(), cols = y.cols(), ld = y.outerStride();
  Scalar* data = y.data();
  if (ld == rows) {  // contiguous: one flat loop (the same std::tanh per entry)
    const Eigen::Index size = rows * cols;
    for (Eigen::Index i = 0; i < size; ++i) data[i] = std::tanh(data[i]);
    return;
  }
  for (Eigen::Index j = 0; j < cols; ++j)
    for (Eigen::Index k = 0; k < rows; ++k) data[k + j * ld] = std::tanh(data[k + j * ld]);
}

template <class Scalar>
void infer_tanh(const Mlp<Scalar>& net, const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& x,
                Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>> y, MlpScratch<Scalar>& scratch) {
  net.infer(x, y, scratch);
  tanh_in_place<Scalar>(y);
}

template class Mlp<float>;
template class Mlp<double>;
template void hard_update<float>(Mlp<float>&, const Mlp<float>&);
template void hard_update<double>(Mlp<double>&, const Mlp<double>&);
template void polyak_update<float>(Mlp<float>&, const Mlp<float>&, double);
template void polyak_update<double>(Mlp<double>&, const Mlp<double>&, double);
template void tanh_in_place<float>(Eigen::Ref<Eigen::MatrixXf>);
template void tanh_in_place<double>(Eigen::Ref<Eigen::MatrixXd>);
template void infer_tanh<float>(const Mlp<float>&, const Eigen::Ref<const Eigen::MatrixXf>&, Eigen::Ref<Eigen::MatrixXf>,
                                MlpScratch<float>&);
template void infer_tanh<double>(const Mlp<double>&, const Eigen::Ref<const Eigen::MatrixXd>&,
                                 Eigen::Ref<Eigen::MatrixXd>, MlpScratch<double>&);

}  // namespace qshape
