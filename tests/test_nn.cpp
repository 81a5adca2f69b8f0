// Tests of the neural-network layer: Mlp (include/qshape/nn/mlp.hpp), Adam and
// clip_grad_norm (adam.hpp), the losses (loss.hpp) and the MLP kernels
// against their reference twins (include/qshape/kernels/mlp_kernels.hpp).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#if defined(__SSE__)
#include <xmmintrin.h>
#endif

#include "qshape/kernels/mlp_kernels.hpp"
#include "qshape/nn/adam.hpp"
#include "qshape/nn/loss.hpp"
#include "qshape/nn/mlp.hpp"
#include "qshape/bench/nn_bench.hpp"
#include "qshape/core/rng.hpp"
#include "kernel_targets.hpp"

namespace {

using qshape::Mlp;
using Sizes = std::vector<Eigen::Index>;

template <class Scalar>
Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> random_matrix(Eigen::Index rows, Eigen::Index cols,
                                                                     std::uint64_t seed, double scale = 1.0) {
  qshape::RandomStream rng(qshape::stream_key(seed, 7));
  Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> m(rows, cols);
  for (Eigen::Index j = 0; j < cols; ++j) {
    for (Eigen::Index i = 0; i < rows; ++i) m(i, j) = static_cast<Scalar>(rng.next_uniform(-scale, scale));
  }
  return m;
}

template <class Scalar>
Mlp<Scalar> make_net(const Sizes& sizes, std::uint64_t seed) {
  qshape::RandomStream rng(qshape::stream_key(seed, 0));
  return Mlp<Scalar>(sizes, rng);
}

// Forward through the reference kernels; hidden (if given) receives the last
// hidden activation.
template <class Scalar>
Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> reference_forward(
    const Mlp<Scalar>& net, const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>& x,
    Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>* hidden = nullptr) {
  Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> a = x;
  for (int l = 0; l < net.num_layers(); ++l) {
    const bool relu = l + 1 < net.num_layers();
    Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> y(net.sizes()[l + 1], x.cols());
    qshape::kernels::dense_forward_reference<Scalar>(y, net.weight(l), a, net.bias(l), relu);
    if (relu && l + 2 == net.num_layers() && hidden != nullptr) *hidden = y;
    a = y;
  }
  return a;
}

// ---------------------------------------------------------------- shapes

TEST(Mlp, RejectsBadSizesWithTheOffendingValues) {
  EXPECT_THROW(Mlp<float>(Sizes{}), std::invalid_argument);
  EXPECT_THROW(Mlp<float>(Sizes{4}), std::invalid_argument);
  try {
    Mlp<float> net(Sizes{6, 0, 3});
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("{6, 0, 3}"), std::string::npos) << e.what();
  }
  EXPECT_THROW(Mlp<double>(Sizes{6, -2, 3}), std::invalid_argument);
}

TEST(Mlp, ArenaLayoutFollowsPytorchParameterOrder) {
  Mlp<float> net(Sizes{6, 5, 4, 3});
  EXPECT_EQ(net.num_layers(), 3);
  EXPECT_EQ(net.parameter_count(), 5 * 6 + 5 + 4 * 5 + 4 + 3 * 4 + 3);
  EXPECT_EQ(net.input_size(), 6);
  EXPECT_EQ(net.output_size(), 3);
  EXPECT_EQ(net.embedding_size(), 4);
  const float* base = net.parameters().data();
  EXPECT_EQ(net.weight(0).data(), base);
  EXPECT_EQ(net.bias(0).data(), base + 30);
  EXPECT_EQ(net.weight(1).data(), base + 35);
  EXPECT_EQ(net.bias(1).data(), base + 55);
  EXPECT_EQ(net.weight(2).data(), base + 59);
  EXPECT_EQ(net.bias(2).data(), base + 71);
  EXPECT_EQ(net.weight(2).rows(), 3);
  EXPECT_EQ(net.weight(2).cols(), 4);
  EXPECT_EQ(net.weight_gradient(1).data(), net.gradients().data() + 35);
  EXPECT_EQ(net.bias_gradient(2).data(), net.gradients().data() + 71);
  EXPECT_THROW(net.weight(3), std::out_of_range);
  EXPECT_THROW(net.bias(-1), std::out_of_range);
  EXPECT_THROW(Mlp<float>(Sizes{3, 2}).embedding_size(), std::logic_error);
}

TEST(Mlp, OutputRowsCanBeSelectedThroughTheLastLayerViews) {
  // "Direct" transfer to a subset of actions: keep output rows 0 and 2.
  const auto source = make_net<float>({4, 8, 3}, 1);
  Mlp<float> target(Sizes{4, 8, 2});
  for (int l = 0; l + 1 < source.num_layers(); ++l) {
    target.weight(l) = source.weight(l);
    target.bias(l) = source.bias(l);
  }
  const int last = source.num_layers() - 1;
  const int kept[] = {0, 2};
  for (int r = 0; r < 2; ++r) {
    target.weight(last).row(r) = source.weight(last).row(kept[r]);
    target.bias(last)(r) = source.bias(last)(kept[r]);
  }
  const Eigen::MatrixXf x = random_matrix<float>(4, 5, 2);
  Eigen::MatrixXf qs(3, 5), qt(2, 5);
  qshape::MlpScratch<float> scratch;
  source.infer(x, qs, scratch);
  target.infer(x, qt, scratch);
  EXPECT_EQ(qt.row(0), qs.row(0));
  EXPECT_EQ(qt.row(1), qs.row(2));
}

TEST(Mlp, CopiesOwnTheirArenas) {
  auto a = make_net<float>({3, 4, 2}, 3);
  Mlp<float> b = a;
  b.weight(0)(0, 0) += 1.0f;
  EXPECT_NE(a.weight(0)(0, 0), b.weight(0)(0, 0));
  EXPECT_NE(a.parameters().data(), b.parameters().data());
}

TEST(Mlp, EigenDoesNotThreadItsProducts) {
  // EIGEN_DONT_PARALLELIZE (CMakeLists.txt) keeps every net single-threaded
  // although the library links OpenMP.
  EXPECT_EQ(Eigen::nbThreads(), 1);
}

// ---------------------------------------------------------------- init

template <class Scalar>
void check_init_bounds() {
  const auto net = make_net<Scalar>({6, 256, 64, 3}, 11);
  for (int l = 0; l < net.num_layers(); ++l) {
    const auto bound = static_cast<Scalar>(1.0 / std::sqrt(static_cast<double>(net.sizes()[l])));
    const auto w = net.weight(l);
    const auto b = net.bias(l);
    EXPECT_LE(w.cwiseAbs().maxCoeff(), bound) << "layer " << l;
    EXPECT_LE(b.cwiseAbs().maxCoeff(), bound) << "layer " << l;
    // Uniform on the whole interval: the extremes come close to the bound,
    // both signs occur, and the values are not all equal.
    EXPECT_GT(w.maxCoeff(), Scalar(0.9) * bound);
    EXPECT_LT(w.minCoeff(), Scalar(-0.9) * bound);
    EXPECT_GT(b.maxCoeff(), Scalar(0));
    EXPECT_LT(b.minCoeff(), Scalar(0));
    EXPECT_NEAR(static_cast<double>(w.mean()), 0.0, 0.1 * static_cast<double>(bound));
  }
}

