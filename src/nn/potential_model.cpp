// PotentialModel: validation and storage around the potential kernels.
#include "qshape/nn/potential_model.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "qshape/kernels/potential_kernels.hpp"

namespace qshape {

namespace {

// Throws std::invalid_argument naming the first non-finite entry of m (rows x cols), called `name`.
void check_finite(const Eigen::Ref<const Eigen::MatrixXf>& m, const char* name) {
  if (m.allFinite()) return;
  for (Eigen::Index j = 0; j < m.cols(); ++j) {
    for (Eigen::Index i = 0; i < m.rows(); ++i) {
      if (!std::isfinite(m(i, j))) {
        throw std::invalid_argument(std::string("PotentialModel: ") + name + "(" + std::to_string(i) + ", " +
                                    std::to_string(j) + ") = " + std::to_string(m(i, j)) + " is not finite");
      }
    }
  }
}

}  // namespace

PotentialModel::PotentialModel(const Eigen::Ref<const Eigen::MatrixXf>& embeddings,
                               const Eigen::Ref<const Eigen::VectorXf>& values) {
  kernels::check_potential_set("PotentialModel", embeddings.cols(), values.size());
  if (embeddings.rows() < 1) {
    throw std::invalid_argument("PotentialModel: E is " + std::to_string(embeddings.rows()) + " x " +
                                std::to_string(embeddings.cols()) + "; the embedding dimension d must be >= 1");
  }
  check_finite(embeddings, "E");
  check_finite(values, "q");
  Eigen::MatrixXf unit_embeddings(embeddings.rows(), embeddings.cols());
  kernels::normalize_columns(unit_embeddings, embeddings);
  unit_embeddings_t_ = unit_embeddings.transpose();
  values_ = values;
  weights_.resize(embeddings.rows());
  kernels::fold_potential_weights(weights_, embeddings, values);
}

void PotentialModel::explicit_form(Eigen::Ref<Eigen::VectorXf> phi, const Eigen::Ref<const Eigen::MatrixXf>& queries) {
  kernels::potential_explicit(phi, queries, unit_embeddings_t_, values_, scratch_);
}

void PotentialModel::folded_form(Eigen::Ref<Eigen::VectorXf> phi, const Eigen::Ref<const Eigen::MatrixXf>& queries) const {
  kernels::potential_folded(phi, queries, weights_);
}

}  // namespace qshape
