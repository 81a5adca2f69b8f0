// Float dense-layer kernels and Adam on Google Highway (mlp_simd.hpp), compiled for every target and
// dispatched as env_fast.cpp is. The products are blocked GEMMs of register tiles: MV vectors of rows by NR
// columns of accumulators (4 x 6 in the 32 registers of AVX-512, 2 x 6 in the 16 of AVX2 and SSE4), the left
// operand's columns read in place when they are 64-byte aligned and copied into zero-padded panels
// otherwise, bias + ReLU (or the ReLU-backward mask) applied to the accumulators before the one store of each
// output tile. Every output is one multiply-add chain over the inner index in ascending order, whatever its
// place in a tile and the batch size, so a sample's result does not depend on the other samples of its batch.
// The file is compiled with -ffp-contract=off: it fuses exactly the products it spells (hn::MulAdd).
#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "mlp_simd.cpp"  // found through this folder, added to the include path
#include <hwy/foreach_target.h>  // IWYU pragma: keep

#include <hwy/highway.h>

#ifndef QSHAPE_KERNELS_MLP_SIMD_ONCE
#define QSHAPE_KERNELS_MLP_SIMD_ONCE
#include <algorithm>
#include <array>
#include <cstddef>
#include <utility>

#include "mlp_simd.hpp"
#include "qshape/core/aligned.hpp"

namespace qshape::kernels::simd {

namespace {

// Layers with at most this many outputs (a Q-value or critic head) take dot products (forward) or the
// transposed product (weight gradient): a GEMM would fill at most 4 rows of a tile and measures 2-4x slower.
constexpr Index kThinRows = 4;

// The inner index is cut into equal blocks of at most kKcMax (256 in one block, 400 in two of 200). Each
// block ends with a store of the accumulators that the next block reloads, so fewer blocks mean less
// traffic. Blocks up to 256 (an AVX-512 A panel of up to 64 KiB, more than the 48 KiB L1), with the inner
// loop unrolled by 2, measured 2-10% faster than blocks of 128 on [256, 256] and [400, 300] products
// (bench/README.md). Blocking does not change the order of the sums.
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
  bool a_padded = false;    // the columns of A hold zeros from row m up to a multiple of 16
};

// Products of at least this many rows pack both operands (PackA, PackB), and their columns are taken in
// blocks of kNc (the packed B of one block: at most kKcMax x kNc floats, 1 MiB).
constexpr Index kLargeRows = 512;
constexpr Index kNc = 1024;

// Per-thread scratch (grows, never shrinks; 64-byte aligned, so that a column starting on a multiple of 16
// floats loads without splitting cache lines). Slot 0 holds transposed weights, slot 1 packed panels of A,
// slot 2 packed panels of B.
float* scratch(std::size_t n, int slot) {
  thread_local std::array<Column<float>, 3> buffers;
  Column<float>& buffer = buffers[static_cast<std::size_t>(slot)];
  if (buffer.size() < n) buffer.resize(n);
  return buffer.data();
}

}  // namespace

}  // namespace qshape::kernels::simd
#endif  // QSHAPE_KERNELS_MLP_SIMD_ONCE

