// Environment batches: action spaces, auto-reset semantics, bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

#include "qshape/envs/acrobot.hpp"
#include "qshape/envs/env_batch.hpp"
#include "qshape/core/action_space.hpp"
#include "qshape/envs/pendulum.hpp"
#include "qshape/envs/task.hpp"

namespace qshape {
namespace {

template <class F>
std::string error_of(F f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "no error";
}

#define EXPECT_ERROR_CONTAINS(statement, fragment) \
  EXPECT_NE(error_of([&] { statement; }).find(fragment), std::string::npos) << error_of([&] { statement; })

TEST(ActionSpace, DiscreteHasItsTrueShape) {
  const auto restricted = ActionSpace::discrete({-1, 1});
  EXPECT_EQ(restricted.num_actions(), 2u);
  EXPECT_EQ(restricted.torque(0), -1);
  EXPECT_EQ(restricted.torque(1), 1);
  EXPECT_EQ(restricted.describe(), "Discrete{-1, 1}");
  EXPECT_ERROR_CONTAINS(restricted.torque(2), "action 2 is not in the action space Discrete{-1, 1}");
  EXPECT_ERROR_CONTAINS(restricted.torque(-1), "action -1");
}

TEST(ActionSpace, ContinuousProjectsOntoNearestInterval) {
  const auto disjoint = ActionSpace::continuous({{-2, -1}, {1, 2}});
  EXPECT_EQ(disjoint.describe(), "Box[-2, -1] U [1, 2]");
  EXPECT_EQ(disjoint.project(-3), -2);
  EXPECT_EQ(disjoint.project(-1.5), -1.5);
  EXPECT_EQ(disjoint.project(-0.2), -1);
  EXPECT_EQ(disjoint.project(0.2), 1);
  EXPECT_EQ(disjoint.project(0.0), -1);  // tie: the lower interval
  EXPECT_EQ(disjoint.project(7), 2);
  const auto restricted = ActionSpace::continuous({{0, 2}});
  EXPECT_EQ(restricted.project(-1), 0);
  EXPECT_EQ(restricted.low(), 0);
  EXPECT_EQ(restricted.high(), 2);
}

TEST(ActionSpace, RejectsMalformedSpaces) {
  EXPECT_ERROR_CONTAINS(ActionSpace::discrete({}), "at least one torque");
  EXPECT_ERROR_CONTAINS(ActionSpace::discrete({1, 1}), "appears twice");
  EXPECT_ERROR_CONTAINS(ActionSpace::discrete({0, NAN}), "torque 1 is nan");
  EXPECT_ERROR_CONTAINS(ActionSpace::continuous({}), "at least one interval");
  EXPECT_ERROR_CONTAINS(ActionSpace::continuous({{2, 1}}), "[2, 1]");
  EXPECT_ERROR_CONTAINS(ActionSpace::continuous({{0, 2}, {1, 3}}), "increasing and disjoint");
}

template <class Batch>
class FamilyBatch : public ::testing::Test {};
using Batches = ::testing::Types<PendulumBatch<double>, PendulumBatch<float>, AcrobotBatch<double>,
                                 AcrobotBatch<float>>;
TYPED_TEST_SUITE(FamilyBatch, Batches);

template <class Real>
std::vector<Real> actions_for(const PendulumBatch<Real>& b, double value) {
  return std::vector<Real>(b.size(), static_cast<Real>(value));
}
template <class Real>
std::vector<std::int32_t> actions_for(const AcrobotBatch<Real>& b, double value) {
  return std::vector<std::int32_t>(b.size(), static_cast<std::int32_t>(value));
}

TYPED_TEST(FamilyBatch, RejectsEmptyBatch) { EXPECT_ERROR_CONTAINS(TypeParam(0, 1), "batch size must be positive, got 0"); }

TYPED_TEST(FamilyBatch, SameSeedSameStartsDifferentEnvsDiffer) {
  TypeParam a(64, 11), b(64, 11), c(64, 12);
  EXPECT_EQ(a.out.obs, b.out.obs);
  EXPECT_NE(a.out.obs, c.out.obs);
  for (std::size_t i = 1; i < 64; ++i) EXPECT_NE(a.out.obs[i], a.out.obs[0]);
}

TYPED_TEST(FamilyBatch, AutoResetKeepsFinalObservationAndReturn) {
  // Every env runs to its time limit; at that step the final_* columns hold
  // the episode that ended and obs the first observation of the next one.
  TypeParam batch(37, 5);
  const auto actions = actions_for(batch, 1);
  const std::size_t n = batch.size(), obs_dim = TypeParam::kObsDim;
  std::vector<double> returns(n, 0.0);
  std::vector<std::size_t> done_at(n, 0);
  for (int t = 1; t <= 600; ++t) {
    std::vector<typename TypeParam::Scalar> before(batch.out.obs.begin(), batch.out.obs.end());
    batch.step(actions.data());
    for (std::size_t i = 0; i < n; ++i) {
      returns[i] += batch.out.reward[i];
      const bool done = batch.out.terminated[i] || batch.out.truncated[i];
      if (!done) {
        EXPECT_EQ(batch.out.episode_step[i], t - static_cast<int>(done_at[i]));
        continue;
      }
      EXPECT_EQ(batch.out.final_length[i], t - static_cast<int>(done_at[i]));
      EXPECT_NEAR(batch.out.final_return[i], returns[i], 1e-3 * std::abs(returns[i]));
      EXPECT_EQ(batch.out.episode_step[i], 0);
      EXPECT_EQ(batch.out.episode_return[i], 0);
      EXPECT_TRUE(batch.out.terminated[i] || batch.out.final_length[i] == batch.params().time_limit);
      bool same = true;
      for (std::size_t k = 0; k < obs_dim; ++k) same &= batch.out.final_obs[k * n + i] == batch.out.obs[k * n + i];
      EXPECT_FALSE(same) << "obs must be the new episode's first observation";
      returns[i] = 0;
      done_at[i] = t;
    }
  }
  for (std::size_t i = 0; i < n; ++i) EXPECT_GT(done_at[i], 0u);
}

TEST(Pendulum, NeverTerminatesTruncatesAtTimeLimit) {
  PendulumBatch<double> batch(3, 0);
  std::vector<double> u(3, 0.5);
  for (int t = 1; t <= 200; ++t) {
    batch.step(u.data());
    for (std::size_t i = 0; i < 3; ++i) {
      EXPECT_EQ(batch.out.terminated[i], 0);
      EXPECT_EQ(batch.out.truncated[i], t == 200);
    }
  }
}

TEST(Pendulum, OutOfRangeTorqueIsClipped) {
  PendulumBatch<double> a(1, 0), b(1, 0);
  const double big = 5, max = 2;
  a.step(&big);
  b.step(&max);
  EXPECT_EQ(a.th[0], b.th[0]);
  EXPECT_EQ(a.thdot[0], b.thdot[0]);
  EXPECT_EQ(a.out.reward[0], b.out.reward[0]);  // the cost uses the clipped torque
}

TEST(Pendulum, RestrictedAndDisjointSpacesProjectActions) {
  PendulumParams p;
  PendulumBatch<double> restricted(1, 3, p, ActionSpace::continuous({{0, 2}}));
  PendulumBatch<double> source(1, 3, p);
  const double negative = -1.5, zero = 0;
  restricted.step(&negative);
  source.step(&zero);
  EXPECT_EQ(restricted.th[0], source.th[0]);

  PendulumBatch<float> disjoint(2, 3, p, ActionSpace::continuous({{-2, -1}, {1, 2}}));
  PendulumBatch<float> reference(2, 3, p);
  const float asked[] = {0.3f, -0.2f}, projected[] = {1.0f, -1.0f};
  disjoint.step(asked);
  reference.step(projected);
  EXPECT_EQ(disjoint.th[0], reference.th[0]);
  EXPECT_EQ(disjoint.th[1], reference.th[1]);
}

TEST(Pendulum, NonFiniteActionsAreRefusedAndLeaveTheBatchUnchanged) {
  for (double bad : {std::nan(""), std::numeric_limits<double>::infinity()}) {
    PendulumBatch<double> batch(5, 0);
    const auto th_before = batch.th;
    std::vector<double> u(5, 0.0);
    u[3] = bad;
    EXPECT_ERROR_CONTAINS(batch.step(u.data()), "action of env 3 is");
    EXPECT_EQ(batch.th, th_before);
    EXPECT_EQ(batch.out.episode_step[0], 0);
  }
  PendulumBatch<float> batch(17, 0);
  std::vector<float> u(17, 0.0f);
  u[16] = -std::numeric_limits<float>::infinity();
  EXPECT_ERROR_CONTAINS(batch.step(u.data()), "action of env 16 is -inf");
}

TEST(Pendulum, RejectsBadParametersAndSpaces) {
  PendulumParams p;
  p.dt = -0.05;
  EXPECT_ERROR_CONTAINS(PendulumBatch<double>(1, 0, p), "dt must be finite and positive, got -0.05");
  p = {};
  p.time_limit = 0;
  EXPECT_ERROR_CONTAINS(PendulumBatch<float>(1, 0, p), "time_limit must be positive, got 0");
  EXPECT_ERROR_CONTAINS(PendulumBatch<float>(1, 0, {}, AcrobotSpec::action_space()), "needs a continuous action space");
}

TEST(Acrobot, RestrictedSpaceHasTwoActionsMappedToTheirTorques) {
  AcrobotParams p;
  AcrobotBatch<double> restricted(1, 9, p, ActionSpace::discrete({-1, 1}));
  AcrobotBatch<double> source(1, 9, p);
  EXPECT_EQ(restricted.action_space().num_actions(), 2u);
  const std::int32_t plus_restricted = 1, plus_source = 2;
  restricted.step(&plus_restricted);
  source.step(&plus_source);
  EXPECT_EQ(restricted.theta1[0], source.theta1[0]);
  EXPECT_EQ(restricted.dtheta2[0], source.dtheta2[0]);
  const std::int32_t bad = 2;
  EXPECT_ERROR_CONTAINS(restricted.step(&bad), "action 2 of env 0 is not in the action space Discrete{-1, 1}");
}

TEST(Acrobot, BadIndicesAreRefusedAndLeaveTheBatchUnchanged) {
  AcrobotBatch<float> batch(70, 0);
  const auto before = batch.theta1;
  std::vector<std::int32_t> a(70, 1);
  a[69] = -1;
  EXPECT_ERROR_CONTAINS(batch.step(a.data()), "action -1 of env 69");
  a[69] = 3;
  EXPECT_ERROR_CONTAINS(batch.step(a.data()), "action 3 of env 69 is not in the action space Discrete{-1, 0, 1} (valid indices 0..2)");
  EXPECT_EQ(batch.theta1, before);
}

TEST(Acrobot, TerminatesAtTheGoalWithRewardZero) {
  // Start just below the goal line with both links swinging up: the first
  // step crosses -cos t1 - cos(t1 + t2) > 1.
  AcrobotBatch<double> batch(1, 0);
  batch.set_state(0, std::numbers::pi * 0.7, 0.0, 3.0, 0.0);
  const std::int32_t push = 2;
  batch.step(&push);
  EXPECT_EQ(batch.out.terminated[0], 1);
  EXPECT_EQ(batch.out.truncated[0], 0);
  EXPECT_EQ(batch.out.reward[0], 0.0);
  EXPECT_EQ(batch.out.final_length[0], 1);
  const double t1 = batch.out.final_state[0], t2 = batch.out.final_state[1];
  EXPECT_GT(-std::cos(t1) - std::cos(t1 + t2), 1.0);
}

TEST(Acrobot, RejectsContinuousSpace) {
  EXPECT_ERROR_CONTAINS(AcrobotBatch<double>(1, 0, {}, ActionSpace::continuous({{-1, 1}})), "needs a discrete action space");
}

// EnvBatch steps each family's batch as the family's own batch does: the
// same observations bit for bit, with a discrete Pendulum task's index k
// commanding torque table[k].
TEST(AnyTaskBatch, StepsLikeTheFamilysOwnBatch) {
  EnvBatch acrobot(task_by_name("acrobot-restricted"), 5, 3);
  AcrobotBatch<float> plain_acrobot(5, 3, {}, task_by_name("acrobot-restricted").action_space);
  const std::vector<std::int32_t> indices{0, 1, 1, 0, 1};
  EnvBatch table(make_task("table", EnvFamily::Pendulum, ActionSpace::discrete({-2, 0.5, 2})), 5, 4);
  PendulumBatch<float> plain_pendulum(5, 4);
  const std::vector<std::int32_t> table_indices{0, 1, 2, 2, 1};
  const std::vector<float> table_torques{-2, 0.5f, 2, 2, 0.5f};
  EnvBatch box(task_by_name("pendulum-restricted"), 5, 6);
  PendulumBatch<float> plain_box(5, 6, {}, task_by_name("pendulum-restricted").action_space);
  const std::vector<float> torques{-1, 0.25f, 1.5f, 2, 0};
  EXPECT_EQ(acrobot.obs_dim(), 6u);
  EXPECT_EQ(table.obs_dim(), 3u);
  EXPECT_EQ(table.size(), 5u);
  for (int t = 0; t < 250; ++t) {  // past Pendulum's time limit: auto-resets too
    acrobot.step(indices.data());
    plain_acrobot.step(indices.data());
    table.step(table_indices.data());
    plain_pendulum.step(table_torques.data());
    box.step(torques.data());
    plain_box.step(torques.data());
    ASSERT_EQ(acrobot.out().obs, plain_acrobot.out.obs) << t;
    ASSERT_EQ(table.out().obs, plain_pendulum.out.obs) << t;
    ASSERT_EQ(table.out().reward, plain_pendulum.out.reward) << t;
    ASSERT_EQ(table.out().truncated, plain_pendulum.out.truncated) << t;
    ASSERT_EQ(box.out().obs, plain_box.out.obs) << t;
  }
}

TEST(AnyTaskBatch, RefusesActionsOfTheWrongKindOrOutOfRange) {
  EnvBatch table(make_task("table", EnvFamily::Pendulum, ActionSpace::discrete({-2, 2})), 3, 1);
  const auto before = table.out().obs;
  const std::vector<std::int32_t> bad{0, 1, 2};
  EXPECT_ERROR_CONTAINS(table.step(bad.data()), "pendulum: action 2 of env 2 is not in the action space Discrete{-2, 2}");
  EXPECT_EQ(table.out().obs, before);  // unchanged
  const std::vector<float> torques(3, 0.0f);
  EXPECT_THROW(table.step(torques.data()), std::logic_error);
  EnvBatch box(task_by_name("pendulum"), 3, 1);
  const std::vector<std::int32_t> indices(3, 0);
  EXPECT_THROW(box.step(indices.data()), std::logic_error);
  EXPECT_ERROR_CONTAINS(EnvBatch(make_task("a", EnvFamily::Acrobot, ActionSpace::discrete({1})), 0, 1),
                        "batch size must be positive");
}

TEST(Task, BuiltinTasksHaveTheirTrueShapes) {
  EXPECT_EQ(task_by_name("acrobot").action_space.num_actions(), 3u);
  EXPECT_EQ(task_by_name("acrobot-restricted").action_space.num_actions(), 2u);
  EXPECT_EQ(task_by_name("acrobot-expanded").action_space.num_actions(), 5u);
  EXPECT_EQ(task_by_name("pendulum-restricted").action_space.describe(), "Box[0, 2]");
  EXPECT_EQ(task_by_name("pendulum-disjoint").action_space.intervals().size(), 2u);
  EXPECT_EQ(task_by_name("pendulum").obs_dim(), 3u);
  EXPECT_EQ(task_by_name("acrobot").obs_dim(), 6u);
}

TEST(Task, UnknownNamesAreRefusedWithTheKnownOnes) {
  EXPECT_ERROR_CONTAINS(task_by_name("cartpole"), "unknown task 'cartpole'; known tasks: acrobot, acrobot-restricted");
  EXPECT_ERROR_CONTAINS(env_family_by_name("Pendulum-v0"), "unknown environment 'Pendulum-v0'");
  EXPECT_EQ(env_family_by_name("pendulum"), EnvFamily::Pendulum);
}

}  // namespace
}  // namespace qshape
