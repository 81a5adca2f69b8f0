// The potential of the shaped reward (docs/design.md, "The method"):
//   Phi(s, a) = (1/|Z|) * sum_i cos(z(s, a), e_i) * q_i,  cos(x, y) = <x, y> / (||x|| ||y||),
// over the set Z = {(e_i, q_i)} of source embeddings e_i and source values q_i.
//
// Layout (samples are columns, as in the MLP activations): E is (d x |Z|)
// column-major, embedding e_i is column i (contiguous); q is (|Z|); a query
// batch Zq is (d x B) with query z_j in column j; the potentials are (B).
// (docs/design.md writes E as |Z| rows of length d; this is the same matrix
// transposed, so the source network's last-hidden-layer activations can be
// used as they are.)
//
// Zero vectors: cos(x, 0) = cos(0, y) = 0. A zero query (possible after ReLU)
// has Phi = 0 exactly, never NaN; a zero e_i contributes 0 to every Phi but
// still counts in |Z|.
//
// Two forms, equal in exact arithmetic:
//   explicit: Phi = normalize_cols(Zq)^T (B x d) . normalize_cols(E) (d x |Z|) . q / |Z|:
//             every cosine is formed (float GEMM, blocked so the similarity
//             block stays in L2), then weighted by q and summed (four
//             products in float, then in double).
//             The reference form, and the basis of any non-linear similarity.
//   folded:   w = normalize_cols(E) . q / |Z| (d) once, then
//             Phi_j = <z_j, w> / ||z_j||: one float pass over Zq (the fast path).
// Accuracy, against Phi computed exactly from the same float inputs, with
// u = 2^-24 (half FLT_EPSILON) and S = sum_i |q_i| / |Z|:
//   |Phi_explicit - Phi| <= (d + 8) u S,   |Phi_folded - Phi| <= (1.5 d + 4) u S
// (the argument is in kernels/potential.hpp). Neither bound grows with |Z|.
// Range: the folded form sums squares of query entries in float, so a query
// needs ||z||^2 inside the float range (roughly 1e-19 <= |z_k| <= 1e19 for the
// entries that matter); a query whose squared norm underflows to 0 counts as
// zero. The explicit form normalises in double and has no such limit.
#pragma once

#include "qshape/core/eigen.hpp"
#include "qshape/kernels/potential_kernels.hpp"

namespace qshape {

// The set Z, normalised and folded once, evaluating Phi for query batches.
class PotentialModel {
 public:
  // Builds the model from E (d x |Z|, e_i in column i) and q (|Z|): normalises
  // E's columns and folds w. Throws std::invalid_argument if |Z| = 0, d = 0,
  // q's length differs from |Z|, or E or q holds a non-finite value.
  PotentialModel(const Eigen::Ref<const Eigen::MatrixXf>& embeddings, const Eigen::Ref<const Eigen::VectorXf>& values);

  // d, the embedding dimension.
  Eigen::Index dim() const { return unit_embeddings_.rows(); }
  // |Z|, the number of stored pairs.
  Eigen::Index size() const { return unit_embeddings_.cols(); }
  // normalize_cols(E) (d x |Z|): unit columns, zero columns of E stay zero.
  const Eigen::MatrixXf& unit_embeddings() const { return unit_embeddings_; }
  // q (|Z|).
  const Eigen::VectorXf& values() const { return values_; }
  // w (d) = normalize_cols(E) . q / |Z|, accumulated in double and rounded once.
  const Eigen::VectorXf& folded_weights() const { return weights_; }

  // phi (B) = the explicit form for the queries Zq (d x B). Throws
  // std::invalid_argument if Zq has other than d rows or phi's length is not
  // B. Uses the model's scratch, so concurrent calls need one model each (or
  // kernels::potential_explicit with a scratch per thread).
  void explicit_form(Eigen::Ref<Eigen::VectorXf> phi, const Eigen::Ref<const Eigen::MatrixXf>& queries);
  // phi (B) = the folded form for the queries Zq (d x B); phi_j depends on
  // z_j alone, bit for bit, whatever B and j. Same exceptions as explicit_form.
  void folded_form(Eigen::Ref<Eigen::VectorXf> phi, const Eigen::Ref<const Eigen::MatrixXf>& queries) const;

 private:
  Eigen::MatrixXf unit_embeddings_;  // d x |Z|
  Eigen::VectorXf values_;           // |Z|
  Eigen::VectorXf weights_;          // d
  PotentialScratch scratch_;
};

}  // namespace qshape