HWY_BEFORE_NAMESPACE();
namespace qshape::kernels::simd::HWY_NAMESPACE {
namespace hn = hwy::HWY_NAMESPACE;

using D = hn::ScalableTag<float>;
using V = hn::Vec<D>;
constexpr Index kLanes = static_cast<Index>(hn::MaxLanes(D()));

// Tile: kMv vectors of rows by kNr columns; per step of the inner index, kMv vector loads of A, kNr
// broadcasts of B and kMv * kNr multiply-adds. Thin dot products keep at most kThinAcc accumulators.
#if HWY_TARGET <= HWY_AVX3
constexpr int kMv = 4;
constexpr Index kThinAcc = 16;
#else
constexpr int kMv = 2;
constexpr Index kThinAcc = 12;
#endif
constexpr int kNr = 6;
constexpr Index kMr = kMv * kLanes;

// Lanes [0, n) from p, zeros in the others, reading nothing from p + n on.
HWY_INLINE V LoadFirst(D d, const float* HWY_RESTRICT p, Index n) {
#if HWY_ARCH_X86 && HWY_TARGET <= HWY_AVX2
  return hn::MaskedLoad(hn::FirstN(d, static_cast<std::size_t>(n)), d, p);
#else
  // Highway 1.0.3's MaskedLoad below AVX2 loads the whole (aligned) vector.
  HWY_ALIGN float lanes[kLanes] = {};
  std::copy_n(p, n, lanes);
  return hn::Load(d, lanes);
#endif
}

// Lanes [0, n) from p; a full vector when n >= kLanes.
HWY_INLINE V LoadPart(D d, const float* HWY_RESTRICT p, Index n) {
  return n >= kLanes ? hn::LoadU(d, p) : LoadFirst(d, p, std::max<Index>(n, 0));
}

HWY_INLINE void StorePart(V v, D d, float* HWY_RESTRICT p, Index n) {
  if (n >= kLanes) {
    hn::StoreU(v, d, p);
  } else if (n > 0) {
    hn::BlendedStore(v, hn::FirstN(d, static_cast<std::size_t>(n)), d, p);
  }
}

struct TileArgs {
  const float* a;     // A(ic, pc), columns lda apart, full vectors readable
  Index lda;
  const float* b;     // B(pc, jc)
  Index rsb, csb;     // B(k, n) = b[k * rsb + n * csb]
  float* c;           // C(ic, jc)
  const float* bias;  // bias + ic or null
  const float* mask;  // mask(ic, jc) or null
  Index kc;
  Index last;  // rows in the last of the MV vectors
  bool load_c;
  bool finish;  // last block of the inner index: bias, relu, mask
};

template <int MV, int NR>
void Tile(const Gemm& g, const TileArgs& t) {
  const D d;
  Index rows[MV];
#pragma GCC unroll 4
  for (int v = 0; v < MV; ++v) rows[v] = v + 1 == MV ? t.last : kLanes;
  V acc[NR][MV];
#pragma GCC unroll 6
  for (int n = 0; n < NR; ++n)
#pragma GCC unroll 4
    for (int v = 0; v < MV; ++v)
      acc[n][v] = t.load_c ? LoadPart(d, t.c + kLanes * v + n * g.ldc, rows[v]) : hn::Zero(d);
  const float* a = t.a;
  const float* b = t.b;
  // Unrolled by 2: see kKcMax.
#pragma GCC unroll 2
  for (Index k = 0; k < t.kc; ++k) {
    V av[MV];
#pragma GCC unroll 4
    for (int v = 0; v < MV; ++v) av[v] = hn::LoadU(d, a + kLanes * v);
#pragma GCC unroll 6
    for (int n = 0; n < NR; ++n) {
      const V bv = hn::Set(d, b[n * t.csb]);
#pragma GCC unroll 4
      for (int v = 0; v < MV; ++v) acc[n][v] = hn::MulAdd(av[v], bv, acc[n][v]);
    }
    a += t.lda;
    b += t.rsb;
  }
  if (t.finish) {
    const V zero = hn::Zero(d);
    if (t.bias != nullptr) {
#pragma GCC unroll 4
      for (int v = 0; v < MV; ++v) {
        const V bias = LoadPart(d, t.bias + kLanes * v, rows[v]);
#pragma GCC unroll 6
        for (int n = 0; n < NR; ++n) acc[n][v] = hn::Add(acc[n][v], bias);
      }
    }
    if (g.relu) {
      // x86 max returns its second operand when either is NaN, so NaN propagates like torch.relu.
#pragma GCC unroll 6
      for (int n = 0; n < NR; ++n)
#pragma GCC unroll 4
        for (int v = 0; v < MV; ++v) acc[n][v] = hn::Max(zero, acc[n][v]);
    }
    if (t.mask != nullptr) {
#pragma GCC unroll 6
      for (int n = 0; n < NR; ++n)
#pragma GCC unroll 4
        for (int v = 0; v < MV; ++v) {
          const V x = LoadPart(d, t.mask + kLanes * v + n * g.ldmask, rows[v]);
          acc[n][v] = hn::IfThenElseZero(hn::Gt(x, zero), acc[n][v]);
        }
    }
  }
#pragma GCC unroll 6
  for (int n = 0; n < NR; ++n)
#pragma GCC unroll 4
    for (int v = 0; v < MV; ++v) StorePart(acc[n][v], d, t.c + kLanes * v + n * g.ldc, rows[v]);
}

using TileFn = void (*)(const Gemm&, const TileArgs&);

template <int MV, int... NR>
constexpr std::array<TileFn, kNr> TileRow(std::integer_sequence<int, NR...>) {
  return {&Tile<MV, NR + 1>...};
}

template <int... MV>
constexpr std::array<std::array<TileFn, kNr>, kMv> TileTable(std::integer_sequence<int, MV...>) {
  return {TileRow<MV + 1>(std::make_integer_sequence<int, kNr>{})...};
}

// kTiles[mv - 1][nr - 1] = Tile<mv, nr>.
constexpr std::array<std::array<TileFn, kNr>, kMv> kTiles = TileTable(std::make_integer_sequence<int, kMv>{});

// When lda is not a multiple of 16, each block of kc columns of A is first copied into aligned panels
// (PackPanels), column by column, so that A is read in memory order: otherwise most column loads of the tiles
// straddle two cache lines (a 300-row weight matrix: 3 of every 4 columns at AVX-512), and the tiles that
// first touch a panel wait on its scattered cache misses. The copy is reused by every column tile, so it pays
// from two tiles on. A TD3 run at [400, 300] alone measured 10% faster for it (bench/README.md). Large
// products are packed whatever lda is: a column stride of a multiple of 4 KiB (1024 floats) maps every column
// to the same L1 sets. Packed panels are zero-padded to whole vectors, so that the tiles read A in full
// vectors only.
bool PackA(const Gemm& g) { return (g.lda % 16 != 0 || g.m >= kLargeRows) && g.n > kNr; }

// Unpacked, a ragged last vector of rows is still copied (the last row tile alone, zero-padded): a full
// vector read there would pass the end of A.
bool PackLastTile(const Gemm& g) { return !PackA(g) && g.m % kLanes != 0 && !g.a_padded; }

// Large products also copy each block of B (kc x up to kNc columns) into contiguous tile panels, read by
// every row tile: their six column streams otherwise conflict in L1 as A's columns do. With both packed, the
// 1024^3 product went from 53-56% to 87-92% of the FMA peak at AVX2 and from 74-84% to 82-84% at AVX-512
// (bench/results/2026-12-18-2core-zen5-nn-large-products.json); below 512 rows packing B measured slower, its
// copy read by too few row tiles.
bool PackB(const Gemm& g) { return g.m >= kLargeRows && g.n > kNr; }

// Columns of the next tile, with `left` columns to go: full 6-column tiles; a remainder of 1 or 2 columns is
// merged with the last full tile into two tiles of 3 or 4 (a 1- or 2-column tile loads its A vectors for
// only one or two multiply-adds each).
Index TileColumns(Index left) { return (left > kNr && left < kNr + 3) ? (left + 1) / 2 : std::min<Index>(kNr, left); }

// Tile panels of B(pc.., j0..j1): per tile of nr columns, kc rows of nr contiguous floats.
void PackPanelsB(float* out, const Gemm& g, Index pc, Index kc, Index j0, Index j1) {
  for (Index jc = j0, nr = 0; jc < j1; jc += nr) {
    nr = TileColumns(j1 - jc);
    const float* src = g.b + pc * g.rsb + jc * g.csb;
    for (Index k = 0; k < kc; ++k)
      for (Index n = 0; n < nr; ++n) *out++ = src[k * g.rsb + n * g.csb];
  }
}

// Rows [0, rows) of a column (rows <= kMr) into out as whole vectors, the last zero-padded.
void PackRows(float* out, const float* col, Index rows) {
  const D d;
  const Index full = rows / kLanes, tail = rows % kLanes;
  for (Index v = 0; v < full; ++v) hn::Store(hn::LoadU(d, col + kLanes * v), d, out + v * kLanes);
  if (tail > 0) hn::Store(LoadFirst(d, col + kLanes * full, tail), d, out + full * kLanes);
}

// The row tiles from row ic0 on of A(:, pc .. pc + kc), column by column: panels[p * kMr * kc + k * kMr + r] =
// A(ic0 + kMr p + r, pc + k) for rows < m, zeros in the rest of the last vector (vectors past it in the last
// panel are not written, and its tiles do not read them).
void PackPanels(float* panels, const Gemm& g, Index pc, Index kc, Index ic0) {
  for (Index k = 0; k < kc; ++k) {
    const float* col = g.a + (pc + k) * g.lda;
    for (Index ic = ic0; ic < g.m; ic += kMr)
      PackRows(panels + (ic - ic0) / kMr * kMr * kc + k * kMr, col + ic, std::min(kMr, g.m - ic));
  }
}

void RunGemm(const Gemm& g) {
  const bool pack_b = PackB(g);
  // Row tiles from first_packed on read A from panels: all of them, the last alone, or none.
  const Index first_packed = PackA(g) ? 0 : PackLastTile(g) ? (g.m - 1) / kMr * kMr : g.m;
  const Index panel_count = (g.m - first_packed + kMr - 1) / kMr;
  const Index block = inner_block(g.k);
  const Index nc = pack_b ? std::min(kNc, g.n) : g.n;
  float* panels = panel_count > 0 ? scratch(static_cast<std::size_t>(panel_count * kMr * block), 1) : nullptr;
  float* panels_b = pack_b ? scratch(static_cast<std::size_t>(nc * block), 2) : nullptr;
  for (Index pc = 0; pc < g.k; pc += block) {
    const Index kc = std::min(block, g.k - pc);
    if (panel_count > 0) PackPanels(panels, g, pc, kc, first_packed);
    TileArgs t{};
    t.kc = kc;
    t.load_c = pc > 0 || g.accumulate;
    t.finish = pc + kc == g.k;
    for (Index j0 = 0; j0 < g.n; j0 += nc) {
      const Index j1 = std::min(g.n, j0 + nc);
      if (pack_b) PackPanelsB(panels_b, g, pc, kc, j0, j1);
      for (Index ic = 0; ic < g.m; ic += kMr) {
        const Index rows = std::min(kMr, g.m - ic);
        const Index mv = (rows + kLanes - 1) / kLanes;
        t.last = rows - kLanes * (mv - 1);
        if (ic >= first_packed) {
          t.a = panels + (ic - first_packed) / kMr * kMr * kc;
          t.lda = kMr;
        } else {
          t.a = g.a + ic + pc * g.lda;
          t.lda = g.lda;
        }
        t.bias = (t.finish && g.bias != nullptr) ? g.bias + ic : nullptr;
        const auto& row = kTiles[static_cast<std::size_t>(mv - 1)];
        const float* panel_b = panels_b;
        for (Index jc = j0, nr = 0; jc < j1; jc += nr) {
          nr = TileColumns(j1 - jc);
          if (pack_b) {
            t.b = panel_b;
            t.rsb = nr;
            t.csb = 1;
            panel_b += nr * kc;
          } else {
            t.b = g.b + pc * g.rsb + jc * g.csb;
            t.rsb = g.rsb;
            t.csb = g.csb;
          }
          t.c = g.c + ic + jc * g.ldc;
          t.mask = (t.finish && g.mask != nullptr) ? g.mask + ic + jc * g.ldmask : nullptr;
          row[static_cast<std::size_t>(nr - 1)](g, t);
        }
      }
    }
  }
}

// Columns per thin call: as many independent sums as the registers hold (at most 8 columns), so that the
// multiply-add latency chains overlap.
constexpr Index ThinColumns(Index rows) { return std::min<Index>(8, kThinAcc / rows); }

// Thin forward (MI <= 4 output rows): y(i, j) = <W(i, :), x(:, j)> + b(i), from rows of W copied
// contiguously into wrow (MI x K), NJ columns at a time, kLanes of the inner index per step, reduced at the end.
template <int MI, int NJ>
void ThinDot(const float* wrow, Index k_total, const float* x, Index ldx, const float* bias, bool relu, float* y,
             Index ldy) {
  const D d;
  V acc[MI][NJ];
#pragma GCC unroll 4
  for (int i = 0; i < MI; ++i)
#pragma GCC unroll 8
    for (int j = 0; j < NJ; ++j) acc[i][j] = hn::Zero(d);
  for (Index k = 0; k < k_total; k += kLanes) {
    const Index n = k_total - k;
    V xv[NJ];
#pragma GCC unroll 8
    for (int j = 0; j < NJ; ++j) xv[j] = LoadPart(d, x + k + j * ldx, n);
#pragma GCC unroll 4
    for (int i = 0; i < MI; ++i) {
      const V wv = LoadPart(d, wrow + i * k_total + k, n);
#pragma GCC unroll 8
      for (int j = 0; j < NJ; ++j) acc[i][j] = hn::MulAdd(wv, xv[j], acc[i][j]);
    }
  }
#pragma GCC unroll 4
  for (int i = 0; i < MI; ++i)
#pragma GCC unroll 8
    for (int j = 0; j < NJ; ++j) {
      float s = hn::GetLane(hn::SumOfLanes(d, acc[i][j]));
      if (bias != nullptr) s += bias[i];
      if (relu && s < 0.0f) s = 0.0f;
      y[i + j * ldy] = s;
    }
}

using ThinFn = void (*)(const float*, Index, const float*, Index, const float*, bool, float*, Index);

template <int MI, int... NJ>
constexpr std::array<ThinFn, 8> ThinRow(std::integer_sequence<int, NJ...>) {
  return {(NJ < ThinColumns(MI) ? &ThinDot<MI, (NJ < ThinColumns(MI) ? NJ + 1 : 1)> : nullptr)...};
}

// kThin[rows - 1][columns - 1] = ThinDot<rows, columns>, columns <= ThinColumns(rows).
constexpr std::array<std::array<ThinFn, 8>, 4> kThin = {
    ThinRow<1>(std::make_integer_sequence<int, 8>{}), ThinRow<2>(std::make_integer_sequence<int, 8>{}),
    ThinRow<3>(std::make_integer_sequence<int, 8>{}), ThinRow<4>(std::make_integer_sequence<int, 8>{})};

void Forward(float* y, Index ldy, const float* w, Index ldw, const float* x, Index ldx, const float* b, Index out,
             Index in, Index batch, bool relu) {
  if (out <= kThinRows) {
    float* wrow = scratch(static_cast<std::size_t>(out * in), 0);
    for (Index k = 0; k < in; ++k)
      for (Index i = 0; i < out; ++i) wrow[i * in + k] = w[i + k * ldw];
    const auto& row = kThin[static_cast<std::size_t>(out - 1)];
    const Index step = ThinColumns(out);
    for (Index j = 0; j < batch; j += step) {
      const Index nj = std::min<Index>(step, batch - j);
      row[static_cast<std::size_t>(nj - 1)](wrow, in, x + j * ldx, ldx, b, relu, y + j * ldy, ldy);
    }
    return;
  }
  Gemm g{out, batch, in, w, ldw, x, 1, ldx, y, ldy};
  g.bias = b;
  g.relu = relu;
  RunGemm(g);
}

// db(i) [+]= sum_j dy(i, j): kMr rows at a time, even and odd columns into separate accumulators (then
// added), so that the adds are not one latency-bound chain.
void BiasGrad(float* db, const float* dy, Index ld, Index out, Index batch, bool accumulate) {
  const D d;
  for (Index i0 = 0; i0 < out; i0 += kMr) {
    Index rows[kMv];
    V even[kMv], odd[kMv];
#pragma GCC unroll 4
    for (int v = 0; v < kMv; ++v) {
      rows[v] = out - i0 - kLanes * v;
      even[v] = hn::Zero(d);
      odd[v] = hn::Zero(d);
    }
    const float* col = dy + i0;
    Index j = 0;
    for (; j + 1 < batch; j += 2, col += 2 * ld)
#pragma GCC unroll 4
      for (int v = 0; v < kMv; ++v) {
        even[v] = hn::Add(even[v], LoadPart(d, col + kLanes * v, rows[v]));
        odd[v] = hn::Add(odd[v], LoadPart(d, col + ld + kLanes * v, rows[v]));
      }
    if (j < batch)
#pragma GCC unroll 4
      for (int v = 0; v < kMv; ++v) even[v] = hn::Add(even[v], LoadPart(d, col + kLanes * v, rows[v]));
#pragma GCC unroll 4
    for (int v = 0; v < kMv; ++v) {
      V sum = hn::Add(even[v], odd[v]);
      if (accumulate) sum = hn::Add(LoadPart(d, db + i0 + kLanes * v, rows[v]), sum);
      StorePart(sum, d, db + i0 + kLanes * v, rows[v]);
    }
  }
}

void ParamGrad(float* dw, Index lddw, float* db, const float* dy, Index lddy, const float* x, Index ldx, Index out,
               Index in, Index batch, bool accumulate) {
  if (out <= kThinRows) {
    // dW^T (in x out) = x (in x B) * dy^T (B x out) into scratch, then transposed into dW.
    float* t = scratch(static_cast<std::size_t>(in * out), 0);
    RunGemm(Gemm{in, out, batch, x, ldx, dy, lddy, 1, t, in});
    for (Index k = 0; k < in; ++k)
      for (Index i = 0; i < out; ++i) {
        float& e = dw[i + k * lddw];
        e = accumulate ? e + t[k + i * in] : t[k + i * in];
      }
  } else {
    // dW (out x in) = dy (out x B) * x^T (B x in): B(k = j, n = i) = x(i, j).
    Gemm g{out, in, batch, dy, lddy, x, ldx, 1, dw, lddw};
    g.accumulate = accumulate;
    RunGemm(g);
  }
  BiasGrad(db, dy, lddy, out, batch, accumulate);
}

// wt[j + i * ldt] = w[i + j * ldw] for w (rows x cols, column-major), zeros in rows cols..ldt-1 of wt: 4 x 4
// blocks in 128-bit vectors (3.6x faster than a blocked scalar loop, a few percent of a [400, 300] update),
// strips of 32 rows of w at a time so that the rows of wt written stay in L1; the edges scalar.
void Transpose(float* wt, const float* w, Index rows, Index cols, Index ldw, Index ldt) {
  Index rows4 = 0, cols4 = 0;
#if HWY_TARGET != HWY_SCALAR
  const hn::Full128<float> d;
  const hn::Repartition<double, decltype(d)> dd;
  rows4 = rows / 4 * 4;
  cols4 = cols / 4 * 4;
  constexpr Index kStrip = 32;
  for (Index i0 = 0; i0 < rows4; i0 += kStrip) {
    const Index i1 = std::min(rows4, i0 + kStrip);
    for (Index j = 0; j < cols4; j += 4)
      for (Index i = i0; i < i1; i += 4) {
        const auto r0 = hn::LoadU(d, w + i + j * ldw), r1 = hn::LoadU(d, w + i + (j + 1) * ldw);
        const auto r2 = hn::LoadU(d, w + i + (j + 2) * ldw), r3 = hn::LoadU(d, w + i + (j + 3) * ldw);
        const auto t0 = hn::BitCast(dd, hn::InterleaveLower(d, r0, r1));
        const auto t1 = hn::BitCast(dd, hn::InterleaveUpper(d, r0, r1));
        const auto t2 = hn::BitCast(dd, hn::InterleaveLower(d, r2, r3));
        const auto t3 = hn::BitCast(dd, hn::InterleaveUpper(d, r2, r3));
        hn::StoreU(hn::BitCast(d, hn::InterleaveLower(dd, t0, t2)), d, wt + j + i * ldt);
        hn::StoreU(hn::BitCast(d, hn::InterleaveUpper(dd, t0, t2)), d, wt + j + (i + 1) * ldt);
        hn::StoreU(hn::BitCast(d, hn::InterleaveLower(dd, t1, t3)), d, wt + j + (i + 2) * ldt);
        hn::StoreU(hn::BitCast(d, hn::InterleaveUpper(dd, t1, t3)), d, wt + j + (i + 3) * ldt);
      }
  }
#endif
  for (Index i = 0; i < rows; ++i) {
    for (Index j = i < rows4 ? cols4 : 0; j < cols; ++j) wt[j + i * ldt] = w[i + j * ldw];
    std::fill(wt + cols + i * ldt, wt + (i + 1) * ldt, 0.0f);
  }
}

// dx (in x B) = W^T dy, with W^T copied once into scratch (in x out, column-major, columns padded with zeros
// to a multiple of 16 floats: aligned, full-vector loads); then zeroed where x is not > 0 if x is given.
void InputGrad(float* dx, Index lddx, const float* w, Index ldw, const float* dy, Index lddy, const float* x,
               Index ldx, Index out, Index in, Index batch) {
  const Index ld = (in + 15) / 16 * 16;
  float* wt = scratch(static_cast<std::size_t>(ld * out), 0);
  Transpose(wt, w, out, in, ldw, ld);
  Gemm g{in, batch, out, wt, ld, dy, 1, lddy, dx, lddx};
  g.mask = x;
  g.ldmask = ldx;
  g.a_padded = true;
  RunGemm(g);
}

// One pass over the arena, a vector of parameters per step (the last partial).
void Adam(float* p, float* m, float* v, const float* g, const AdamScalars& c, Index n) {
  const D d;
  const V b1 = hn::Set(d, c.beta1), b2 = hn::Set(d, c.beta2);
  const V omb1 = hn::Set(d, c.one_minus_beta1), omb2 = hn::Set(d, c.one_minus_beta2);
  const V ns = hn::Set(d, c.neg_step), e = hn::Set(d, c.eps), two = hn::Set(d, 2.0f), zero = hn::Zero(d);
  for (Index i = 0; i < n; i += kLanes) {
    const Index len = n - i;
    const V gi = LoadPart(d, g + i, len);
    const V mi = hn::MulAdd(b1, LoadPart(d, m + i, len), hn::Mul(omb1, gi));
    const V vi = hn::MulAdd(b2, LoadPart(d, v + i, len), hn::Mul(hn::Mul(omb2, gi), gi));
    // m / den as m * (1 / den), 1 / den from the reciprocal estimate (14 bits at AVX-512, 12 below) and one
    // Newton step r (2 - den r), at a fraction of the division's cost (docs/kernels.md, "Adam").
    const V den = hn::Add(hn::Sqrt(vi), e);
    const V r0 = hn::ApproximateReciprocal(den);
    // Where den is 0 or infinite the estimate is exact (inf or 0) and the Newton step would turn it into NaN.
    const auto exact = hn::Or(hn::Eq(den, zero), hn::IsInf(den));
    const V r = hn::IfThenElse(exact, r0, hn::Mul(r0, hn::NegMulAdd(den, r0, two)));
    StorePart(mi, d, m + i, len);
    StorePart(vi, d, v + i, len);
    StorePart(hn::MulAdd(ns, hn::Mul(mi, r), LoadPart(d, p + i, len)), d, p + i, len);
  }
}

}  // namespace qshape::kernels::simd::HWY_NAMESPACE
HWY_AFTER_NAMESPACE();

