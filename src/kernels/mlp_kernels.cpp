// Fast MLP kernels. Single precision on AVX-512 takes hand-written blocked
// micro-kernels (avx512:: below): the left operand's columns are read in
// place when they are 64-byte aligned and copied into aligned panels
// otherwise, bias + ReLU (or the ReLU-backward mask) are applied to the
// accumulators before the one store of each output tile. Otherwise (double,
// or a build without AVX-512) Eigen GEMM for the products (GEMV rows for thin
// layers; single-threaded, see EIGEN_DONT_PARALLELIZE in CMakeLists.txt), one
// packet pass for bias + ReLU.
#include "qshape/kernels/mlp_kernels.hpp"

#include "qshape/core/aligned.hpp"
#include "qshape/kernels/build_info.hpp"

#include <algorithm>
#include <array>
#include <utility>
#include <type_traits>
#include <vector>

#if defined(__SSE__)
#include <xmmintrin.h>
#endif
#if QSHAPE_AVX512_KERNELS
#include <immintrin.h>
#endif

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
// GEMV per output row instead of a GEMM in the Eigen path, and dot products
// (forward) or the transposed product (weight gradient) in the AVX-512 path:
// a GEMM would fill at most 4 of the 16 lanes of a vector (Eigen: of its
// 48-row micro-kernel) and measures 2-4x slower there.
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

// ---------------------------------------------------------------- AVX-512 path

