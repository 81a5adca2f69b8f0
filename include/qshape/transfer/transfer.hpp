// What a target run takes from its source (method.hpp names the methods;
// docs/design.md, "Methods and controls", defines them):
//
//   scratch         fresh networks, raw rewards.
//   direct          start from the source weights (discrete: output rows
//                   matched by torque, see direct_transfer.hpp; continuous:
//                   actor and critics as they are, the target's action map
//                   does the rest). The optimiser state starts fresh and the
//                   exploration schedule (epsilon, learning_starts) starts over.
//   shaping         fresh networks, TD targets built from the shaped reward
//                   R' = R + scale * (gamma * Phi(s', a') - Phi(s, a)).
//   direct+shaping  both.
//
// Shaping, exactly: the gamma * Phi(s', a') term is zero on a terminal
// transition (terminal potential "zero"; "keep" keeps it, as the paper's
// authors' code did) and kept on a time-limit truncation; a' is the greedy
// action for DQN (whose Phi does not depend on the action) and the target
// actor's smoothed action for DDPG/TD3 (the action the TD target bootstraps
// on). Shaping enters the TD target only: recorded returns are raw. Phi(s, a)
// is computed once, when a transition enters the replay buffer (the source
// is frozen); for DQN so is Phi(s'); for DDPG/TD3 Phi(s', a') is one batched
// source-critic forward per update.
#pragma once

#include "qshape/core/eigen.hpp"

#include <optional>
#include <string>
#include <vector>

#include "qshape/core/algo.hpp"
#include "qshape/transfer/method.hpp"
#include "qshape/nn/mlp.hpp"
#include "qshape/transfer/source_model.hpp"
#include "qshape/envs/task.hpp"

namespace qshape {

// Everything a target run takes from its source; default-constructed = scratch.
struct Transfer {
  MethodSpec spec;                            // the method and its options
  std::optional<ShapingPotential> potential;  // shaping methods
  double shaping_scale = 1;                   // the factor on the shaping term
  std::optional<Mlp<float>> initial_q;        // direct (dqn): source Q-network on the target's actions
  std::optional<Mlp<float>> initial_actor;    // direct (td3/ddpg)
  std::vector<Mlp<float>> initial_critics;    // direct (td3/ddpg), one per target critic
  // direct:carry: the source's Adam state of each initial network (dqn: the
  // Q-network's; td3/ddpg: the actor's, then one per initial critic).
  std::vector<AdamState<float>> initial_optimizers;
  std::string source_model;                   // path of the source run file ("" for scratch)
  std::string source_hash;                    // network_hash of the source's embedding network
};

// What make_transfer needs to know of the target learner.
struct TargetLearner {
  Algo algo = Algo::Dqn;
  std::vector<std::int64_t> net_arch;         // dqn: the Q-network's hidden widths; td3/ddpg: the actor's
  std::vector<std::int64_t> net_arch_critic;  // td3/ddpg
  std::size_t num_critics = 0;                // td3: 2, ddpg: 1
  double shaping_scale = 1;
};

// Builds the Transfer of the method labelled `method` (method.hpp) for a
// target run of `learner` on `target`: nothing for scratch; the source
// weights for direct (direct_transfer.hpp: output rows matched by torque for
// DQN; actor and critics as they are for DDPG/TD3, hidden sizes must equal
// the target's net_arch); the potential of the method's kind for shaping
// (which checks that Z came from this source and fits the target; the
// source-value potential needs no Z). `seed` seeds the fresh output rows of
// a discrete superset target and the controls' permutation and network.
// A DQN target needs a DQN source, a DDPG/TD3 target a DDPG/TD3 source.
// Throws std::invalid_argument naming both sides on any source/target
// mismatch, and if a method lacks its inputs (shaping without Z, any
// transfer method without a source).
Transfer make_transfer(const std::string& method, const TargetLearner& learner, const Task& target,
                       const SourceModel* source, const ZSet* z, std::uint64_t seed);

// target_j += scale * (gamma * (1 - terminated_j) * phi_next_j - phi_j) (the
// terminal potential zeroed), or scale * (gamma * phi_next_j - phi_j) (kept):
// the shaping term F of R' = R + F, added to a TD target r + gamma * (1 - d) * V'.
// All rows are (1 x B). Throws std::invalid_argument on other shapes.
template <class Scalar>
void add_shaping_term(Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>> target,
                      const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& terminated,
                      const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& phi,
                      const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& phi_next,
                      double gamma, double scale, TerminalPotential terminal = TerminalPotential::Zero);

extern template void add_shaping_term<float>(Eigen::Ref<Eigen::MatrixXf>, const Eigen::Ref<const Eigen::MatrixXf>&,
                                             const Eigen::Ref<const Eigen::MatrixXf>&,
                                             const Eigen::Ref<const Eigen::MatrixXf>&, double, double,
                                             TerminalPotential);
extern template void add_shaping_term<double>(Eigen::Ref<Eigen::MatrixXd>, const Eigen::Ref<const Eigen::MatrixXd>&,
                                              const Eigen::Ref<const Eigen::MatrixXd>&,
                                              const Eigen::Ref<const Eigen::MatrixXd>&, double, double,
                                              TerminalPotential);

}  // namespace qshape
