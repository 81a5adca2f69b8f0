// Tests of the potential Phi (include/qshape/nn/potential_model.hpp, include/qshape/kernels/potential_kernels.hpp):
// the explicit and the folded form against the plain double loop, their
// agreement, zero vectors, scaling invariance, a hand-computed example,
// blocking boundaries, and the validation messages.
//
// Tolerance. With S = sum_i |q_i| / |Z| and eps = FLT_EPSILON = 2u, the bounds
// derived in include/qshape/kernels/potential_kernels.hpp are (d + 8) u S (explicit) and
// (1.5 d + 4) u S (folded) against Phi computed exactly from the float
// inputs; the double reference is that exact value to within about
// (d + |Z|) 2^-53 S. Both bounds are below form_tolerance = (d + 4) eps S,
// and explicit vs folded differ by at most their sum, below
// 2 (d + 4) eps S. Neither grows with |Z|: the forms sum over Z in double.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <iostream>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "qshape/kernels/potential_kernels.hpp"
#include "qshape/nn/potential_model.hpp"
#include "qshape/core/rng.hpp"

namespace {

using Eigen::Index;
using qshape::PotentialModel;

constexpr float kEps = std::numeric_limits<float>::epsilon();

// rows x cols, entries uniform in [low, high) from stream (seed, 11).
Eigen::MatrixXf random_matrix(Index rows, Index cols, std::uint64_t seed, double low = -1.0, double high = 1.0) {
  qshape::RandomStream rng(qshape::stream_key(seed, 11));
  Eigen::MatrixXf m(rows, cols);
  for (Index j = 0; j < cols; ++j) {
    for (Index i = 0; i < rows; ++i) m(i, j) = static_cast<float>(rng.next_uniform(low, high));
  }
  return m;
}

// S = sum_i |q_i| / |Z|, the scale of every error bound.
double value_scale(const Eigen::VectorXf& q) { return q.cast<double>().cwiseAbs().sum() / static_cast<double>(q.size()); }

double form_tolerance(Index d, const Eigen::VectorXf& q) {
  return static_cast<double>(d + 4) * kEps * value_scale(q);
}

Eigen::VectorXd reference(const Eigen::MatrixXf& queries, const Eigen::MatrixXf& e, const Eigen::VectorXf& q) {
  Eigen::VectorXd phi(queries.cols());
  qshape::kernels::potential_reference_double(phi, queries, e, q);
  return phi;
}

struct Forms {
  Eigen::VectorXf explicit_phi;  // B
  Eigen::VectorXf folded_phi;    // B
};

Forms both_forms(PotentialModel& model, const Eigen::Ref<const Eigen::MatrixXf>& queries) {
  Forms f{Eigen::VectorXf(queries.cols()), Eigen::VectorXf(queries.cols())};
  model.explicit_form(f.explicit_phi, queries);
  model.folded_form(f.folded_phi, queries);
  return f;
}

// Checks both forms against the reference and each other, column by column.
void expect_forms_match(const Forms& f, const Eigen::VectorXd& ref, Index d, const Eigen::VectorXf& q,
                        const std::string& where) {
  const double tol = form_tolerance(d, q);
  for (Index j = 0; j < ref.size(); ++j) {
    EXPECT_LE(std::abs(f.explicit_phi[j] - ref[j]), tol) << where << " explicit, column " << j;
    EXPECT_LE(std::abs(f.folded_phi[j] - ref[j]), tol) << where << " folded, column " << j;
    EXPECT_LE(std::abs(f.explicit_phi[j] - f.folded_phi[j]), 2 * tol) << where << " explicit vs folded, column " << j;
  }
}

TEST(Potential, BothFormsMatchTheDoubleLoopOverShapes) {
  const std::vector<Index> batches = {0, 1, 2, 3, 7, 15, 16, 17, 31, 32, 33, 63, 64, 65, 255};
  const std::vector<Index> set_sizes = {1, 2, 17, 1000};
  const std::vector<Index> dims = {1, 3, 16, 64, 65, 300};
  double worst = 0;  // largest |error| / form_tolerance seen, over both forms
  std::uint64_t seed = 1;
  for (Index set_size : set_sizes) {
    for (Index d : dims) {
      const Eigen::MatrixXf e = random_matrix(d, set_size, seed++);
      const Eigen::VectorXf q = random_matrix(set_size, 1, seed++, -50.0, 10.0);
      PotentialModel model(e, q);
      for (Index b : batches) {
        const Eigen::MatrixXf queries = random_matrix(d, b, seed++);
        const Forms f = both_forms(model, queries);
        const Eigen::VectorXd ref = reference(queries, e, q);
        expect_forms_match(f, ref, d, q, "|Z| " + std::to_string(set_size) + " d " + std::to_string(d) + " B " +
                                             std::to_string(b));
        const double tol = form_tolerance(d, q);
        for (Index j = 0; j < b; ++j) {
          worst = std::max({worst, std::abs(f.explicit_phi[j] - ref[j]) / tol, std::abs(f.folded_phi[j] - ref[j]) / tol});
        }
      }
    }
  }
  std::cout << "largest error seen: " << worst << " of the tolerance\n";
}

TEST(Potential, BlockBoundariesOfTheExplicitForm) {
  // B = 1100: query blocks 512, 512, 76; |Z| = 600: Z blocks 256, 256, 88.
  const Index d = 17, set_size = 600, b = 1100;
  const Eigen::MatrixXf e = random_matrix(d, set_size, 21);
  const Eigen::VectorXf q = random_matrix(set_size, 1, 22, -10.0, 10.0);
  PotentialModel model(e, q);
  const Eigen::MatrixXf queries = random_matrix(d, b, 23);
  expect_forms_match(both_forms(model, queries), reference(queries, e, q), d, q, "B 1100");
  // A narrower call after a wider one reuses the grown scratch.
  const Eigen::MatrixXf few = random_matrix(d, 5, 24);
  expect_forms_match(both_forms(model, few), reference(few, e, q), d, q, "B 5 after B 1100");
}

TEST(Potential, ScratchStaysWithinTheSimilarityBudget) {
  // A narrow batch takes tall Z blocks, a wide one short blocks: the scratch
  // holds one block either way.
  const Index d = 8, set_size = 3000;
  const Eigen::MatrixXf e = random_matrix(d, set_size, 25);
  const Eigen::VectorXf q = random_matrix(set_size, 1, 26, -10.0, 10.0);
  Eigen::MatrixXf unit_e(d, set_size);
  qshape::kernels::normalize_columns(unit_e, e);
  qshape::PotentialScratch scratch;
  for (Index b : {1, 600, 3}) {
    const Eigen::MatrixXf queries = random_matrix(d, b, 27 + static_cast<std::uint64_t>(b));
    Forms f{Eigen::VectorXf(b), Eigen::VectorXf(b)};
    qshape::kernels::potential_explicit(f.explicit_phi, queries, unit_e.transpose(), q, scratch);
    Eigen::VectorXf w(d);
    qshape::kernels::fold_potential_weights(w, e, q);
    qshape::kernels::potential_folded(f.folded_phi, queries, w);
    expect_forms_match(f, reference(queries, e, q), d, q, "kernels, B " + std::to_string(b));
    EXPECT_LE(scratch.similarity.size(), qshape::kernels::kPotentialSimilarityFloats) << "after B " << b;
  }
}

TEST(Potential, StridedQueryViews) {
  const Index d = 33, set_size = 40, b = 19;
  const Eigen::MatrixXf e = random_matrix(d, set_size, 31);
  const Eigen::VectorXf q = random_matrix(set_size, 1, 32, -5.0, 5.0);
  PotentialModel model(e, q);
  const Eigen::MatrixXf tall = random_matrix(d + 7, b, 33);  // the queries are its top d rows
  const Eigen::MatrixXf queries = tall.topRows(d);
  expect_forms_match(both_forms(model, tall.topRows(d)), reference(queries, e, q), d, q, "topRows view");
}

TEST(Potential, ZeroQueriesGiveExactlyZero) {
  for (Index d : {1, 3, 16, 65, 300}) {
    const Eigen::MatrixXf e = random_matrix(d, 50, 40 + static_cast<std::uint64_t>(d));
    const Eigen::VectorXf q = random_matrix(50, 1, 41, -20.0, 20.0);
    PotentialModel model(e, q);
    for (Index b : {1, 4, 5, 33}) {
      Eigen::MatrixXf queries = random_matrix(d, b, 42);
      for (Index j = 0; j < b; j += 3) queries.col(j).setZero();
      if (b > 1) queries.col(1).setConstant(-0.0f);  // ReLU can give negative zeros
      const Forms f = both_forms(model, queries);
      const Eigen::VectorXd ref = reference(queries, e, q);
      for (Index j = 0; j < b; ++j) {
        if (queries.col(j).squaredNorm() != 0.0f) continue;
        EXPECT_EQ(f.explicit_phi[j], 0.0f) << "d " << d << " B " << b << " column " << j;
        EXPECT_EQ(f.folded_phi[j], 0.0f) << "d " << d << " B " << b << " column " << j;
        EXPECT_EQ(ref[j], 0.0);
      }
      expect_forms_match(f, ref, d, q, "zero columns d " + std::to_string(d));
    }
  }
}

TEST(Potential, ZeroEmbeddingInZContributesNothing) {
  const Index d = 24, set_size = 30, b = 9;
  Eigen::MatrixXf e = random_matrix(d, set_size, 51);
  e.col(7).setZero();
  const Eigen::VectorXf q = random_matrix(set_size, 1, 52, -10.0, 10.0);
  PotentialModel model(e, q);
  const Eigen::MatrixXf queries = random_matrix(d, b, 53);
  const Forms f = both_forms(model, queries);
  ASSERT_TRUE(f.explicit_phi.allFinite());
  ASSERT_TRUE(f.folded_phi.allFinite());
  EXPECT_TRUE(model.unit_embeddings_t().row(7).isZero(0.0f));
  expect_forms_match(f, reference(queries, e, q), d, q, "zero e_7");
  // Phi over Z equals (|Z| - 1)/|Z| times Phi over Z without the zero pair.
  Eigen::MatrixXf e_rest(d, set_size - 1);
  Eigen::VectorXf q_rest(set_size - 1);
  e_rest << e.leftCols(7), e.rightCols(set_size - 8);
  q_rest << q.head(7), q.tail(set_size - 8);
  const Eigen::VectorXd rest = reference(queries, e_rest, q_rest);
  const double ratio = static_cast<double>(set_size - 1) / static_cast<double>(set_size);
  for (Index j = 0; j < b; ++j) {
    EXPECT_LE(std::abs(f.folded_phi[j] - ratio * rest[j]), form_tolerance(d, q)) << "column " << j;
    EXPECT_LE(std::abs(f.explicit_phi[j] - ratio * rest[j]), form_tolerance(d, q)) << "column " << j;
  }

  // Every e_i zero: Phi is 0 exactly.
  PotentialModel zero_model(Eigen::MatrixXf::Zero(d, set_size), q);
  const Forms z = both_forms(zero_model, queries);
  EXPECT_TRUE(z.explicit_phi.isZero(0.0f));
  EXPECT_TRUE(z.folded_phi.isZero(0.0f));
}

TEST(Potential, ScalingTheQueryByAPositiveConstantChangesNothing) {
  const Index d = 65, set_size = 200, b = 37;
  const Eigen::MatrixXf e = random_matrix(d, set_size, 61);
  const Eigen::VectorXf q = random_matrix(set_size, 1, 62, -30.0, 5.0);
  PotentialModel model(e, q);
  const Eigen::MatrixXf queries = random_matrix(d, b, 63, 0.0, 2.0);
  const Forms base = both_forms(model, queries);
  // Powers of two scale exactly, so the results are bit-identical.
  for (float c : {0x1p-20f, 0.25f, 4.0f, 0x1p20f}) {
    const Eigen::MatrixXf scaled = c * queries;
    const Forms f = both_forms(model, scaled);
    EXPECT_EQ(f.explicit_phi, base.explicit_phi) << "c = " << c;
    EXPECT_EQ(f.folded_phi, base.folded_phi) << "c = " << c;
  }
  // Other constants round c z, which moves each form by at most its bound.
  for (float c : {1e-3f, 3.7f, 1e4f}) {
    const Eigen::MatrixXf scaled = c * queries;
    const Forms f = both_forms(model, scaled);
    for (Index j = 0; j < b; ++j) {
      EXPECT_LE(std::abs(f.explicit_phi[j] - base.explicit_phi[j]), 2 * form_tolerance(d, q)) << "c " << c;
      EXPECT_LE(std::abs(f.folded_phi[j] - base.folded_phi[j]), 2 * form_tolerance(d, q)) << "c " << c;
    }
  }
}

TEST(Potential, HandComputedTwoDimensionalExample) {
  // e = (1, 0), (0, 1); q = (2, 4). z = (1, 1): both cosines 1/sqrt 2, so
  // Phi = (2 + 4) / (2 sqrt 2). z = (2, 0): cosines 1 and 0, Phi = 2 / 2 = 1.
  // z = (0, -3): cosines 0 and -1, Phi = -4 / 2 = -2.
  Eigen::MatrixXf e(2, 2);
  e << 1, 0, 0, 1;
  Eigen::VectorXf q(2);
  q << 2, 4;
  PotentialModel model(e, q);
  EXPECT_EQ(model.folded_weights(), Eigen::Vector2f(1, 2));  // (2 (1, 0) + 4 (0, 1)) / 2
  Eigen::MatrixXf queries(2, 3);
  queries << 1, 2, 0,  //
      1, 0, -3;
  const Forms f = both_forms(model, queries);
  const double expected[3] = {6.0 / (2.0 * std::sqrt(2.0)), 1.0, -2.0};
  const Eigen::VectorXd ref = reference(queries, e, q);
  for (Index j = 0; j < 3; ++j) {
    const double tol = 2 * kEps * std::abs(expected[j]);
    EXPECT_NEAR(f.explicit_phi[j], expected[j], tol) << "column " << j;
    EXPECT_NEAR(f.folded_phi[j], expected[j], tol) << "column " << j;
    EXPECT_NEAR(ref[j], expected[j], 1e-15) << "column " << j;
  }
}

TEST(Potential, FoldedColumnDependsOnItsQueryAlone) {
  const Index d = 19, set_size = 12, b = 23;
  const Eigen::MatrixXf e = random_matrix(d, set_size, 71);
  const Eigen::VectorXf q = random_matrix(set_size, 1, 72, -3.0, 3.0);
  const PotentialModel model(e, q);
  const Eigen::MatrixXf queries = random_matrix(d, b, 73);
  Eigen::VectorXf whole(b);
  model.folded_form(whole, queries);
  for (Index start = 0; start < b; ++start) {
    for (Index width : {1, 2, 3, 5}) {
      if (start + width > b) continue;
      Eigen::VectorXf part(width);
      model.folded_form(part, queries.middleCols(start, width));
      for (Index c = 0; c < width; ++c) {
        EXPECT_EQ(part[c], whole[start + c]) << "column " << start + c << " in a batch of " << width;
      }
    }
  }
}

// Runs f, expecting std::invalid_argument whose message contains every one of `parts`.
template <class F>
void expect_invalid(F f, const std::vector<std::string>& parts) {
  try {
    f();
    ADD_FAILURE() << "no exception";
  } catch (const std::invalid_argument& ex) {
    for (const std::string& p : parts) EXPECT_NE(std::string(ex.what()).find(p), std::string::npos) << ex.what();
  }
}

TEST(Potential, ValidationNamesTheProblem) {
  const Eigen::MatrixXf e = random_matrix(4, 10, 81);
  const Eigen::VectorXf q = random_matrix(10, 1, 82);
  PotentialModel model(e, q);
  Eigen::VectorXf phi(3);
  const Eigen::MatrixXf wrong_dim = random_matrix(5, 3, 83);
  expect_invalid([&] { model.explicit_form(phi, wrong_dim); }, {"d = 5", "5 x 3", "d = 4"});
  expect_invalid([&] { model.folded_form(phi, wrong_dim); }, {"d = 5", "5 x 3", "d = 4"});
  const Eigen::MatrixXf queries = random_matrix(4, 2, 84);
  expect_invalid([&] { model.explicit_form(phi, queries); }, {"phi has 3", "B = 2"});
  expect_invalid([&] { model.folded_form(phi, queries); }, {"phi has 3", "B = 2"});

  expect_invalid([] { PotentialModel(Eigen::MatrixXf(4, 0), Eigen::VectorXf(0)); }, {"|Z| = 0"});
  expect_invalid([&] { PotentialModel(e, q.head(9)); }, {"q has 9", "|Z| = 10"});
  expect_invalid([] { PotentialModel(Eigen::MatrixXf(0, 3), Eigen::VectorXf::Zero(3)); }, {"0 x 3", "d must be >= 1"});
  Eigen::MatrixXf bad_e = e;
  bad_e(2, 6) = std::numeric_limits<float>::quiet_NaN();
  expect_invalid([&] { PotentialModel(bad_e, q); }, {"E(2, 6)", "not finite"});
  Eigen::VectorXf bad_q = q;
  bad_q[8] = std::numeric_limits<float>::infinity();
  expect_invalid([&] { PotentialModel(e, bad_q); }, {"q(8, 0)", "not finite"});

  // The kernels check |Z| themselves.
  qshape::PotentialScratch scratch;
  Eigen::VectorXd phi_ref(2);
  Eigen::VectorXf w(4);
  const Eigen::MatrixXf empty_e(4, 0);
  const Eigen::VectorXf empty_q(0);
  expect_invalid([&] { qshape::kernels::potential_explicit(phi, queries, empty_e.transpose(), empty_q, scratch); },
                 {"|Z| = 0"});
  expect_invalid([&] { qshape::kernels::fold_potential_weights(w, empty_e, empty_q); }, {"|Z| = 0"});
  expect_invalid([&] { qshape::kernels::potential_reference_double(phi_ref, queries, empty_e, empty_q); },
                 {"|Z| = 0"});
}

TEST(Potential, EmptyBatchIsANoOp) {
  const Eigen::MatrixXf e = random_matrix(8, 5, 91);
  const Eigen::VectorXf q = random_matrix(5, 1, 92);
  PotentialModel model(e, q);
  Eigen::VectorXf phi(0);
  const Eigen::MatrixXf queries(8, 0);
  EXPECT_NO_THROW(model.explicit_form(phi, queries));
  EXPECT_NO_THROW(model.folded_form(phi, queries));
}

}  // namespace