#if QSHAPE_AVX512_KERNELS
namespace avx512 {

using Index = Eigen::Index;

// Micro-tile: kMv vectors of 16 rows (64 rows) by kNr columns, 24
// accumulators in registers; per step of the inner index, kMv vector loads of
// A, kNr broadcasts of B and kMv * kNr fused multiply-adds.
constexpr int kMv = 4;
constexpr int kNr = 6;
constexpr Index kMr = 16 * kMv;
// The inner index is cut into equal blocks of at most kKcMax (256 in one
// block, 400 in two of 200). Each block ends with a store of the
// accumulators that the next block reloads, so fewer blocks mean less
// traffic. Blocks up to 256 (an A panel of up to 64 KiB, more than the
// 48 KiB L1), with the loop below unrolled by 2, measured 2-10% faster than
// blocks of 128 on [256, 256] and [400, 300] products (bench/README.md).
// Blocking does not change the order of the sums: results are bit-identical
// for any block size.
constexpr Index kKcMax = 256;
inline Index inner_block(Index k) {
  if (k <= kKcMax) return std::max<Index>(k, 1);
  const Index blocks = (k + kKcMax - 1) / kKcMax;
  return (k + blocks - 1) / blocks;
}

// C (M x N) [+]= A (M x K) * B (K x N), with
//   A(m, k) = a[m + k * lda]   (columns of A contiguous: weights, deltas)
//   B(k, n) = b[k * rsb + n * csb]
//   C(m, n) = c[m + n * ldc]
// and, applied once to the finished sums before their store: + bias[m],
// then max(0, .) if relu, then zeroed where mask[m + n * ldmask] is not > 0.
struct Gemm {
  Index m, n, k;
  const float* a;
  Index lda;
  const float* b;
  Index rsb, csb;
  float* c;
  Index ldc;
  const float* bias = nullptr;
  bool relu = false;
  const float* mask = nullptr;
  Index ldmask = 0;
  bool accumulate = false;  // C += A B instead of C = A B
};

// Lanes [0, rows) of a 16-lane mask (rows >= 16: all).
inline __mmask16 lanes(Index rows) {
  return rows >= 16 ? static_cast<__mmask16>(0xFFFF) : static_cast<__mmask16>((1u << rows) - 1u);
}

struct TileArgs {
  const float* a;  // A(ic, pc), columns lda apart
  Index lda;
  const float* b;  // B(pc, jc)
  float* c;        // C(ic, jc)
  const float* bias;  // bias + ic or null
  const float* mask;  // mask(ic, jc) or null
  Index kc;
  __mmask16 tail;  // lanes of the last of the MV vectors
  bool load_c;
  bool finish;  // last block of the inner index: bias, relu, mask
};

template <int MV, int NR>
void tile(const Gemm& g, const TileArgs& t) {
  __mmask16 m[MV];
#pragma GCC unroll 4
  for (int v = 0; v < MV; ++v) m[v] = v + 1 == MV ? t.tail : static_cast<__mmask16>(0xFFFF);
  __m512 acc[NR][MV];
#pragma GCC unroll 6
  for (int n = 0; n < NR; ++n)
#pragma GCC unroll 4
    for (int v = 0; v < MV; ++v)
      acc[n][v] = t.load_c ? _mm512_maskz_loadu_ps(m[v], t.c + 16 * v + n * g.ldc) : _mm512_setzero_ps();
  const float* a = t.a;
  const float* b = t.b;
  // Unrolled by 2: see kKcMax.
#pragma GCC unroll 2
  for (Index k = 0; k < t.kc; ++k) {
    __m512 av[MV];
#pragma GCC unroll 4
    for (int v = 0; v < MV; ++v) av[v] = _mm512_maskz_loadu_ps(m[v], a + 16 * v);
#pragma GCC unroll 6
    for (int n = 0; n < NR; ++n) {
      const __m512 bv = _mm512_set1_ps(b[n * g.csb]);
#pragma GCC unroll 4
      for (int v = 0; v < MV; ++v) acc[n][v] = _mm512_fmadd_ps(av[v], bv, acc[n][v]);
    }
    a += t.lda;
    b += g.rsb;
  }
  if (t.finish) {
    const __m512 zero = _mm512_setzero_ps();
    if (t.bias != nullptr) {
#pragma GCC unroll 4
      for (int v = 0; v < MV; ++v) {
        const __m512 bias = _mm512_maskz_loadu_ps(m[v], t.bias + 16 * v);
#pragma GCC unroll 6
        for (int n = 0; n < NR; ++n) acc[n][v] = _mm512_add_ps(acc[n][v], bias);
      }
    }
    if (g.relu) {
      // max(0, y) returns its second operand y when y is NaN, so NaN
      // propagates like torch.relu.
#pragma GCC unroll 6
      for (int n = 0; n < NR; ++n)
#pragma GCC unroll 4
        for (int v = 0; v < MV; ++v) acc[n][v] = _mm512_max_ps(zero, acc[n][v]);
    }
    if (t.mask != nullptr) {
#pragma GCC unroll 6
      for (int n = 0; n < NR; ++n)
#pragma GCC unroll 4
        for (int v = 0; v < MV; ++v) {
          const __m512 x = _mm512_maskz_loadu_ps(m[v], t.mask + 16 * v + n * g.ldmask);
          acc[n][v] = _mm512_maskz_mov_ps(_mm512_cmp_ps_mask(x, zero, _CMP_GT_OQ), acc[n][v]);
        }
    }
  }
#pragma GCC unroll 6
  for (int n = 0; n < NR; ++n)
#pragma GCC unroll 4
    for (int v = 0; v < MV; ++v) _mm512_mask_storeu_ps(t.c + 16 * v + n * g.ldc, m[v], acc[n][v]);
}

using TileFn = void (*)(const Gemm&, const TileArgs&);

template <int MV, int... NR>
constexpr std::array<TileFn, kNr> tile_row(std::integer_sequence<int, NR...>) {
  return {&tile<MV, NR + 1>...};
}

// kTiles[mv - 1][nr - 1] = tile<mv, nr>.
constexpr std::array<std::array<TileFn, kNr>, kMv> kTiles = {
    tile_row<1>(std::make_integer_sequence<int, kNr>{}), tile_row<2>(std::make_integer_sequence<int, kNr>{}),
    tile_row<3>(std::make_integer_sequence<int, kNr>{}), tile_row<4>(std::make_integer_sequence<int, kNr>{})};

// Per-thread scratch (grows, never shrinks; 64-byte aligned, so that a
// column starting on a multiple of 16 floats loads without splitting cache
// lines). Slot 0 holds transposed weights, slot 1 packed panels of A.
float* scratch(std::size_t n, int slot = 0) {
  thread_local std::array<Column<float>, 2> buffers;
  Column<float>& buffer = buffers[static_cast<std::size_t>(slot)];
  if (buffer.size() < n) buffer.resize(n);
  return buffer.data();
}

// When lda is not a multiple of 16, each block of kc columns of A is first
// copied into aligned panels (64 x kc each, columns 64 floats apart), column
// by column, so that A is read in memory order: otherwise most column loads
// of the tiles straddle two cache lines (a 300-row weight matrix: 3 of every
// 4 columns), and the tiles that first touch a panel wait on its scattered
// cache misses. The copy is reused by every column tile, so it pays from two
// tiles on. A TD3 run at [400, 300] alone is 10% faster for it; with both
// cores busy, where the two runs share the host's L3 and memory, no gain was
// measurable (bench/README.md).
bool pack_a(const Gemm& g) { return g.lda % 16 != 0 && g.n > kNr; }

// panels[p * kMr * kc + k * kMr + r] = A(64 p + r, pc + k) for rows < m
// (rows past m in the last vector are zeros; vectors past the last one of the
// last panel are not written, and its tiles do not read them).
void pack_panels(float* panels, const Gemm& g, Index pc, Index kc) {
  const Index full = g.m / 16, tail = g.m % 16;
  for (Index k = 0; k < kc; ++k) {
    const float* col = g.a + (pc + k) * g.lda;
    for (Index v = 0; v < full; ++v)
      _mm512_store_ps(panels + (v / kMv) * kMr * kc + k * kMr + (v % kMv) * 16, _mm512_loadu_ps(col + 16 * v));
    if (tail > 0)
      _mm512_store_ps(panels + (full / kMv) * kMr * kc + k * kMr + (full % kMv) * 16,
                      _mm512_maskz_loadu_ps(lanes(tail), col + 16 * full));
  }
}

void gemm(const Gemm& g) {
  const bool pack = pack_a(g);
  const Index panel_count = (g.m + kMr - 1) / kMr;
  const Index block = inner_block(g.k);
  float* panels = pack ? scratch(static_cast<std::size_t>(panel_count * kMr * block), 1) : nullptr;
  for (Index pc = 0; pc < g.k; pc += block) {
    const Index kc = std::min(block, g.k - pc);
    if (pack) pack_panels(panels, g, pc, kc);
    TileArgs t{};
    t.kc = kc;
    t.load_c = pc > 0 || g.accumulate;
    t.finish = pc + kc == g.k;
    for (Index ic = 0; ic < g.m; ic += kMr) {
      const Index rows = std::min(kMr, g.m - ic);
      const Index mv = (rows + 15) / 16;
      t.tail = lanes(rows - 16 * (mv - 1));
      if (pack) {
        t.a = panels + (ic / kMr) * kMr * kc;
        t.lda = kMr;
      } else {
        t.a = g.a + ic + pc * g.lda;
        t.lda = g.lda;
      }
      t.bias = (t.finish && g.bias != nullptr) ? g.bias + ic : nullptr;
      const auto& row = kTiles[static_cast<std::size_t>(mv - 1)];
      for (Index jc = 0, nr = 0; jc < g.n; jc += nr) {
        // Full 6-column tiles; a remainder of 1 or 2 columns is merged with
        // the last full tile into two tiles of 3 or 4 (a 1- or 2-column tile
        // loads 4 A vectors for only 4 or 8 multiply-adds).
        const Index left = g.n - jc;
        nr = (left > kNr && left < kNr + 3) ? (left + 1) / 2 : std::min<Index>(kNr, left);
        t.b = g.b + pc * g.rsb + jc * g.csb;
        t.c = g.c + ic + jc * g.ldc;
        t.mask = (t.finish && g.mask != nullptr) ? g.mask + ic + jc * g.ldmask : nullptr;
        row[static_cast<std::size_t>(nr - 1)](g, t);
      }
    }
  }
}

// Thin forward (MI <= 4 output rows): y(i, j) = <W(i, :), x(:, j)> + b(i),
// from rows of W copied contiguously into wrow (MI x K), NJ <= 8 columns at a time,
// 16 lanes of the inner index per step, reduced at the end.
template <int MI, int NJ>
void thin_dot(const float* wrow, Index k_total, const float* x, Index ldx, const float* bias, bool relu, float* y,
              Index ldy) {
  __m512 acc[MI][NJ];
#pragma GCC unroll 4
  for (int i = 0; i < MI; ++i)
#pragma GCC unroll 8
    for (int j = 0; j < NJ; ++j) acc[i][j] = _mm512_setzero_ps();
  for (Index k = 0; k < k_total; k += 16) {
    const __mmask16 m = lanes(k_total - k);
    __m512 xv[NJ];
#pragma GCC unroll 8
    for (int j = 0; j < NJ; ++j) xv[j] = _mm512_maskz_loadu_ps(m, x + k + j * ldx);
#pragma GCC unroll 4
    for (int i = 0; i < MI; ++i) {
      const __m512 wv = _mm512_maskz_loadu_ps(m, wrow + i * k_total + k);
#pragma GCC unroll 8
      for (int j = 0; j < NJ; ++j) acc[i][j] = _mm512_fmadd_ps(wv, xv[j], acc[i][j]);
    }
  }
#pragma GCC unroll 4
  for (int i = 0; i < MI; ++i)
#pragma GCC unroll 8
    for (int j = 0; j < NJ; ++j) {
      float s = _mm512_reduce_add_ps(acc[i][j]) + bias[i];
      if (relu && s < 0.0f) s = 0.0f;
      y[i + j * ldy] = s;
    }
}

using ThinFn = void (*)(const float*, Index, const float*, Index, const float*, bool, float*, Index);

// Columns per call: 8 independent sums for 1 or 2 rows, 4 for 3 or 4 rows
// (at most 16 accumulators), so that the FMA latency chains overlap.
constexpr Index thin_columns(Index rows) { return rows <= 2 ? 8 : 4; }

template <int MI, int... NJ>
constexpr std::array<ThinFn, 8> thin_row(std::integer_sequence<int, NJ...>) {
  return {(NJ < thin_columns(MI) ? &thin_dot<MI, (NJ < thin_columns(MI) ? NJ + 1 : 1)> : nullptr)...};
}

// kThin[rows - 1][columns - 1] = thin_dot<rows, columns>, columns <= thin_columns(rows).
constexpr std::array<std::array<ThinFn, 8>, 4> kThin = {
    thin_row<1>(std::make_integer_sequence<int, 8>{}), thin_row<2>(std::make_integer_sequence<int, 8>{}),
    thin_row<3>(std::make_integer_sequence<int, 8>{}), thin_row<4>(std::make_integer_sequence<int, 8>{})};

void forward(MatrixRef<float> y, ConstMatrixRef<float> w, ConstMatrixRef<float> x, ConstVectorRef<float> b,
             bool relu) {
  const Index out = w.rows(), in = w.cols(), batch = x.cols();
  if (out <= kThinRows) {
    float* wrow = scratch(static_cast<std::size_t>(out * in));
    for (Index k = 0; k < in; ++k)
      for (Index i = 0; i < out; ++i) wrow[i * in + k] = w(i, k);
    const auto& row = kThin[static_cast<std::size_t>(out - 1)];
    const Index step = thin_columns(out);
    for (Index j = 0; j < batch; j += step) {
      const Index nj = std::min<Index>(step, batch - j);
      row[static_cast<std::size_t>(nj - 1)](wrow, in, x.data() + j * x.outerStride(), x.outerStride(), b.data(),
                                            relu, y.data() + j * y.outerStride(), y.outerStride());
    }
    return;
  }
  Gemm g{out, batch, in, w.data(), w.outerStride(), x.data(), 1, x.outerStride(), y.data(), y.outerStride()};
  g.bias = b.data();
  g.relu = relu;
  gemm(g);
}

// db(i) [+]= sum_j dy(i, j): 64 rows at a time, even and odd columns into
// separate accumulators (then added), so that the adds are not one
// latency-bound chain.
void bias_grad(VectorRef<float> db, ConstMatrixRef<float> dy, bool accumulate) {
  const Index out = dy.rows(), batch = dy.cols(), ld = dy.outerStride();
  for (Index i0 = 0; i0 < out; i0 += kMr) {
    __mmask16 m[kMv];
    __m512 even[kMv], odd[kMv];
#pragma GCC unroll 4
    for (int v = 0; v < kMv; ++v) {
      m[v] = i0 + 16 * v < out ? lanes(out - i0 - 16 * v) : static_cast<__mmask16>(0);
      even[v] = _mm512_setzero_ps();
      odd[v] = _mm512_setzero_ps();
    }
    const float* col = dy.data() + i0;
    Index j = 0;
    for (; j + 1 < batch; j += 2, col += 2 * ld)
#pragma GCC unroll 4
      for (int v = 0; v < kMv; ++v) {
        even[v] = _mm512_add_ps(even[v], _mm512_maskz_loadu_ps(m[v], col + 16 * v));
        odd[v] = _mm512_add_ps(odd[v], _mm512_maskz_loadu_ps(m[v], col + ld + 16 * v));
      }
    if (j < batch)
#pragma GCC unroll 4
      for (int v = 0; v < kMv; ++v) even[v] = _mm512_add_ps(even[v], _mm512_maskz_loadu_ps(m[v], col + 16 * v));
#pragma GCC unroll 4
    for (int v = 0; v < kMv; ++v) {
      __m512 sum = _mm512_add_ps(even[v], odd[v]);
      if (accumulate) sum = _mm512_add_ps(_mm512_maskz_loadu_ps(m[v], db.data() + i0 + 16 * v), sum);
      _mm512_mask_storeu_ps(db.data() + i0 + 16 * v, m[v], sum);
    }
  }
}

void param_grad(MatrixRef<float> dw, VectorRef<float> db, ConstMatrixRef<float> dy, ConstMatrixRef<float> x,
                bool accumulate) {
  const Index out = dy.rows(), in = x.rows(), batch = dy.cols();
  if (out <= kThinRows) {
    // dW^T (in x out) = x (in x B) * dy^T (B x out) into scratch, then
    // transposed into dW.
    float* t = scratch(static_cast<std::size_t>(in * out));
    gemm(Gemm{in, out, batch, x.data(), x.outerStride(), dy.data(), dy.outerStride(), 1, t, in});
    for (Index k = 0; k < in; ++k)
      for (Index i = 0; i < out; ++i) dw(i, k) = accumulate ? dw(i, k) + t[k + i * in] : t[k + i * in];
  } else {
    // dW (out x in) = dy (out x B) * x^T (B x in): B(k = j, n = i) = x(i, j).
    Gemm g{out, in, batch, dy.data(), dy.outerStride(), x.data(), x.outerStride(), 1, dw.data(), dw.outerStride()};
    g.accumulate = accumulate;
    gemm(g);
  }
  bias_grad(db, dy, accumulate);
}

// 16 x 16 transpose in registers: r[i] holds row i on entry, column i on return.
inline void transpose16(__m512 r[16]) {
  __m512 t[16];
#pragma GCC unroll 8
  for (int i = 0; i < 16; i += 2) {
    t[i] = _mm512_unpacklo_ps(r[i], r[i + 1]);
    t[i + 1] = _mm512_unpackhi_ps(r[i], r[i + 1]);
  }
#pragma GCC unroll 4
  for (int i = 0; i < 16; i += 4) {
    const __m512d t0 = _mm512_castps_pd(t[i]), t1 = _mm512_castps_pd(t[i + 1]);
    const __m512d t2 = _mm512_castps_pd(t[i + 2]), t3 = _mm512_castps_pd(t[i + 3]);
    r[i] = _mm512_castpd_ps(_mm512_unpacklo_pd(t0, t2));
    r[i + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(t0, t2));
    r[i + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(t1, t3));
    r[i + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(t1, t3));
  }
  // r[4a + q], 128-bit lane l: entries (rows 4a..4a+3) of column 4l + q.
#pragma GCC unroll 2
  for (int h = 0; h < 2; ++h)
#pragma GCC unroll 4
    for (int q = 0; q < 4; ++q) {
      t[8 * h + q] = _mm512_shuffle_f32x4(r[8 * h + q], r[8 * h + 4 + q], 0x88);
      t[8 * h + 4 + q] = _mm512_shuffle_f32x4(r[8 * h + q], r[8 * h + 4 + q], 0xDD);
    }
#pragma GCC unroll 8
  for (int q = 0; q < 8; ++q) {
    r[q] = _mm512_shuffle_f32x4(t[q], t[8 + q], 0x88);
    r[8 + q] = _mm512_shuffle_f32x4(t[q], t[8 + q], 0xDD);
  }
}

// wt (cols x rows, column-major, leading dimension ldt >= cols) = w^T, that
// is wt[j + i * ldt] = w[i + j * ldw] for w (rows x cols, column-major,
// leading dimension ldw), by 16 x 16 blocks.
void transpose(float* wt, const float* w, Index rows, Index cols, Index ldw, Index ldt) {
  for (Index j0 = 0; j0 < cols; j0 += 16) {
    const Index nj = std::min<Index>(16, cols - j0);
    const __mmask16 mj = lanes(nj);
    for (Index i0 = 0; i0 < rows; i0 += 16) {
      const Index ni = std::min<Index>(16, rows - i0);
      const __mmask16 mi = lanes(ni);
      __m512 r[16];
#pragma GCC unroll 16
      for (int j = 0; j < 16; ++j)
        r[j] = j < nj ? _mm512_maskz_loadu_ps(mi, w + i0 + (j0 + j) * ldw) : _mm512_setzero_ps();
      transpose16(r);
#pragma GCC unroll 16
      for (int i = 0; i < 16; ++i)
        if (i < ni) _mm512_mask_storeu_ps(wt + j0 + (i0 + i) * ldt, mj, r[i]);
    }
  }
}

// dx (in x B) = W^T dy, with W^T copied once into scratch (in x out,
// column-major) so that its columns are contiguous; then zeroed where x is
// not > 0 if x is given.
void input_grad(MatrixRef<float> dx, ConstMatrixRef<float> w, ConstMatrixRef<float> dy, const float* x,
                Index ldx) {
  const Index out = w.rows(), in = w.cols(), batch = dy.cols();
  // Columns of W^T padded to a multiple of 16 floats: aligned loads.
  const Index ld = (in + 15) / 16 * 16;
  float* wt = scratch(static_cast<std::size_t>(ld * out));
  transpose(wt, w.data(), out, in, w.outerStride(), ld);
  Gemm g{in, batch, out, wt, ld, dy.data(), 1, dy.outerStride(), dx.data(), dx.outerStride()};
  g.mask = x;
  g.ldmask = ldx;
  gemm(g);
}

}  // namespace avx512
#endif

