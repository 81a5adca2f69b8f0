// The potential Phi(s, a) = (1/|Z|) sum_i cos(z(s, a), e_i) q_i over Z = {(e_i, q_i)}, cos(x, 0) = 0, in an
// explicit and a folded form; E is (d x |Z|) with e_i in column i, queries Zq (d x B) with z_j in column j.
// Layout, zero vectors, accuracy bounds and range: docs/potential.md.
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
  Eigen::Index dim() const { return unit_embeddings_t_.cols(); }
  // |Z|, the number of stored pairs.
  Eigen::Index size() const { return unit_embeddings_t_.rows(); }
  // normalize_cols(E)^T (|Z| x d): row i the unit e_i, zero for a zero column of E (the layout of the
  // explicit form's product).
  const Eigen::MatrixXf& unit_embeddings_t() const { return unit_embeddings_t_; }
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
  Eigen::MatrixXf unit_embeddings_t_;  // |Z| x d
  Eigen::VectorXf values_;             // |Z|
  Eigen::VectorXf weights_;            // d
  PotentialScratch scratch_;
};

}  // namespace qshape
