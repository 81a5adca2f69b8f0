// Fast potential kernels: the blocked explicit form on the dense layers' float product (mlp_simd.hpp, run at
// the best Highway target) with hand-vectorised weighted column sums, and the folded form as one
// hand-vectorised pass over the query columns. The vectors are GCC vector extensions of sixteen floats: the
// summation order is written out, the same on every target, and the compiler maps it onto the widest
// registers of the build's instruction set.
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>

#include "mlp_simd.hpp"
#include "qshape/kernels/potential_kernels.hpp"

namespace qshape::kernels {

using Eigen::Index;

namespace {

std::string shape(Index rows, Index cols) { return std::to_string(rows) + " x " + std::to_string(cols); }

// Makes v at least n long (contents are not kept when it grows).
template <class Vector>
void grow(Vector& v, Index n) {
  if (v.size() < n) v.resize(n);
}

// <z, w> / ||z|| from the dot and the squared norm; 0 for a zero query.
float folded_ratio(float dot, float squared_norm) {
  return squared_norm > 0.0f ? dot / std::sqrt(squared_norm) : 0.0f;
}

// Sixteen float lanes (one AVX-512 register here).
constexpr Index kLanes = 16;
typedef float Lanes __attribute__((vector_size(kLanes * sizeof(float))));
typedef std::int32_t LaneBits __attribute__((vector_size(kLanes * sizeof(float))));

Lanes load_lanes(const float* p) {
  Lanes v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

// The first n < kLanes entries of p in the low lanes, zeros above.
Lanes load_partial(const float* p, Index n) {
  Lanes v = {};
  for (Index l = 0; l < n; ++l) v[l] = p[l];
  return v;
}

// v with the lanes where mask is 0 set to +0 (mask lanes are 0 or all ones).
Lanes keep_lanes(Lanes v, LaneBits mask) { return std::bit_cast<Lanes>(std::bit_cast<LaneBits>(v) & mask); }

// Lane l of the result is the sum of the 16 lanes of a_l, for l < 8: a
// transposing tree of three two-register rounds and one in-register round.
// Each round adds the upper half of every lane group to its lower half, so
// every input goes through the same additions whatever its position.
Lanes sum_lanes_of_eight(Lanes a0, Lanes a1, Lanes a2, Lanes a3, Lanes a4, Lanes a5, Lanes a6, Lanes a7) {
#define QSHAPE_HALVES_8 0, 1, 2, 3, 4, 5, 6, 7, 16, 17, 18, 19, 20, 21, 22, 23
#define QSHAPE_UPPER_8 8, 9, 10, 11, 12, 13, 14, 15, 24, 25, 26, 27, 28, 29, 30, 31
#define QSHAPE_HALVES_4 0, 1, 2, 3, 8, 9, 10, 11, 16, 17, 18, 19, 24, 25, 26, 27
#define QSHAPE_UPPER_4 4, 5, 6, 7, 12, 13, 14, 15, 20, 21, 22, 23, 28, 29, 30, 31
#define QSHAPE_HALVES_2 0, 1, 4, 5, 8, 9, 12, 13, 16, 17, 20, 21, 24, 25, 28, 29
#define QSHAPE_UPPER_2 2, 3, 6, 7, 10, 11, 14, 15, 18, 19, 22, 23, 26, 27, 30, 31
#define QSHAPE_HALVES_1 0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30
#define QSHAPE_UPPER_1 1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31
  // b_m lanes [0, 8): a_2m folded to 8 partial sums; lanes [8, 16): a_2m+1.
  const Lanes b0 = __builtin_shufflevector(a0, a1, QSHAPE_HALVES_8) + __builtin_shufflevector(a0, a1, QSHAPE_UPPER_8);
  const Lanes b1 = __builtin_shufflevector(a2, a3, QSHAPE_HALVES_8) + __builtin_shufflevector(a2, a3, QSHAPE_UPPER_8);
  const Lanes b2 = __builtin_shufflevector(a4, a5, QSHAPE_HALVES_8) + __builtin_shufflevector(a4, a5, QSHAPE_UPPER_8);
  const Lanes b3 = __builtin_shufflevector(a6, a7, QSHAPE_HALVES_8) + __builtin_shufflevector(a6, a7, QSHAPE_UPPER_8);
  // c_m: four lanes per input, inputs 4m .. 4m + 3.
  const Lanes c0 = __builtin_shufflevector(b0, b1, QSHAPE_HALVES_4) + __builtin_shufflevector(b0, b1, QSHAPE_UPPER_4);
  const Lanes c1 = __builtin_shufflevector(b2, b3, QSHAPE_HALVES_4) + __builtin_shufflevector(b2, b3, QSHAPE_UPPER_4);
  // d: two lanes per input, inputs 0 .. 7.
  const Lanes d = __builtin_shufflevector(c0, c1, QSHAPE_HALVES_2) + __builtin_shufflevector(c0, c1, QSHAPE_UPPER_2);
  return __builtin_shufflevector(d, d, QSHAPE_HALVES_1) + __builtin_shufflevector(d, d, QSHAPE_UPPER_1);
#undef QSHAPE_HALVES_8
#undef QSHAPE_UPPER_8
#undef QSHAPE_HALVES_4
#undef QSHAPE_UPPER_4
#undef QSHAPE_HALVES_2
#undef QSHAPE_UPPER_2
#undef QSHAPE_HALVES_1
#undef QSHAPE_UPPER_1
}

// Eight double lanes.
typedef double DoubleLanes __attribute__((vector_size(8 * sizeof(double))));

// Lanes 0..7 of v plus lanes 8..15, in double.
DoubleLanes halves_in_double(Lanes v) {
  return __builtin_convertvector(__builtin_shufflevector(v, v, 0, 1, 2, 3, 4, 5, 6, 7), DoubleLanes) +
         __builtin_convertvector(__builtin_shufflevector(v, v, 8, 9, 10, 11, 12, 13, 14, 15), DoubleLanes);
}

// The sum of the eight lanes of v.
double sum_lanes(DoubleLanes v) {
  const DoubleLanes a = v + __builtin_shufflevector(v, v, 4, 5, 6, 7, 0, 1, 2, 3);
  const DoubleLanes b = a + __builtin_shufflevector(a, a, 2, 3, 0, 1, 2, 3, 0, 1);
  return b[0] + b[1];
}

// Rows of a similarity column whose products meet in float before double.
constexpr Index kFloatGroup = 4 * kLanes;

// out[c] = sum_i s_c[i] q[i] for the four columns s_c (nz entries each) and
// q (nz): per lane, four products are summed in float (fused multiply-adds),
// and those partial sums accumulate in double; rows past the last whole
// group of kFloatGroup are summed in double.
void weighted_sums_four(double (&out)[4], const float* s0, const float* s1, const float* s2, const float* s3,
                        const float* q, Index nz) {
  DoubleLanes acc0 = {}, acc1 = {}, acc2 = {}, acc3 = {};
  const auto partial = [](const float* s, Lanes q0, Lanes q1, Lanes q2, Lanes q3) {
    return load_lanes(s) * q0 + load_lanes(s + kLanes) * q1 + load_lanes(s + 2 * kLanes) * q2 +
           load_lanes(s + 3 * kLanes) * q3;
  };
  Index i = 0;
  for (; i + kFloatGroup <= nz; i += kFloatGroup) {
    const Lanes q0 = load_lanes(q + i), q1 = load_lanes(q + i + kLanes);
    const Lanes q2 = load_lanes(q + i + 2 * kLanes), q3 = load_lanes(q + i + 3 * kLanes);
    acc0 += halves_in_double(partial(s0 + i, q0, q1, q2, q3));
    acc1 += halves_in_double(partial(s1 + i, q0, q1, q2, q3));
    acc2 += halves_in_double(partial(s2 + i, q0, q1, q2, q3));
    acc3 += halves_in_double(partial(s3 + i, q0, q1, q2, q3));
  }
  double rest0 = 0, rest1 = 0, rest2 = 0, rest3 = 0;
  for (; i < nz; ++i) {
    const double qi = q[i];
    rest0 += static_cast<double>(s0[i]) * qi;
    rest1 += static_cast<double>(s1[i]) * qi;
    rest2 += static_cast<double>(s2[i]) * qi;
    rest3 += static_cast<double>(s3[i]) * qi;
  }
  out[0] = sum_lanes(acc0) + rest0;
  out[1] = sum_lanes(acc1) + rest1;
  out[2] = sum_lanes(acc2) + rest2;
  out[3] = sum_lanes(acc3) + rest3;
}

// sums[j] += sum_i s[j * ld + i] q[i] for the nb columns j (nz entries each,
// column stride ld) of a similarity block, and q (nz); four columns at a
// time, a short last group repeating its last column in the spare slots.
void add_weighted_column_sums(double* sums, const float* s, Index ld, const float* q, Index nz, Index nb) {
  for (Index j = 0; j < nb; j += 4) {
    const Index count = std::min<Index>(4, nb - j);
    const auto column = [&](Index c) { return s + (j + std::min(c, count - 1)) * ld; };
    double out[4];
    weighted_sums_four(out, column(0), column(1), column(2), column(3), q, nz);
    for (Index c = 0; c < count; ++c) sums[j + c] += out[c];
  }
}

// The d-entry vectors of the folded form cut into lanes: `full` entries in
// whole lane groups, then a tail of d - full < kLanes entries. For d >= 16
// the tail group is the last 16 entries (overlapping the previous group)
// with the lanes already summed masked off; for d < 16 it is the entries
// zero-padded.
struct FoldedLayout {
  Index d;
  Index full;      // d rounded down to a multiple of kLanes
  Index rest;      // d - full
  LaneBits mask;   // all ones on the tail lanes not yet summed (d >= 16)
  Lanes w_tail;    // w's tail group, masked or zero-padded

  FoldedLayout(const float* w, Index dim) : d(dim), full(dim / kLanes * kLanes), rest(dim - full), mask{}, w_tail{} {
    for (Index l = 0; l < kLanes; ++l) mask[l] = l >= kLanes - rest ? -1 : 0;
    if (rest == 0) return;
    w_tail = d >= kLanes ? keep_lanes(load_lanes(w + d - kLanes), mask) : load_partial(w, d);
  }
  // The tail group of the column z (d entries), masked or zero-padded like w_tail.
  Lanes tail(const float* z) const {
    return d >= kLanes ? keep_lanes(load_lanes(z + d - kLanes), mask) : load_partial(z, d);
  }
};

// phi[c] = folded_ratio(<z_c, w>, ||z_c||^2) for the four columns z_c (d
// each) and w (d). Every column takes the same instructions whatever its slot.
void folded_four(float (&phi)[4], const float* z0, const float* z1, const float* z2, const float* z3,
                 const float* w, const FoldedLayout& layout) {
  Lanes dot0 = {}, dot1 = {}, dot2 = {}, dot3 = {};
  Lanes nn0 = {}, nn1 = {}, nn2 = {}, nn3 = {};
  const auto accumulate = [&](Lanes wk, Lanes a0, Lanes a1, Lanes a2, Lanes a3) {
    dot0 += a0 * wk;
    nn0 += a0 * a0;
    dot1 += a1 * wk;
    nn1 += a1 * a1;
    dot2 += a2 * wk;
    nn2 += a2 * a2;
    dot3 += a3 * wk;
    nn3 += a3 * a3;
  };
  for (Index k = 0; k < layout.full; k += kLanes) {
    accumulate(load_lanes(w + k), load_lanes(z0 + k), load_lanes(z1 + k), load_lanes(z2 + k), load_lanes(z3 + k));
  }
  if (layout.rest) accumulate(layout.w_tail, layout.tail(z0), layout.tail(z1), layout.tail(z2), layout.tail(z3));
  const Lanes sums = sum_lanes_of_eight(dot0, nn0, dot1, nn1, dot2, nn2, dot3, nn3);
  phi[0] = folded_ratio(sums[0], sums[1]);
  phi[1] = folded_ratio(sums[2], sums[3]);
  phi[2] = folded_ratio(sums[4], sums[5]);
  phi[3] = folded_ratio(sums[6], sums[7]);
}

}  // namespace

void check_potential_set(const char* who, Index set_size, Index values_size) {
  if (set_size < 1) {
    throw std::invalid_argument(std::string(who) +
                                ": Z is empty (|Z| = 0); the potential needs at least one (e_i, q_i) pair");
  }
  if (values_size != set_size) {
    throw std::invalid_argument(std::string(who) + ": q has " + std::to_string(values_size) +
                                " entries but E has |Z| = " + std::to_string(set_size) + " columns");
  }
}

void check_potential_queries(const char* who, Index phi_size, Index query_dim, Index batch, Index embedding_dim) {
  if (query_dim != embedding_dim) {
    throw std::invalid_argument(std::string(who) + ": the queries have dimension d = " + std::to_string(query_dim) +
                                " (Zq is " + shape(query_dim, batch) +
                                ") but Z's embeddings have dimension d = " + std::to_string(embedding_dim));
  }
  if (phi_size != batch) {
    throw std::invalid_argument(std::string(who) + ": phi has " + std::to_string(phi_size) +
                                " entries but the batch has B = " + std::to_string(batch) + " query columns");
  }
}

void normalize_columns(Eigen::Ref<Eigen::MatrixXf> unit, const Eigen::Ref<const Eigen::MatrixXf>& x) {
  if (unit.rows() != x.rows() || unit.cols() != x.cols()) {
    throw std::invalid_argument("normalize_columns: output is " + shape(unit.rows(), unit.cols()) + " but input is " +
                                shape(x.rows(), x.cols()));
  }
  const Index d = x.rows();
  for (Index j = 0; j < x.cols(); ++j) {
    const float* xj = x.col(j).data();  // d
    float* uj = unit.col(j).data();     // d
    double squared_norm = 0;
#pragma omp simd reduction(+ : squared_norm)
    for (Index k = 0; k < d; ++k) squared_norm += static_cast<double>(xj[k]) * static_cast<double>(xj[k]);
    const double inverse_norm = squared_norm > 0 ? 1.0 / std::sqrt(squared_norm) : 0.0;
#pragma omp simd
    for (Index k = 0; k < d; ++k) uj[k] = static_cast<float>(static_cast<double>(xj[k]) * inverse_norm);
  }
}

void fold_potential_weights(Eigen::Ref<Eigen::VectorXf> w, const Eigen::Ref<const Eigen::MatrixXf>& embeddings,
                            const Eigen::Ref<const Eigen::VectorXf>& values) {
  check_potential_set("fold_potential_weights", embeddings.cols(), values.size());
  if (w.size() != embeddings.rows()) {
    throw std::invalid_argument("fold_potential_weights: w has " + std::to_string(w.size()) +
                                " entries but E has d = " + std::to_string(embeddings.rows()) + " rows");
  }
  const Index d = embeddings.rows();
  Eigen::VectorXd sum = Eigen::VectorXd::Zero(d);  // d: sum_i q_i e_i / ||e_i||
  for (Index i = 0; i < embeddings.cols(); ++i) {
    const float* e = embeddings.col(i).data();  // d
    double squared_norm = 0;
#pragma omp simd reduction(+ : squared_norm)
    for (Index k = 0; k < d; ++k) squared_norm += static_cast<double>(e[k]) * static_cast<double>(e[k]);
    if (!(squared_norm > 0)) continue;  // a zero e_i contributes 0
    const double coefficient = static_cast<double>(values[i]) / std::sqrt(squared_norm);
    double* s = sum.data();
#pragma omp simd
    for (Index k = 0; k < d; ++k) s[k] += coefficient * static_cast<double>(e[k]);
  }
  const double set_size = static_cast<double>(embeddings.cols());
  for (Index k = 0; k < d; ++k) w[k] = static_cast<float>(sum[k] / set_size);
}

void potential_explicit(Eigen::Ref<Eigen::VectorXf> phi, const Eigen::Ref<const Eigen::MatrixXf>& queries,
                        const Eigen::Ref<const Eigen::MatrixXf>& unit_embeddings_t,
                        const Eigen::Ref<const Eigen::VectorXf>& values, PotentialScratch& scratch) {
  check_potential_set("potential_explicit", unit_embeddings_t.rows(), values.size());
  check_potential_queries("potential_explicit", phi.size(), queries.rows(), queries.cols(), unit_embeddings_t.cols());
  const Index d = queries.rows();
  const Index batch = queries.cols();
  const Index set_size = unit_embeddings_t.rows();
  if (batch == 0) return;
  // Narrow batches get taller Z blocks: fewer, larger GEMM calls in the same
  // similarity budget.
  const Index query_block = std::min(batch, kPotentialQueryBlock);
  const Index z_block = std::min(set_size, std::max<Index>(1, kPotentialSimilarityFloats / query_block));
  grow(scratch.unit_queries, d * query_block);
  grow(scratch.similarity, z_block * query_block);
  grow(scratch.sums, query_block);
  double* sums = scratch.sums.data();  // query_block
  for (Index j0 = 0; j0 < batch; j0 += query_block) {
    const Index nb = std::min(query_block, batch - j0);
    Eigen::Map<Eigen::MatrixXf> unit_queries(scratch.unit_queries.data(), d, nb);  // d x nb
    normalize_columns(unit_queries, queries.middleCols(j0, nb));
    std::fill_n(sums, nb, 0.0);
    for (Index i0 = 0; i0 < set_size; i0 += z_block) {
      const Index nz = std::min(z_block, set_size - i0);
      float* similarity = scratch.similarity.data();  // nz x nb: cos(e_i, z_j), rows i0 .. i0 + nz of E^T Zq
      simd::dense_forward(similarity, nz, unit_embeddings_t.data() + i0, unit_embeddings_t.outerStride(),
                          unit_queries.data(), d, nullptr, nz, d, nb, false);
      add_weighted_column_sums(sums, similarity, nz, values.data() + i0, nz, nb);
    }
    for (Index j = 0; j < nb; ++j) phi[j0 + j] = static_cast<float>(sums[j] / static_cast<double>(set_size));
  }
}

void potential_folded(Eigen::Ref<Eigen::VectorXf> phi, const Eigen::Ref<const Eigen::MatrixXf>& queries,
                      const Eigen::Ref<const Eigen::VectorXf>& weights) {
  check_potential_queries("potential_folded", phi.size(), queries.rows(), queries.cols(), weights.size());
  const Index d = queries.rows();
  const Index batch = queries.cols();
  const Index stride = queries.outerStride();
  const float* z = queries.data();  // d x B, column stride `stride`
  const float* w = weights.data();  // d
  const FoldedLayout layout(w, d);
  // Columns go four at a time; a short last group repeats its last column in
  // the spare slots, so every column runs through the same code.
  for (Index j = 0; j < batch; j += 4) {
    const Index count = std::min<Index>(4, batch - j);
    const auto column = [&](Index c) { return z + (j + std::min(c, count - 1)) * stride; };
    float out[4];
    folded_four(out, column(0), column(1), column(2), column(3), w, layout);
    for (Index c = 0; c < count; ++c) phi[j + c] = out[c];
  }
}

}  // namespace qshape::kernels