template <class Scalar>
constexpr bool use_avx512() {
  return QSHAPE_AVX512_KERNELS && std::is_same_v<Scalar, float>;
}

}  // namespace

template <class Scalar>
void dense_forward(MatrixRef<Scalar> y, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> x,
                   ConstVectorRef<Scalar> b, bool relu) {
#if QSHAPE_AVX512_KERNELS
  if constexpr (use_avx512<Scalar>()) {
    avx512::forward(y, w, x, b, relu);
    return;
  }
#endif
  dense_forward_eigen<Scalar>(y, w, x, b, relu);
}

template <class Scalar>
void dense_param_grad(MatrixRef<Scalar> dw, VectorRef<Scalar> db, ConstMatrixRef<Scalar> dy,
                      ConstMatrixRef<Scalar> x, bool accumulate) {
#if QSHAPE_AVX512_KERNELS
  if constexpr (use_avx512<Scalar>()) {
    avx512::param_grad(dw, db, dy, x, accumulate);
    return;
  }
#endif
  dense_param_grad_eigen<Scalar>(dw, db, dy, x, accumulate);
}

template <class Scalar>
void dense_input_grad(MatrixRef<Scalar> dx, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> dy) {
#if QSHAPE_AVX512_KERNELS
  if constexpr (use_avx512<Scalar>()) {
    avx512::input_grad(dx, w, dy, nullptr, 0);
    return;
  }
#endif
  dense_input_grad_eigen<Scalar>(dx, w, dy);
}

