// Reference potential: plain double loops straight from the formula
// Phi(z) = (1/|Z|) sum_i cos(z, e_i) q_i (this file is compiled without fused
// multiply-add and without builtin folding).
#include <cmath>
#include <cstddef>
#include <vector>

#include "qshape/kernels/potential_kernels.hpp"

namespace qshape::kernels {

void potential_reference_double(Eigen::Ref<Eigen::VectorXd> phi, const Eigen::Ref<const Eigen::MatrixXf>& queries,
                                const Eigen::Ref<const Eigen::MatrixXf>& embeddings,
                                const Eigen::Ref<const Eigen::VectorXf>& values) {
  check_potential_set("potential_reference_double", embeddings.cols(), values.size());
  check_potential_queries("potential_reference_double", phi.size(), queries.rows(), queries.cols(), embeddings.rows());
  const Eigen::Index d = queries.rows();
  const Eigen::Index set_size = embeddings.cols();
  std::vector<double> embedding_norm(static_cast<std::size_t>(set_size));  // |Z|: ||e_i||
  for (Eigen::Index i = 0; i < set_size; ++i) {
    double squared_norm = 0;
    for (Eigen::Index k = 0; k < d; ++k) {
      squared_norm += static_cast<double>(embeddings(k, i)) * static_cast<double>(embeddings(k, i));
    }
    embedding_norm[static_cast<std::size_t>(i)] = std::sqrt(squared_norm);
  }
  for (Eigen::Index j = 0; j < queries.cols(); ++j) {
    double squared_norm = 0;
    for (Eigen::Index k = 0; k < d; ++k) {
      squared_norm += static_cast<double>(queries(k, j)) * static_cast<double>(queries(k, j));
    }
    const double query_norm = std::sqrt(squared_norm);
    double sum = 0;
    for (Eigen::Index i = 0; i < set_size; ++i) {
      double dot = 0;
      for (Eigen::Index k = 0; k < d; ++k) dot += static_cast<double>(queries(k, j)) * static_cast<double>(embeddings(k, i));
      const double norms = query_norm * embedding_norm[static_cast<std::size_t>(i)];
      const double cosine = norms > 0 ? dot / norms : 0.0;
      sum += cosine * static_cast<double>(values[i]);
    }
    phi[j] = sum / static_cast<double>(set_size);
  }
}

}  // namespace qshape::kernels
