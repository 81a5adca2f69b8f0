// Kernels of the potential Phi (docs/potential.md): the explicit and the folded form beside a plain double loop
// from the formula. Outputs first, then inputs; std::invalid_argument for |Z| = 0 or mismatched shapes; an empty
// batch (B = 0) is a no-op. Error bounds: docs/potential.md.
#pragma once

#include "qshape/core/eigen.hpp"

namespace qshape {

// Working memory of the explicit form: flat column-major buffers, grown when
// a call needs more and reused otherwise (no allocation in steady state).
struct PotentialScratch {
  Eigen::VectorXf unit_queries;  // d * (query block width): normalised query columns of the current block
  Eigen::VectorXf similarity;    // (Z block height) * (query block width): cos(e_i, z_j) of the current block pair
  Eigen::VectorXd sums;          // (query block width): sum_i cos(e_i, z_j) q_i so far
};

}  // namespace qshape

namespace qshape::kernels {

// Query columns normalised per block of the explicit form.
inline constexpr Eigen::Index kPotentialQueryBlock = 512;
// Floats of one similarity block (Z block height x query block width): 512 KiB,
// so the block and the normalised queries stay in a 2 MiB L2.
inline constexpr Eigen::Index kPotentialSimilarityFloats = 256 * 512;

// Throws std::invalid_argument naming `who` unless |Z| >= 1 and q has |Z| entries.
void check_potential_set(const char* who, Eigen::Index set_size, Eigen::Index values_size);
// Throws std::invalid_argument naming `who` unless the queries (query_dim x
// batch) have Z's embedding dimension and phi has one entry per query.
void check_potential_queries(const char* who, Eigen::Index phi_size, Eigen::Index query_dim, Eigen::Index batch,
                             Eigen::Index embedding_dim);

// unit (d x n) = the columns of x (d x n) divided by their Euclidean norms,
// computed in double and rounded once; a zero column stays zero. unit and x
// must have the same shape and must not alias.
void normalize_columns(Eigen::Ref<Eigen::MatrixXf> unit, const Eigen::Ref<const Eigen::MatrixXf>& x);

// w (d) = normalize_cols(E) (d x |Z|) . q (|Z|) / |Z|, from the raw E,
// accumulated in double and rounded once.
void fold_potential_weights(Eigen::Ref<Eigen::VectorXf> w, const Eigen::Ref<const Eigen::MatrixXf>& embeddings,
                            const Eigen::Ref<const Eigen::VectorXf>& values);

// phi (B) = normalize_cols(Zq)^T (B x d) . unit_e (d x |Z|) . q (|Z|) / |Z|,
// from unit_embeddings_t = unit_e^T (|Z| x d, row i the unit e_i; unit_e = normalize_columns(E)): blocks of
// kPotentialQueryBlock query columns times blocks of Z, one float GEMM per block pair into
// scratch.similarity (the dense layers' product), whose q-weighted column sums accumulate in double (four
// products at a time summed in float first).
void potential_explicit(Eigen::Ref<Eigen::VectorXf> phi, const Eigen::Ref<const Eigen::MatrixXf>& queries,
                        const Eigen::Ref<const Eigen::MatrixXf>& unit_embeddings_t,
                        const Eigen::Ref<const Eigen::VectorXf>& values, PotentialScratch& scratch);

// phi (B): phi_j = <z_j, w> / ||z_j|| for the columns z_j of Zq (d x B), and 0
// where ||z_j||^2 is 0; w (d) from fold_potential_weights. One float pass over
// Zq, four columns at a time; phi_j depends on z_j and w alone, bit for bit.
void potential_folded(Eigen::Ref<Eigen::VectorXf> phi, const Eigen::Ref<const Eigen::MatrixXf>& queries,
                      const Eigen::Ref<const Eigen::VectorXf>& weights);

// phi (B) = (1/|Z|) sum_i cos(z_j, e_i) q_i for the columns z_j of Zq (d x B)
// and e_i of the raw E (d x |Z|), q (|Z|): plain double loops, i ascending,
// cos = 0 when either norm is 0.
void potential_reference_double(Eigen::Ref<Eigen::VectorXd> phi, const Eigen::Ref<const Eigen::MatrixXf>& queries,
                                const Eigen::Ref<const Eigen::MatrixXf>& embeddings,
                                const Eigen::Ref<const Eigen::VectorXf>& values);

}  // namespace qshape::kernels