template <class Scalar>
void dense_input_grad_relu(MatrixRef<Scalar> dx, ConstMatrixRef<Scalar> w, ConstMatrixRef<Scalar> dy,
                           ConstMatrixRef<Scalar> x) {
#if QSHAPE_AVX512_KERNELS
  if constexpr (use_avx512<Scalar>()) {
    avx512::input_grad(dx, w, dy, x.data(), x.outerStride());
    return;
  }
#endif
  dense_input_grad_relu_eigen<Scalar>(dx, w, dy, x);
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
#if QSHAPE_AVX512_KERNELS
  if constexpr (use_avx512<Scalar>()) {
    // One pass over the arena, 16 parameters per step (the last masked).
    const __m512 b1 = _mm512_set1_ps(beta1), b2 = _mm512_set1_ps(beta2);
    const __m512 omb1 = _mm512_set1_ps(one_minus_beta1), omb2 = _mm512_set1_ps(one_minus_beta2);
    const __m512 ns = _mm512_set1_ps(neg_step), e = _mm512_set1_ps(eps), two = _mm512_set1_ps(2.0f);
    for (Eigen::Index i = 0; i < n; i += 16) {
      const __mmask16 k = avx512::lanes(n - i);
      const __m512 gi = _mm512_maskz_loadu_ps(k, g + i);
      const __m512 mi = _mm512_fmadd_ps(b1, _mm512_maskz_loadu_ps(k, m + i), _mm512_mul_ps(omb1, gi));
      const __m512 vi = _mm512_fmadd_ps(b2, _mm512_maskz_loadu_ps(k, v + i), _mm512_mul_ps(_mm512_mul_ps(omb2, gi), gi));
      // m / d as m * (1 / d), 1 / d from the 14-bit reciprocal estimate and
      // one Newton step r (2 - d r): relative error about 2^-28, below half
      // a float ulp, so the quotient is the division's to within one ulp, at
      // a fraction of the division's cost (the division and the square root
      // bound this loop).
      const __m512 d = _mm512_add_ps(_mm512_sqrt_ps(vi), e);
      const __m512 r0 = _mm512_rcp14_ps(d);
      // Where d is 0 or infinite the estimate is exact (inf or 0) and the
      // Newton step would turn it into NaN: keep the estimate there, so that
      // m * r is what m / d gives.
      const __mmask16 exact = _mm512_fpclass_ps_mask(d, 0x1E);  // +-0, +-inf
      const __m512 r = _mm512_mask_blend_ps(exact, _mm512_mul_ps(r0, _mm512_fnmadd_ps(d, r0, two)), r0);
      const __m512 step = _mm512_mul_ps(mi, r);
      _mm512_mask_storeu_ps(m + i, k, mi);
      _mm512_mask_storeu_ps(v + i, k, vi);
      _mm512_mask_storeu_ps(p + i, k, _mm512_fmadd_ps(ns, step, _mm512_maskz_loadu_ps(k, p + i)));
    }
    return;
  }
#endif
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
