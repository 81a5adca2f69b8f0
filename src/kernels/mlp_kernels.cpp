// Fast MLP kernels. Single precision takes the Google Highway kernels of
// mlp_simd.cpp (blocked register-tile GEMM with bias + ReLU or the
// ReLU-backward mask fused into the one store of each output tile, thin dot
// products, a one-pass Adam), dispatched at run time to the best target the
// CPU supports; this file keeps the Eigen glue. Double takes Eigen GEMM for
// the products (GEMV rows for thin layers; single-threaded, see
// EIGEN_DONT_PARALLELIZE in CMakeLists.txt), one packet pass for bias + ReLU.
#include "qshape/kernels/mlp_kernels.hpp"

#include <algorithm>
#include <type_traits>

#if defined(__SSE__)
#include <xmmintrin.h>
#endif

#include "mlp_simd.hpp"

namespace qshape::kernels {

namespace {

// Sets flush-to-zero and denormals-are-zero in MXCSR for its lifetime, then
// restores the caller's control bits and keeps the sticky exception flags
// raised meanwhile (no effect off x86).
class FlushDenormals {
 public:
#if defined(__SSE__)
  FlushDenormals() : saved_(_mm_getcsr()) { _mm_setcsr(saved_ | kFtz | kDaz); }
  ~FlushDenormals() { _mm_setcsr((_mm_getcsr() & kFlags) | (saved_ & ~kFlags)); }
#else
  FlushDenormals() = default;
#endif
  FlushDenormals(const FlushDenormals&) = delete;
  FlushDenormals& operator=(const FlushDenormals&) = delete;

#if defined(__SSE__)
 private:
  static constexpr unsigned kFtz = 0x8000;  // MXCSR bit 15
  static constexpr unsigned kDaz = 0x0040;  // MXCSR bit 6
  static constexpr unsigned kFlags = 0x003F;  // MXCSR bits 0-5: sticky exception flags
  unsigned saved_;
#endif
};

// Layers with at most this many outputs (a Q-value or critic head) take one
// GEMV per output row instead of a GEMM: a GEMM would fill at most 4 of the
// 48 rows of Eigen's micro-kernel and measures 2-4x slower.
constexpr Eigen::Index kThinRows = 4;

// ---------------------------------------------------------------- Eigen path

template <class Scalar>
void dense_forward_eigen(MatrixRef<Scalar> y, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> x,
                         ConstVectorRef<Scalar> b, bool relu) {
  if (w.rows() <= kThinRows) {
    for (Eigen::Index i = 0; i < w.rows(); ++i) y.row(i).noalias() = w.row(i) * x;
  } else {
    y.noalias() = w * x;
  }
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
void dense_param_grad_eigen(MatrixRef<Scalar> dw, VectorRef<Scalar> db, ConstMatrixRef<Scalar> dy,
                            ConstMatrixRef<Scalar> x, bool accumulate) {
  if (dy.rows() <= kThinRows) {
    for (Eigen::Index i = 0; i < dy.rows(); ++i) {
      if (accumulate) {
        dw.row(i).noalias() += dy.row(i) * x.transpose();
      } else {
        dw.row(i).noalias() = dy.row(i) * x.transpose();
      }
    }
  } else if (accumulate) {
    dw.noalias() += dy * x.transpose();
  } else {
    dw.noalias() = dy * x.transpose();
  }
  if (accumulate) {
    db.noalias() += dy.rowwise().sum();
  } else {
    db.noalias() = dy.rowwise().sum();
  }
}

template <class Scalar>
void dense_input_grad_eigen(MatrixRef<Scalar> dx, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> dy) {
  dx.noalias() = w.transpose() * dy;
}

template <class Scalar>
void dense_input_grad_relu_eigen(MatrixRef<Scalar> dx, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> dy,
                                 ConstMatrixRef<Scalar> x) {
  dx.noalias() = w.transpose() * dy;
  dx = (x.array() > Scalar(0)).select(dx, Scalar(0));
}

}  // namespace

template <class Scalar>
void dense_forward(MatrixRef<Scalar> y, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> x,
                   ConstVectorRef<Scalar> b, bool relu) {
  if constexpr (std::is_same_v<Scalar, float>) {
    simd::dense_forward(y.data(), y.outerStride(), w.data(), w.outerStride(), x.data(), x.outerStride(), b.data(),
                        w.rows(), w.cols(), x.cols(), relu);
  } else {
    dense_forward_eigen<Scalar>(y, w, x, b, relu);
  }
}

template <class Scalar>
void dense_param_grad(MatrixRef<Scalar> dw, VectorRef<Scalar> db, ConstMatrixRef<Scalar> dy,
                      ConstMatrixRef<Scalar> x, bool accumulate) {
  if constexpr (std::is_same_v<Scalar, float>) {
    simd::dense_param_grad(dw.data(), dw.outerStride(), db.data(), dy.data(), dy.outerStride(), x.data(),
                           x.outerStride(), dy.rows(), x.rows(), dy.cols(), accumulate);
  } else {
    dense_param_grad_eigen<Scalar>(dw, db, dy, x, accumulate);
  }
}

template <class Scalar>
void dense_input_grad(MatrixRef<Scalar> dx, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> dy) {
  if constexpr (std::is_same_v<Scalar, float>) {
    simd::dense_input_grad(dx.data(), dx.outerStride(), w.data(), w.outerStride(), dy.data(), dy.outerStride(),
                           nullptr, 0, w.rows(), w.cols(), dy.cols());
  } else {
    dense_input_grad_eigen<Scalar>(dx, w, dy);
  }
}

template <class Scalar>
void dense_input_grad_relu(MatrixRef<Scalar> dx, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> dy,
                           ConstMatrixRef<Scalar> x) {
  if constexpr (std::is_same_v<Scalar, float>) {
    simd::dense_input_grad(dx.data(), dx.outerStride(), w.data(), w.outerStride(), dy.data(), dy.outerStride(),
                           x.data(), x.outerStride(), w.rows(), w.cols(), dy.cols());
  } else {
    dense_input_grad_relu_eigen<Scalar>(dx, w, dy, x);
  }
}

template <class Scalar>
void adam_update(Scalar* p, Scalar* m, Scalar* v, const Scalar* g, const AdamCoefficients& c, Eigen::Index n) {
  const auto beta1 = static_cast<Scalar>(c.beta1);
  const auto beta2 = static_cast<Scalar>(c.beta2);
  const auto one_minus_beta1 = static_cast<Scalar>(1.0 - c.beta1);
  const auto one_minus_beta2 = static_cast<Scalar>(1.0 - c.beta2);
  const auto neg_step = static_cast<Scalar>(-c.step);
  const auto eps = static_cast<Scalar>(c.eps);
  const FlushDenormals flush;
  if constexpr (std::is_same_v<Scalar, float>) {
    simd::adam_update(p, m, v, g, {beta1, beta2, one_minus_beta1, one_minus_beta2, neg_step, eps}, n);
  } else {
    using Array = Eigen::Array<Scalar, Eigen::Dynamic, 1>;
    // Chunks of 512 keep the three passes over p, m, v, g inside L1.
    constexpr Eigen::Index kChunk = 512;
    for (Eigen::Index i = 0; i < n; i += kChunk) {
      const Eigen::Index len = std::min(kChunk, n - i);
      Eigen::Map<Array> pa(p + i, len), ma(m + i, len), va(v + i, len);
      const Eigen::Map<const Array> ga(g + i, len);
      ma = beta1 * ma + one_minus_beta1 * ga;
      va = beta2 * va + one_minus_beta2 * ga * ga;
      pa = pa + neg_step * ma / (va.sqrt() + eps);
    }
  }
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