TEST(MlpInit, WeightsAndBiasesUniformWithinOneOverSqrtFanIn) {
  check_init_bounds<float>();
  check_init_bounds<double>();
}

TEST(MlpInit, DeterministicInTheSeed) {
  const auto a = make_net<float>({6, 64, 64, 3}, 5);
  const auto b = make_net<float>({6, 64, 64, 3}, 5);
  const auto c = make_net<float>({6, 64, 64, 3}, 6);
  EXPECT_EQ(a.parameters(), b.parameters());
  EXPECT_NE(a.parameters(), c.parameters());
  // Draws are consumed from the caller's stream: a second net differs.
  qshape::RandomStream rng(qshape::stream_key(5, 0));
  const Mlp<float> first(Sizes{6, 64, 64, 3}, rng);
  const Mlp<float> second(Sizes{6, 64, 64, 3}, rng);
  EXPECT_EQ(first.parameters(), a.parameters());
  EXPECT_NE(second.parameters(), a.parameters());
  EXPECT_EQ(rng.counter(), static_cast<std::uint64_t>(2 * a.parameter_count()));
}

TEST(MlpInit, ZeroWithoutAStream) {
  const Mlp<float> net(Sizes{3, 4, 2});
  EXPECT_EQ(net.parameters().cwiseAbs().maxCoeff(), 0.0f);
  EXPECT_EQ(net.gradients().cwiseAbs().maxCoeff(), 0.0f);
}

// ---------------------------------------------------------------- forward

template <class Scalar>
void check_forward_against_reference(const Sizes& sizes, Eigen::Index batch, double tol) {
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  auto net = make_net<Scalar>(sizes, 21);
  const Matrix x = random_matrix<Scalar>(sizes.front(), batch, 22);
  Matrix hidden;
  const Matrix expected = reference_forward(net, x, &hidden);
  const Matrix out = net.forward(x);
  ASSERT_EQ(out.rows(), sizes.back());
  ASSERT_EQ(out.cols(), batch);
  EXPECT_LE((out - expected).cwiseAbs().maxCoeff(), tol) << "batch " << batch;
  EXPECT_EQ(Matrix(net.output()), out);
  if (sizes.size() > 2) {
    EXPECT_LE((Matrix(net.embedding()) - hidden).cwiseAbs().maxCoeff(), tol);
  }
}

TEST(MlpForward, MatchesReferenceKernels) {
  qshape::test::for_each_kernel_target([&](std::int64_t) {
    for (const Eigen::Index batch : {1, 3, 7, 16, 33}) {
      check_forward_against_reference<double>({5, 8, 6, 3}, batch, 1e-12);
      check_forward_against_reference<float>({6, 64, 64, 3}, batch, 1e-5);
      check_forward_against_reference<float>({3, 2}, batch, 1e-6);
      check_forward_against_reference<float>({17, 31, 1}, batch, 1e-5);
    }
  });
}