#if HWY_ONCE
namespace qshape::kernels::simd {

HWY_EXPORT(Forward);
HWY_EXPORT(ParamGrad);
HWY_EXPORT(InputGrad);
HWY_EXPORT(Adam);

void dense_forward(float* y, Index ldy, const float* w, Index ldw, const float* x, Index ldx, const float* b,
                   Index out, Index in, Index batch, bool relu) {
  HWY_DYNAMIC_DISPATCH(Forward)(y, ldy, w, ldw, x, ldx, b, out, in, batch, relu);
}

void dense_param_grad(float* dw, Index lddw, float* db, const float* dy, Index lddy, const float* x, Index ldx,
                      Index out, Index in, Index batch, bool accumulate) {
  HWY_DYNAMIC_DISPATCH(ParamGrad)(dw, lddw, db, dy, lddy, x, ldx, out, in, batch, accumulate);
}

void dense_input_grad(float* dx, Index lddx, const float* w, Index ldw, const float* dy, Index lddy,
                      const float* x, Index ldx, Index out, Index in, Index batch) {
  HWY_DYNAMIC_DISPATCH(InputGrad)(dx, lddx, w, ldw, dy, lddy, x, ldx, out, in, batch);
}

void adam_update(float* p, float* m, float* v, const float* g, const AdamScalars& c, Index n) {
  HWY_DYNAMIC_DISPATCH(Adam)(p, m, v, g, c, n);
}

}  // namespace qshape::kernels::simd
#endif