TEST(MlpForward, EmbeddingIsTheLastHiddenActivationAfterRelu) {
  auto net = make_net<double>({4, 9, 7, 2}, 31);
  const Eigen::MatrixXd x = random_matrix<double>(4, 5, 32, 3.0);
  net.forward(x);
  // By hand: relu(W1 relu(W0 x + b0) + b1).
  const Eigen::MatrixXd h0 = ((net.weight(0) * x).colwise() + Eigen::VectorXd(net.bias(0))).cwiseMax(0.0);
  const Eigen::MatrixXd h1 = ((net.weight(1) * h0).colwise() + Eigen::VectorXd(net.bias(1))).cwiseMax(0.0);
  ASSERT_EQ(net.embedding().rows(), 7);
  EXPECT_LE((Eigen::MatrixXd(net.embedding()) - h1).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(net.embedding().minCoeff(), 0.0);  // some units are cut by the ReLU
  EXPECT_GT(net.embedding().maxCoeff(), 0.0);
}

TEST(MlpForward, InferMatchesForwardAndLeavesTheCacheAlone) {
  auto net = make_net<float>({6, 32, 16, 3}, 41);
  const Eigen::MatrixXf x = random_matrix<float>(6, 9, 42);
  const Eigen::MatrixXf other = random_matrix<float>(6, 4, 43);
  const Eigen::MatrixXf out = net.forward(x);
  const Eigen::MatrixXf emb = net.embedding();
  qshape::MlpScratch<float> scratch;
  Eigen::MatrixXf inferred(3, 9), inferred_emb(16, 9), small(3, 4);
  net.infer(x, inferred, scratch);
  EXPECT_EQ(inferred, out);
  net.infer(x, inferred, inferred_emb, scratch);
  EXPECT_EQ(inferred, out);
  EXPECT_EQ(inferred_emb, emb);
  net.infer(other, small, scratch);
  EXPECT_EQ(Eigen::MatrixXf(net.output()), out);  // cache untouched
  EXPECT_THROW(net.infer(x, small, scratch), std::invalid_argument);
  EXPECT_THROW(net.infer(other.topRows(5), small, scratch), std::invalid_argument);
}

TEST(MlpForward, WorkspaceGrowsOnlyWithTheBatch) {
  auto net = make_net<float>({3, 8, 2}, 51);
  EXPECT_EQ(net.batch_size(), 0);
  const Eigen::MatrixXf big = random_matrix<float>(3, 7, 52);
  const Eigen::MatrixXf small = big.leftCols(3);
  net.forward(big);
  EXPECT_EQ(net.batch_capacity(), 7);
  const float* where = net.output().data();
  const Eigen::MatrixXf out_small = net.forward(small);
  EXPECT_EQ(net.batch_size(), 3);
  EXPECT_EQ(net.batch_capacity(), 7);
  EXPECT_EQ(net.output().data(), where);
  EXPECT_LE((out_small - reference_forward(net, small)).cwiseAbs().maxCoeff(), 1e-6f);
  net.forward(random_matrix<float>(3, 12, 53));
  EXPECT_EQ(net.batch_capacity(), 12);
  EXPECT_THROW(net.forward(Eigen::MatrixXf(4, 2)), std::invalid_argument);
  EXPECT_THROW(net.forward(Eigen::MatrixXf(3, 0)), std::invalid_argument);
}

TEST(MlpForward, NanPropagatesThroughRelu) {
  qshape::test::for_each_kernel_target([&](std::int64_t) {
    auto net = make_net<float>({2, 4, 1}, 61);
    Eigen::MatrixXf x = Eigen::MatrixXf::Zero(2, 2);
    x(0, 1) = std::numeric_limits<float>::quiet_NaN();
    const Eigen::MatrixXf out = net.forward(x);
    EXPECT_FALSE(std::isnan(out(0, 0)));
    EXPECT_TRUE(std::isnan(out(0, 1)));
  });
}

// ---------------------------------------------------------------- gradients

// L = sum(R .* net(x)) for a fixed random R, evaluated without the cache.
double weighted_output(const Mlp<double>& net, const Eigen::MatrixXd& x, const Eigen::MatrixXd& r) {
  Eigen::MatrixXd out(net.output_size(), x.cols());
  qshape::MlpScratch<double> scratch;
  net.infer(x, out, scratch);
  return (out.array() * r.array()).sum();
}

void check_gradients_by_finite_differences(const Sizes& sizes, Eigen::Index batch) {
  SCOPED_TRACE("batch " + std::to_string(batch) + ", " + std::to_string(sizes.size()) + " sizes");
  auto net = make_net<double>(sizes, 71 + static_cast<std::uint64_t>(batch));
  Eigen::MatrixXd x = random_matrix<double>(sizes.front(), batch, 72, 2.0);
  const Eigen::MatrixXd r = random_matrix<double>(sizes.back(), batch, 73);
  net.forward(x);
  net.backward(r, {.input_grad = true});
  const Eigen::VectorXd analytic = net.gradients();
  const Eigen::MatrixXd analytic_input = net.input_gradient();
  const double h = 1e-6;
  for (Eigen::Index i = 0; i < net.parameter_count(); ++i) {
    const double saved = net.parameters()[i];
    net.parameters()[i] = saved + h;
    const double plus = weighted_output(net, x, r);
    net.parameters()[i] = saved - h;
    const double minus = weighted_output(net, x, r);
    net.parameters()[i] = saved;
    const double numeric = (plus - minus) / (2 * h);
    ASSERT_NEAR(analytic[i], numeric, 1e-7 * (1.0 + std::abs(numeric))) << "parameter " << i;
  }
  for (Eigen::Index j = 0; j < x.cols(); ++j) {
    for (Eigen::Index k = 0; k < x.rows(); ++k) {
      const double saved = x(k, j);
      x(k, j) = saved + h;
      const double plus = weighted_output(net, x, r);
      x(k, j) = saved - h;
      const double minus = weighted_output(net, x, r);
      x(k, j) = saved;
      const double numeric = (plus - minus) / (2 * h);
      ASSERT_NEAR(analytic_input(k, j), numeric, 1e-7 * (1.0 + std::abs(numeric))) << "input " << k << ", " << j;
    }
  }
  // Every layer's weights and biases received a non-trivial gradient.
  for (int l = 0; l < net.num_layers(); ++l) {
    EXPECT_GT(net.weight_gradient(l).cwiseAbs().maxCoeff(), 0.0) << "layer " << l;
    EXPECT_GT(net.bias_gradient(l).cwiseAbs().maxCoeff(), 0.0) << "layer " << l;
  }
}

TEST(MlpBackward, ParameterAndInputGradientsMatchFiniteDifferences) {
  for (const Eigen::Index batch : {1, 3, 7}) {
    check_gradients_by_finite_differences({3, 2}, batch);
    check_gradients_by_finite_differences({3, 5, 2}, batch);
    check_gradients_by_finite_differences({5, 8, 6, 3}, batch);
    check_gradients_by_finite_differences({2, 17, 4, 4}, batch);
  }
}

TEST(MlpBackward, HuberThroughTheNetMatchesFiniteDifferences) {
  auto net = make_net<double>({4, 6, 3}, 81);
  const Eigen::MatrixXd x = random_matrix<double>(4, 7, 82, 2.0);
  const Eigen::MatrixXd target = random_matrix<double>(3, 7, 83, 2.5);
  Eigen::MatrixXd grad(3, 7), out(3, 7), unused(3, 7);
  qshape::MlpScratch<double> scratch;
  const auto loss_at = [&] {
    net.infer(x, out, scratch);
    return qshape::huber_loss(out, target, unused);
  };
  qshape::huber_loss(net.forward(x), target, grad);
  net.backward(grad);
  const Eigen::VectorXd analytic = net.gradients();
  const double h = 1e-6;
  for (Eigen::Index i = 0; i < net.parameter_count(); ++i) {
    const double saved = net.parameters()[i];
    net.parameters()[i] = saved + h;
    const double plus = loss_at();
    net.parameters()[i] = saved - h;
    const double minus = loss_at();
    net.parameters()[i] = saved;
    ASSERT_NEAR(analytic[i], (plus - minus) / (2 * h), 1e-8) << "parameter " << i;
  }
}

TEST(MlpBackward, OptionsControlWhatIsComputed) {
  auto net = make_net<float>({3, 5, 2}, 91);
  const Eigen::MatrixXf x = random_matrix<float>(3, 4, 92);
  const Eigen::MatrixXf d = random_matrix<float>(2, 4, 93);
  EXPECT_THROW(net.backward(d), std::logic_error);
  net.forward(x);
  EXPECT_THROW(net.backward(Eigen::MatrixXf::Zero(2, 3)), std::invalid_argument);
  EXPECT_THROW(net.backward(Eigen::MatrixXf::Zero(3, 4)), std::invalid_argument);
  net.backward(d);
  const Eigen::VectorXf once = net.gradients();
  EXPECT_THROW(net.input_gradient(), std::logic_error);
  net.backward(d);
  EXPECT_EQ(Eigen::VectorXf(net.gradients()), once);  // overwritten, not added
  net.backward(d, {.accumulate = true});
  EXPECT_LE((net.gradients() - 2.0f * once).cwiseAbs().maxCoeff(), 1e-6f);
  // Input gradient only (actor update through a frozen critic).
  net.zero_gradients();
  net.backward(d, {.param_grads = false, .input_grad = true});
  EXPECT_EQ(net.gradients().cwiseAbs().maxCoeff(), 0.0f);
  const Eigen::MatrixXf dx = net.input_gradient();
  net.backward(d, {.input_grad = true});
  EXPECT_EQ(Eigen::MatrixXf(net.input_gradient()), dx);
  EXPECT_GT(dx.cwiseAbs().maxCoeff(), 0.0f);
  net.forward(x);
  EXPECT_THROW(net.input_gradient(), std::logic_error);  // a new forward invalidates it
}

// ---------------------------------------------------------------- kernels

// Fast kernels against their reference twins, at every kernel target, at
// lengths around the SIMD widths (16, 8 and 4 floats) so that every loop tail runs.
TEST(MlpKernels, FastMatchesReference) {
  qshape::test::for_each_kernel_target([&](std::int64_t) {
    for (const Eigen::Index out : {1, 3, 15, 16, 17, 33}) {
      for (const Eigen::Index in : {1, 6, 16, 31}) {
        for (const Eigen::Index batch : {1, 7, 16, 17}) {
          SCOPED_TRACE(std::to_string(out) + " x " + std::to_string(in) + " batch " + std::to_string(batch));
          const Eigen::MatrixXf w = random_matrix<float>(out, in, 101);
          const Eigen::VectorXf b = random_matrix<float>(out, 1, 102);
          const Eigen::MatrixXf x = random_matrix<float>(in, batch, 103).cwiseMax(0.0f);
          const Eigen::MatrixXf dy = random_matrix<float>(out, batch, 104);
          for (const bool relu : {false, true}) {
            Eigen::MatrixXf fast(out, batch), ref(out, batch);
            qshape::kernels::dense_forward<float>(fast, w, x, b, relu);
            qshape::kernels::dense_forward_reference<float>(ref, w, x, b, relu);
            EXPECT_LE((fast - ref).cwiseAbs().maxCoeff(), 1e-5f);
          }
          for (const bool accumulate : {false, true}) {
            Eigen::MatrixXf dw_fast = random_matrix<float>(out, in, 105), dw_ref = dw_fast;
            Eigen::VectorXf db_fast = random_matrix<float>(out, 1, 106), db_ref = db_fast;
            qshape::kernels::dense_param_grad<float>(dw_fast, db_fast, dy, x, accumulate);
            qshape::kernels::dense_param_grad_reference<float>(dw_ref, db_ref, dy, x, accumulate);
            EXPECT_LE((dw_fast - dw_ref).cwiseAbs().maxCoeff(), 1e-5f);
            EXPECT_LE((db_fast - db_ref).cwiseAbs().maxCoeff(), 1e-5f);
          }
          Eigen::MatrixXf dx_fast(in, batch), dx_ref(in, batch);
          qshape::kernels::dense_input_grad<float>(dx_fast, w, dy);
          qshape::kernels::dense_input_grad_reference<float>(dx_ref, w, dy);
          EXPECT_LE((dx_fast - dx_ref).cwiseAbs().maxCoeff(), 1e-5f);
          qshape::kernels::dense_input_grad_relu<float>(dx_fast, w, dy, x);
          qshape::kernels::dense_input_grad_relu_reference<float>(dx_ref, w, dy, x);
          EXPECT_LE((dx_fast - dx_ref).cwiseAbs().maxCoeff(), 1e-5f);
          EXPECT_EQ(((x.array() <= 0.0f) && (dx_fast.array() != 0.0f)).count(), 0);
        }
      }
    }
  });
}

// The same at the sizes of the blocked path: more rows than one micro-tile
// (64 at AVX-512, 16 at AVX2, 8 at SSE4) with every vector tail, inner lengths beyond one block of
// 256 (257, 300, 400: partial sums are stored and reloaded), odd block
// lengths (the tail of the unrolled inner loop), column counts with every
// tail of the 6-column tile and of the thin kernels, and operands
// that are blocks of larger matrices (leading dimension > rows); products of 512 rows and more pack both
// operands, B in blocks of 1024 columns (513 x 37 at batch 1030, and the input gradient of 520 inputs);
// an unpacked A (leading dimension a multiple of 16: 75 + 5, 139 + 5) copies its ragged last row tile alone.
TEST(MlpKernels, BlockedFastMatchesReferenceAtLargeAndOddSizes) {
  qshape::test::for_each_kernel_target([&](std::int64_t) {
    struct Shape {
      Eigen::Index out, in, batch;
    };
    const std::vector<Shape> shapes = {{64, 64, 100}, {65, 129, 7},  {300, 400, 13}, {127, 3, 257},
                                       {4, 300, 11},  {2, 17, 130},  {1, 64, 101},   {81, 255, 6},
                                       {48, 1, 5},    {400, 300, 31}, {3, 256, 128},  {193, 6, 23},
                                       {513, 37, 1030}, {7, 520, 19}, {75, 40, 5},  {139, 9, 13}};
    for (const auto& s : shapes) {
      SCOPED_TRACE(std::to_string(s.out) + " x " + std::to_string(s.in) + " batch " + std::to_string(s.batch));
      const Eigen::MatrixXf w_big = random_matrix<float>(s.out + 5, s.in + 2, 121);
      const Eigen::MatrixXf x_big = random_matrix<float>(s.in + 3, s.batch + 1, 122);
      const Eigen::MatrixXf dy_big = random_matrix<float>(s.out + 7, s.batch, 123);
      const Eigen::VectorXf b = random_matrix<float>(s.out, 1, 124);
      const auto w = w_big.block(2, 1, s.out, s.in);
      const Eigen::MatrixXf x_relu = x_big.cwiseMax(0.0f);
      const auto x = x_relu.block(1, 0, s.in, s.batch);
      const auto dy = dy_big.block(3, 0, s.out, s.batch);
      const float tol = 1e-5f + 4e-6f * static_cast<float>(std::max({s.in, s.out, s.batch}));
      for (const bool relu : {false, true}) {
        Eigen::MatrixXf fast_big = Eigen::MatrixXf::Constant(s.out + 2, s.batch, 7.0f), ref(s.out, s.batch);
        qshape::kernels::dense_forward<float>(fast_big.topRows(s.out), w, x, b, relu);
        qshape::kernels::dense_forward_reference<float>(ref, w, x, b, relu);
        EXPECT_LE((fast_big.topRows(s.out) - ref).cwiseAbs().maxCoeff(), tol);
        EXPECT_TRUE((fast_big.bottomRows(2).array() == 7.0f).all());  // nothing written past the block
      }
      for (const bool accumulate : {false, true}) {
        Eigen::MatrixXf dw_fast = random_matrix<float>(s.out, s.in, 125), dw_ref = dw_fast;
        Eigen::VectorXf db_fast = random_matrix<float>(s.out, 1, 126), db_ref = db_fast;
        qshape::kernels::dense_param_grad<float>(dw_fast, db_fast, dy, x, accumulate);
        qshape::kernels::dense_param_grad_reference<float>(dw_ref, db_ref, dy, x, accumulate);
        EXPECT_LE((dw_fast - dw_ref).cwiseAbs().maxCoeff(), tol);
        EXPECT_LE((db_fast - db_ref).cwiseAbs().maxCoeff(), tol);
      }
      Eigen::MatrixXf dx_fast(s.in, s.batch), dx_ref(s.in, s.batch);
      qshape::kernels::dense_input_grad<float>(dx_fast, w, dy);
      qshape::kernels::dense_input_grad_reference<float>(dx_ref, w, dy);
      EXPECT_LE((dx_fast - dx_ref).cwiseAbs().maxCoeff(), tol);
      qshape::kernels::dense_input_grad_relu<float>(dx_fast, w, dy, x);
      qshape::kernels::dense_input_grad_relu_reference<float>(dx_ref, w, dy, x);
      EXPECT_LE((dx_fast - dx_ref).cwiseAbs().maxCoeff(), tol);
      EXPECT_EQ(((x.array() <= 0.0f) && (dx_fast.array() != 0.0f)).count(), 0);
    }
  });
}

// A sample's outputs (forward, input gradient) are bit-identical whatever the batch around it and its place
// in it, and an output row's whatever the rows around it: each output is one fixed chain of sums.
TEST(MlpKernels, OutputsDoNotDependOnTheBatchOrTheOtherRows) {
  qshape::test::for_each_kernel_target([&](std::int64_t) {
    const std::vector<std::pair<Eigen::Index, Eigen::Index>> shapes = {{3, 64},    {64, 6},  {70, 257},
                                                                       {300, 400}, {600, 33}, {20, 530}};
    for (const auto& [out, in] : shapes) {
      SCOPED_TRACE(std::to_string(out) + " x " + std::to_string(in));
      const Eigen::Index batch = 37;
      const Eigen::MatrixXf w = random_matrix<float>(out, in, 131);
      const Eigen::VectorXf b = random_matrix<float>(out, 1, 132);
      const Eigen::MatrixXf x = random_matrix<float>(in, batch, 133);
      const Eigen::MatrixXf dy = random_matrix<float>(out, batch, 134);
      Eigen::MatrixXf y(out, batch), dx(in, batch);
      qshape::kernels::dense_forward<float>(y, w, x, b, true);
      qshape::kernels::dense_input_grad<float>(dx, w, dy);
      for (const Eigen::Index j : {0, 5, 36}) {
        for (const Eigen::Index n : {1, 7}) {
          const Eigen::Index first = std::min(j, batch - n);  // a sub-batch [first, first + n) holding j
          Eigen::MatrixXf y_part(out, n), dx_part(in, n);
          qshape::kernels::dense_forward<float>(y_part, w, x.middleCols(first, n), b, true);
          qshape::kernels::dense_input_grad<float>(dx_part, w, dy.middleCols(first, n));
          EXPECT_TRUE(y_part.col(j - first) == y.col(j)) << "sample " << j << " of " << n;
          EXPECT_TRUE(dx_part.col(j - first) == dx.col(j)) << "sample " << j << " of " << n;
        }
      }
      constexpr Eigen::Index kSkip = 5;
      if (out > 2 * kSkip) {
        Eigen::MatrixXf y_rows(out - kSkip, batch);
        qshape::kernels::dense_forward<float>(y_rows, w.bottomRows(out - kSkip), x, b.tail(out - kSkip), true);
        EXPECT_TRUE(y_rows == y.bottomRows(out - kSkip));
      }
      if (in > 2 * kSkip) {
        Eigen::MatrixXf dx_rows(in - kSkip, batch);
        qshape::kernels::dense_input_grad<float>(dx_rows, w.rightCols(in - kSkip), dy);
        EXPECT_TRUE(dx_rows == dx.bottomRows(in - kSkip));
      }
    }
  });
}

// The kernels of every two targets agree within float tolerance: what a training run may differ by between
// machines. Every product but the thin forward is one multiply-add chain per output in the same order at
// each target, so the targets with fused multiply-adds compute them bit for bit alike; the thin forward's
// dot products and Adam's reciprocal estimate depend on the vector width.
TEST(MlpKernels, TargetsAgreeWithinFloatTolerance) {
  struct Outputs {
    Eigen::MatrixXf y, dw, dx;
    Eigen::VectorXf db, p, m, v;
  };
  struct Shape {
    Eigen::Index out, in, batch;
  };
  const std::vector<Shape> shapes = {{64, 64, 32}, {3, 64, 32}, {300, 400, 13}, {1, 300, 17}, {65, 6, 7}};
  const auto run = [](const Shape& s) {
    const Eigen::MatrixXf w = random_matrix<float>(s.out, s.in, 141);
    const Eigen::VectorXf b = random_matrix<float>(s.out, 1, 142);
    const Eigen::MatrixXf x = random_matrix<float>(s.in, s.batch, 143).cwiseMax(0.0f);
    const Eigen::MatrixXf dy = random_matrix<float>(s.out, s.batch, 144);
    Outputs o{Eigen::MatrixXf(s.out, s.batch), Eigen::MatrixXf(s.out, s.in), Eigen::MatrixXf(s.in, s.batch),
              Eigen::VectorXf(s.out), random_matrix<float>(s.out * s.in, 1, 145),
              random_matrix<float>(s.out * s.in, 1, 146, 0.1),
              random_matrix<float>(s.out * s.in, 1, 147, 0.01).cwiseAbs()};
    qshape::kernels::dense_forward<float>(o.y, w, x, b, true);
    qshape::kernels::dense_param_grad<float>(o.dw, o.db, dy, x, false);
    qshape::kernels::dense_input_grad_relu<float>(o.dx, w, dy, x);
    const qshape::kernels::AdamCoefficients c{0.9, 0.999, 1e-3, 1e-8};
    qshape::kernels::adam_update<float>(o.p.data(), o.m.data(), o.v.data(), o.dw.data(), c, o.p.size());
    return o;
  };
  const std::vector<std::int64_t> targets = qshape::test::kernel_test_targets();
  for (const Shape& s : shapes) {
    SCOPED_TRACE(std::to_string(s.out) + " x " + std::to_string(s.in) + " batch " + std::to_string(s.batch));
    hwy::SetSupportedTargetsForTest(targets.front());
    const Outputs best = run(s);
    const float tol = 2e-5f + 8e-6f * static_cast<float>(std::max({s.in, s.out, s.batch}));
    for (const std::int64_t target : targets) {
      hwy::SetSupportedTargetsForTest(target);
      SCOPED_TRACE(std::string("Highway target ") + hwy::TargetName(target));
      const Outputs o = run(s);
      EXPECT_LE((o.y - best.y).cwiseAbs().maxCoeff(), tol);
      EXPECT_LE((o.dw - best.dw).cwiseAbs().maxCoeff(), tol);
      EXPECT_LE((o.dx - best.dx).cwiseAbs().maxCoeff(), tol);
      EXPECT_LE((o.p - best.p).cwiseAbs().maxCoeff(), 2e-6f);
      EXPECT_LE((o.m - best.m).cwiseAbs().maxCoeff(), 1e-7f);
      EXPECT_LE((o.v - best.v).cwiseAbs().maxCoeff(), 1e-8f);
      EXPECT_TRUE(o.db == best.db);  // sums in the same order, no products
      if (qshape::test::target_has_fma(target) && qshape::test::target_has_fma(targets.front())) {
        if (s.out > 4) {
          EXPECT_TRUE(o.y == best.y);
        }
        EXPECT_TRUE(o.dw == best.dw);
        EXPECT_TRUE(o.dx == best.dx);
        EXPECT_TRUE(o.m == best.m);
        EXPECT_TRUE(o.v == best.v);
      }
    }
  }
  hwy::SetSupportedTargetsForTest(0);
}

TEST(MlpKernels, AdamFastMatchesReference) {
  qshape::test::for_each_kernel_target([&](std::int64_t) {
    const double bc2_sqrt = std::sqrt(1 - 0.999 * 0.999);
    const qshape::kernels::AdamCoefficients c{0.9, 0.999, 1e-3 * bc2_sqrt / (1 - 0.9 * 0.9), 1e-8 * bc2_sqrt};
    for (const Eigen::Index n : {1, 15, 16, 17, 100, 511, 512, 513, 1500}) {
      Eigen::VectorXf p = random_matrix<float>(n, 1, 111), m = random_matrix<float>(n, 1, 112, 0.1);
      Eigen::VectorXf v = random_matrix<float>(n, 1, 113, 0.01).cwiseAbs();
      const Eigen::VectorXf g = random_matrix<float>(n, 1, 114);
      Eigen::VectorXf p_ref = p, m_ref = m, v_ref = v;
      qshape::kernels::adam_update<float>(p.data(), m.data(), v.data(), g.data(), c, n);
      qshape::kernels::adam_update_reference<float>(p_ref.data(), m_ref.data(), v_ref.data(), g.data(), c, n);
      EXPECT_LE((p - p_ref).cwiseAbs().maxCoeff(), 1e-6f) << n;
      EXPECT_LE((m - m_ref).cwiseAbs().maxCoeff(), 1e-7f) << n;
      EXPECT_LE((v - v_ref).cwiseAbs().maxCoeff(), 1e-8f) << n;
    }
  });
}

TEST(MlpKernels, AdamFlushesDenormalMomentsAndRestoresTheFloatingPointMode) {
  qshape::test::for_each_kernel_target([&](std::int64_t) {
    const qshape::kernels::AdamCoefficients c{0.9, 0.999, 1e-3, 1e-8};
    const float tiny = std::numeric_limits<float>::denorm_min() * 1000;  // denormal
    float p = 1.0f, m = tiny, v = tiny, g = 0.0f;
    float p_ref = p, m_ref = m, v_ref = v;
  #if defined(__SSE__)
    constexpr unsigned kControl = ~0x3Fu;  // MXCSR without the sticky exception flags
    const unsigned mode = _mm_getcsr() & kControl;
  #endif
    qshape::kernels::adam_update<float>(&p, &m, &v, &g, c, 1);
  #if defined(__SSE__)
    EXPECT_EQ(_mm_getcsr() & kControl, mode);
  #endif
    qshape::kernels::adam_update_reference<float>(&p_ref, &m_ref, &v_ref, &g, c, 1);
    EXPECT_EQ(m, 0.0f);
    EXPECT_EQ(v, 0.0f);
    EXPECT_GT(m_ref, 0.0f);  // IEEE denormal arithmetic in the reference
    EXPECT_EQ(p, p_ref);
    EXPECT_EQ(p, 1.0f);
  });
}

// ---------------------------------------------------------------- losses

TEST(Loss, HuberByHandInBothRegions) {
  Eigen::MatrixXd pred(1, 4), target(1, 4), grad(1, 4);
  pred << 0.5, 3.0, -2.0, 1.0;
  target << 0.0, 0.0, 0.0, 0.25;
  // d = 0.5, 3, -2, 0.75: losses 0.125, 2.5, 1.5, 0.28125.
  EXPECT_DOUBLE_EQ(qshape::huber_loss(pred, target, grad), (0.125 + 2.5 + 1.5 + 0.28125) / 4);
  EXPECT_DOUBLE_EQ(grad(0, 0), 0.5 / 4);
  EXPECT_DOUBLE_EQ(grad(0, 1), 1.0 / 4);
  EXPECT_DOUBLE_EQ(grad(0, 2), -1.0 / 4);
  EXPECT_DOUBLE_EQ(grad(0, 3), 0.75 / 4);
  // beta rescales the quadratic zone: |d| = 0.5 is linear for beta = 0.25.
  EXPECT_DOUBLE_EQ(qshape::huber_loss(pred.leftCols(1), target.leftCols(1), grad.leftCols(1), 0.25),
                   0.5 - 0.125);
  EXPECT_DOUBLE_EQ(grad(0, 0), 1.0);
  // ... and |d| = 0.5 is quadratic for beta = 2: 0.5 * 0.25 / 2, gradient 0.5 / 2.
  EXPECT_DOUBLE_EQ(qshape::huber_loss(pred.leftCols(1), target.leftCols(1), grad.leftCols(1), 2.0), 0.0625);
  EXPECT_DOUBLE_EQ(grad(0, 0), 0.25);
}

TEST(Loss, MseByHand) {
  Eigen::MatrixXf pred(2, 2), target(2, 2), grad(2, 2);
  pred << 1, 2, 3, 4;
  target << 0, 2, 5, 4;
  EXPECT_DOUBLE_EQ(qshape::mse_loss(pred, target, grad), (1.0 + 0.0 + 4.0 + 0.0) / 4);
  EXPECT_FLOAT_EQ(grad(0, 0), 2.0f * 1 / 4);
  EXPECT_FLOAT_EQ(grad(1, 0), 2.0f * -2 / 4);
  EXPECT_FLOAT_EQ(grad(0, 1), 0.0f);
}

TEST(Loss, GradientsMatchFiniteDifferences) {
  // d = pred - target runs from -2.5 to 2.68 in steps of 0.37: entries on
  // both sides of |d| = 1, none within 0.02 of the kink.
  const Eigen::MatrixXd target = random_matrix<double>(3, 5, 122, 1.0);
  Eigen::MatrixXd pred = target;
  for (Eigen::Index i = 0; i < pred.size(); ++i) pred(i) += -2.5 + 0.37 * static_cast<double>(i);
  Eigen::MatrixXd grad(3, 5), unused(3, 5);
  using LossFn = double (*)(const Eigen::Ref<const Eigen::MatrixXd>&, const Eigen::Ref<const Eigen::MatrixXd>&,
                            Eigen::Ref<Eigen::MatrixXd>);
  const LossFn mse = qshape::mse_loss;
  const LossFn huber = [](const Eigen::Ref<const Eigen::MatrixXd>& p, const Eigen::Ref<const Eigen::MatrixXd>& t,
                          Eigen::Ref<Eigen::MatrixXd> g) { return qshape::huber_loss(p, t, g); };
  for (const LossFn loss : {huber, mse}) {
    loss(pred, target, grad);
    for (Eigen::Index i = 0; i < pred.size(); ++i) {
      const double saved = pred(i);
      pred(i) = saved + 1e-6;
      const double plus = loss(pred, target, unused);
      pred(i) = saved - 1e-6;
      const double minus = loss(pred, target, unused);
      pred(i) = saved;
      EXPECT_NEAR(grad(i), (plus - minus) / 2e-6, 1e-8) << "entry " << i;
    }
  }
}

TEST(Loss, RejectsMismatchedShapesAndBadBeta) {
  Eigen::MatrixXf a(2, 3), b(3, 2), g(2, 3), empty(0, 0);
  a.setZero();
  b.setZero();
  EXPECT_THROW(qshape::huber_loss(a, b, g), std::invalid_argument);
  EXPECT_THROW(qshape::mse_loss(a, a, b), std::invalid_argument);
  EXPECT_THROW(qshape::mse_loss(empty, empty, empty), std::invalid_argument);
  EXPECT_THROW(qshape::huber_loss(a, a, g, 0.0), std::invalid_argument);
}

// ---------------------------------------------------------------- Adam

TEST(Adam, TwoStepsMatchHandComputedValues) {
  qshape::Adam<double> adam(1, {.lr = 0.1});
  Eigen::VectorXd p(1), g(1);
  p << 1.0;
  g << 0.5;
  adam.step(p, g);
  // m = 0.05, v = 0.00025, m_hat = 0.5, v_hat = 0.25: p = 1 - 0.1 * 0.5 / (0.5 + 1e-8).
  EXPECT_NEAR(adam.first_moment()[0], 0.05, 1e-15);
  EXPECT_NEAR(adam.second_moment()[0], 0.00025, 1e-18);
  EXPECT_NEAR(p[0], 0.900000002, 1e-13);
  g << -1.0;
  adam.step(p, g);
  // m = -0.055, v = 0.00124975, m_hat = -0.055 / 0.19, v_hat = 0.00124975 / 0.001999.
  EXPECT_NEAR(adam.first_moment()[0], -0.055, 1e-15);
  EXPECT_NEAR(adam.second_moment()[0], 0.00124975, 1e-17);
  EXPECT_NEAR(p[0], 0.9366103542405654, 1e-13);
  EXPECT_EQ(adam.step_count(), 2);
}

TEST(Adam, EpsIsAddedToSqrtOfBiasCorrectedSecondMoment) {
  // g = 1e-8: m_hat = 1e-8 and sqrt(v_hat) = 1e-8, so the step is lr / 2.
  // eps inside the sqrt, or before the bias correction, would give a step
  // smaller by orders of magnitude.
  qshape::Adam<double> adam(1, {.lr = 1.0});
  Eigen::VectorXd p = Eigen::VectorXd::Constant(1, 1.0), g = Eigen::VectorXd::Constant(1, 1e-8);
  adam.step(p, g);
  EXPECT_NEAR(p[0], 0.5, 1e-9);
}

TEST(Adam, StateRoundTripContinuesIdentically) {
  Eigen::VectorXf p = random_matrix<float>(40, 1, 131), p2;
  qshape::Adam<float> a(40, {.lr = 1e-2});
  for (int t = 0; t < 3; ++t) a.step(p, random_matrix<float>(40, 1, 132 + t));
  p2 = p;
  qshape::Adam<float> b(40, {.lr = 1e-2});
  b.set_state(a.state());
  EXPECT_EQ(b.step_count(), 3);
  const Eigen::VectorXf g = random_matrix<float>(40, 1, 140);
  a.step(p, g);
  b.step(p2, g);
  EXPECT_EQ(p, p2);
  const Eigen::VectorXf m = a.first_moment(), v = a.second_moment();
  EXPECT_THROW(b.set_state({Eigen::VectorXf(3), v, 1}), std::invalid_argument);
  EXPECT_THROW(b.set_state({m, v, -1}), std::invalid_argument);
  Eigen::VectorXf bad = v;
  bad[7] = std::nanf("");
  EXPECT_THROW(b.set_state({m, bad, 1}), std::invalid_argument);
  bad[7] = -1e-9f;  // a second moment is a mean of squares
  EXPECT_THROW(b.set_state({m, bad, 1}), std::invalid_argument);
}

TEST(Adam, RejectsBadOptionsAndSizes) {
  EXPECT_THROW(qshape::Adam<float>(3, {.lr = -1.0}), std::invalid_argument);
  EXPECT_THROW(qshape::Adam<float>(3, {.beta1 = 1.0}), std::invalid_argument);
  EXPECT_THROW(qshape::Adam<float>(3, {.beta2 = -0.1}), std::invalid_argument);
  EXPECT_THROW(qshape::Adam<float>(3, {.eps = -1e-8}), std::invalid_argument);
  EXPECT_THROW(qshape::Adam<float>(-1), std::invalid_argument);
  qshape::Adam<float> adam(3);
  Eigen::VectorXf p(3), g(4);
  EXPECT_THROW(adam.step(p, g), std::invalid_argument);
  EXPECT_THROW(adam.set_learning_rate(-0.5), std::invalid_argument);
  adam.set_learning_rate(0.5);
  EXPECT_EQ(adam.options().lr, 0.5);
}

// ---------------------------------------------------------------- clipping

TEST(ClipGradNorm, ScalesByMaxNormOverNormPlusEpsilon) {
  Eigen::VectorXd g(2);
  g << 3.0, 4.0;
  EXPECT_DOUBLE_EQ(qshape::clip_grad_norm(g, 1.0), 5.0);
  const double coef = 1.0 / (5.0 + 1e-6);
  EXPECT_DOUBLE_EQ(g[0], 3.0 * coef);
  EXPECT_DOUBLE_EQ(g[1], 4.0 * coef);
  // Below the limit nothing changes.
  g << 3.0, 4.0;
  EXPECT_DOUBLE_EQ(qshape::clip_grad_norm(g, 10.0), 5.0);
  EXPECT_EQ(g[0], 3.0);
  EXPECT_EQ(g[1], 4.0);
  EXPECT_THROW(qshape::clip_grad_norm(g, -1.0), std::invalid_argument);
}

TEST(ClipGradNorm, NormOverALongArenaInFloat) {
  Eigen::VectorXf g = random_matrix<float>(1000, 1, 151);  // several 256-entry chunks and a tail
  const double expected = std::sqrt(g.cast<double>().squaredNorm());
  const Eigen::VectorXf before = g;
  EXPECT_NEAR(qshape::clip_grad_norm(g, 1.0), expected, 1e-5 * expected);
  EXPECT_NEAR(static_cast<double>(g.norm()), 1.0, 1e-5);
  EXPECT_LE((g - before / static_cast<float>(expected)).cwiseAbs().maxCoeff(), 1e-6f);
}

// ---------------------------------------------------------------- target updates

TEST(TargetUpdate, PolyakMovesTauOfTheWay) {
  Mlp<double> target(Sizes{3, 4, 2}), online(Sizes{3, 4, 2});
  target.parameters().setConstant(2.0);
  online.parameters().setConstant(1.0);
  qshape::polyak_update(target, online, 0.25);
  EXPECT_LE((target.parameters().array() - 1.75).abs().maxCoeff(), 1e-15);
  qshape::polyak_update(target, online, 0.0);
  EXPECT_LE((target.parameters().array() - 1.75).abs().maxCoeff(), 1e-15);
  qshape::polyak_update(target, online, 1.0);
  EXPECT_EQ(target.parameters(), online.parameters());
  EXPECT_THROW(qshape::polyak_update(target, online, 1.5), std::invalid_argument);
  EXPECT_THROW(qshape::polyak_update(target, online, -0.1), std::invalid_argument);
  Mlp<double> other(Sizes{3, 5, 2});
  EXPECT_THROW(qshape::polyak_update(other, online, 0.5), std::invalid_argument);
}

TEST(TargetUpdate, HardUpdateCopiesTheArena) {
  auto online = make_net<float>({6, 16, 3}, 161);
  Mlp<float> target(Sizes{6, 16, 3});
  qshape::hard_update(target, online);
  EXPECT_EQ(target.parameters(), online.parameters());
  online.parameters()[0] += 1.0f;
  EXPECT_NE(target.parameters()[0], online.parameters()[0]);
  Mlp<float> other(Sizes{6, 16, 2});
  EXPECT_THROW(qshape::hard_update(other, online), std::invalid_argument);
}

// ---------------------------------------------------------------- benchmark code

TEST(NnBench, DqnUpdateLearnsAndCountsFlops) {
  qshape::DqnUpdateBench update({6, 64, 64, 3}, 32);
  // 3 forward-sized passes plus the input gradients of layers 1 and 2.
  const double forward = 2.0 * 32 * (6 * 64 + 64 * 64 + 64 * 3);
  EXPECT_DOUBLE_EQ(update.flops(), 3 * forward + 2.0 * 32 * (64 * 64 + 64 * 3));
  update.run();
  const double first = update.last_loss();
  // The pool holds 16 batches: after 12 passes the same batch comes again.
  for (int i = 0; i < 16 * 12; ++i) update.run();
  EXPECT_TRUE(std::isfinite(update.last_loss()));
  EXPECT_LT(update.last_loss(), first);
  EXPECT_THROW(qshape::DqnUpdateBench({6, 3}, 0), std::invalid_argument);
}

TEST(NnBench, ActorCriticUpdateCountsFlopsWithTheActorUpdateAmortised) {
  // Actor [3, 8, 5, 1], critics [4, 8, 5, 1], batch 4.
  const double fa = 2.0 * 4 * (3 * 8 + 8 * 5 + 5 * 1), fa1 = 2.0 * 4 * (3 * 8);
  const double fc = 2.0 * 4 * (4 * 8 + 8 * 5 + 5 * 1), fc1 = 2.0 * 4 * (4 * 8);
  const double actor_step = (fa + fc + fc) + (2 * fa - fa1);  // forwards, critic dX, actor dW + dX
  qshape::ActorCriticUpdateBench td3("td3", {8, 5}, 4);
  EXPECT_DOUBLE_EQ(td3.flops(), fa + 2 * fc + 2 * (3 * fc - fc1) + actor_step / 2);
  qshape::ActorCriticUpdateBench ddpg("ddpg", {8, 5}, 4);
  EXPECT_DOUBLE_EQ(ddpg.flops(), fa + fc + (3 * fc - fc1) + actor_step);
  for (int i = 0; i < 20; ++i) td3.run();
  EXPECT_TRUE(std::isfinite(td3.last_critic_loss()));
  EXPECT_NE(td3.name().find("td3_update actor/critic [8, 5] batch 4"), std::string::npos);
  EXPECT_THROW(qshape::ActorCriticUpdateBench("td3", {8}, 0), std::invalid_argument);
}

// The GEMM rate sampled through a grid (results.h5 gemm_gflops and
// /gemm_samples): each worker samples at most once per interval.
TEST(NnBench, GemmSamplerSamplesEachWorkerAtMostOncePerInterval) {
  qshape::GemmSampler every_time(2, 0.0, 0.001, 64);
  std::thread other([&] {
    for (int i = 0; i < 5; ++i) every_time.between_runs(1);
  });
  for (int i = 0; i < 3; ++i) every_time.between_runs(0);
  other.join();
  const auto samples = every_time.samples();
  ASSERT_EQ(samples.size(), 8u);
  std::vector<double> last(2, 0.0);
  std::vector<int> count(2, 0);
  for (const auto& s : samples) {
    ASSERT_TRUE(s.worker == 0 || s.worker == 1);
    EXPECT_GT(s.gflops, 0.0);
    EXPECT_GE(s.time, last[static_cast<std::size_t>(s.worker)]);  // in the order each worker took them
    last[static_cast<std::size_t>(s.worker)] = s.time;
    ++count[static_cast<std::size_t>(s.worker)];
  }
  EXPECT_EQ(count, (std::vector<int>{3, 5}));

  qshape::GemmSampler hourly(2, 3600.0, 0.001, 64);
  hourly.between_runs(0);  // the interval has not passed since construction
  EXPECT_TRUE(hourly.samples().empty());
  hourly.add_all({10.0, 20.0});
  const auto added = hourly.samples();
  ASSERT_EQ(added.size(), 2u);
  EXPECT_EQ(added[1].worker, 1);
  EXPECT_EQ(added[1].gflops, 20.0);
  EXPECT_EQ(added[0].time, added[1].time);

  EXPECT_THROW(hourly.between_runs(2), std::out_of_range);
  EXPECT_THROW(hourly.add_all({1.0, 2.0, 3.0}), std::invalid_argument);
  EXPECT_THROW(qshape::GemmSampler(0), std::invalid_argument);
  EXPECT_THROW(qshape::GemmSampler(1, -1.0), std::invalid_argument);
  EXPECT_THROW(qshape::GemmSampler(1, 30.0, 0.05, 0), std::invalid_argument);
  EXPECT_EQ(qshape::concurrent_gemm_gflops(2, 64).size(), 2u);
}

// Hand-computed: worker 0 at 100, 200, 100 GFLOP/s at 0, 10 and 40 s
// averages (10 * 150 + 30 * 150) / 40 = 150 over time (the plain mean of its
// samples would be 133.3); worker 1, one sample, 50: the mean over workers is 100.
TEST(NnBench, TimeAveragedGflopsWeighsSamplesByTheTimeTheyCover) {
  using qshape::GemmSample;
  EXPECT_EQ(qshape::time_averaged_gflops({}), 0.0);
  const std::vector<GemmSample> samples{{40, 0, 100}, {0, 1, 50}, {0, 0, 100}, {10, 0, 200}};  // any order
  EXPECT_DOUBLE_EQ(qshape::time_averaged_gflops(samples), 100.0);
  // Samples all at one moment (a grid shorter than the interval): their mean.
  EXPECT_DOUBLE_EQ(qshape::time_averaged_gflops({{5, 0, 90}, {5, 0, 110}, {5, 1, 70}}), 85.0);
  // A long stretch at one rate outweighs a short one at another.
  EXPECT_DOUBLE_EQ(qshape::time_averaged_gflops({{0, 0, 100}, {90, 0, 100}, {100, 0, 0}}), 95.0);
}

// The clocks the grid runner records (results.h5 grid_cpu_time,
// host_steal_time): they only move forwards, and CPU work moves the process's.
TEST(NnBench, ProcessCpuTimeCountsWorkAndStealTimeNeverDecreases) {
  const double steal_before = qshape::host_steal_seconds();
  const double cpu_before = qshape::process_cpu_seconds();
  volatile double sink = 0;
  while (qshape::process_cpu_seconds() - cpu_before < 0.05) sink = sink + 1.0;
  EXPECT_GE(qshape::process_cpu_seconds() - cpu_before, 0.05);
  const double steal_after = qshape::host_steal_seconds();
  if (std::filesystem::exists("/proc/stat")) {  // Linux: steal is reported, and a count since boot
    EXPECT_GE(steal_before, 0.0);
    EXPECT_GE(steal_after, steal_before);
  } else {
    EXPECT_LT(steal_after, 0.0);
  }
}

}  // namespace
