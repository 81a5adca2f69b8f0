// The `direct` transfer method's weights (docs/design.md, "Methods and
// controls"): a target learner starts from the source's trained
// networks instead of a fresh initialisation.
//
// Discrete (DQN) targets: every hidden layer of the source Q-network is
// copied as it is; the output layer is rebuilt row by row for the target's
// torque table. Target action k takes the source row (of W and entry of b)
// whose torque matches target torque t_k, where torques a and b match if
//   |a - b| <= 1e-9 * max(1, |a|)
// (values written the same way, e.g. 0.5 in two tables, are equal anyway).
// So a subset target (acrobot -> acrobot-restricted) keeps exactly the rows
// of its kept torques, and a superset target (acrobot -> acrobot-expanded)
// copies the matching rows and gives each new torque a fresh row drawn as
// PyTorch's nn.Linear does, uniform in [-1/sqrt(fan_in), 1/sqrt(fan_in)),
// fan_in = the last hidden width; fresh row k comes from the counter-based
// stream stream_key(seed, k, kDirectInitDomain) of rng.hpp (its fan_in
// weights in column order, then its bias), so it depends on (seed, k) alone.
//
// Continuous (DDPG/TD3) targets: the actor and the critics are copied as they
// are. Both speak the scaled action y in [-1, 1] of the learner's Box; the
// target's UnitActionMap turns y into a torque ("the mapping does the rest":
// under clip the torque of y is unchanged and the environment clips it into
// the target's intervals; under rescale y = -1 means the target's lowest
// torque).
// Critic count: a TD3 source (two critics) for a DDPG target (one) gives its
// critic_0 (the critic the TD3 actor was trained against, and the embedding
// network); a DDPG source (one critic) for a TD3 target is refused: copying
// critic_0 twice would make the twins identical forever (same inputs, same
// targets, same gradients), which defeats clipped double-Q, and a fresh twin
// would let a random critic drive min(Q1, Q2).
//
// The optimiser state (Adam moments and step count) starts fresh, or with
// direct_optimizer = carry is the source's, mapped like the weights
// (direct_q_optimizer; fresh rows start at zero moments). Either way the
// exploration schedule starts over: DQN's epsilon decays from
// exploration_initial_eps again and learning_starts counts from zero; for
// DDPG/TD3 the uniform warm-up of learning_starts steps runs again, and the
// policy-delay count of gradient steps starts at zero.
#pragma once

#include "qshape/core/eigen.hpp"

#include <cstdint>
#include <string>
#include <vector>

#include "qshape/core/action_space.hpp"
#include "qshape/nn/adam.hpp"
#include "qshape/nn/mlp.hpp"
#include "qshape/core/rng.hpp"
#include "qshape/envs/task.hpp"

namespace qshape {


// True if torques a and b are the same action for `direct`:
// |a - b| <= 1e-9 * max(1, |a|).
bool torques_match(double a, double b);

// For each target action k, the index of the source action with a matching
// torque, or -1 if none (a fresh row). Throws std::invalid_argument naming
// both spaces if either is continuous, if they share no torque, or if a
// target torque matches two source torques.
std::vector<long long> direct_row_map(const ActionSpace& source, const ActionSpace& target);

// The direct method's initial Q-network for a discrete target: sizes
// {source input, source hidden..., target.num_actions()}, hidden layers
// bit-identical to source_q's, output rows per direct_row_map (fresh rows
// as described above). Throws std::invalid_argument naming both action
// spaces as direct_row_map does, and if source_q's output size is not the
// source's number of actions or it has no hidden layer.
Mlp<float> direct_q_network(const Mlp<float>& source_q, const ActionSpace& source, const ActionSpace& target,
                            std::uint64_t seed);
// The same between tasks; also refuses a different environment family or a
// source_q whose input size is not the target's observation size, naming both.
Mlp<float> direct_q_network(const Mlp<float>& source_q, const Task& source, const Task& target, std::uint64_t seed);

// The source's Adam state (of source_q) for the Q-network direct_q_network
// builds: moments of the hidden layers as they are, of the output rows per
// direct_row_map, zero for fresh rows; the step count as it is. Throws as
// direct_q_network does, and if the state does not fit source_q.
AdamState<float> direct_q_optimizer(const Mlp<float>& source_q, const AdamState<float>& state,
                                    const ActionSpace& source, const ActionSpace& target);

// Checks that a source actor and critics can start a continuous target as
// they are: target continuous; actor obs_dim -> ... -> 1; every critic
// (obs_dim + 1) -> ... -> 1; at least one critic, all of one shape. Throws
// std::invalid_argument naming the source networks' sizes and the target.
void check_direct_actor_critic(const Mlp<float>& source_actor, const std::vector<Mlp<float>>& source_critics,
                               const Task& target);

// The networks a direct DDPG/TD3 target starts from.
struct DirectActorCritic {
  Mlp<float> actor;
  std::vector<Mlp<float>> critics;  // target_num_critics of them
};
// Checks as check_direct_actor_critic and also: the source space is
// continuous; the hidden sizes equal the target's net_arch_actor and
// net_arch_critic; and the critic count (see above: 2 -> 1 keeps critic_0,
// 1 -> 2 is refused). Every message names both sides.
DirectActorCritic direct_actor_critic(const Mlp<float>& source_actor, const std::vector<Mlp<float>>& source_critics,
                                      const ActionSpace& source_space, const Task& target,
                                      const std::vector<std::int64_t>& target_net_arch_actor,
                                      const std::vector<std::int64_t>& target_net_arch_critic,
                                      std::size_t target_num_critics);

// Throws std::invalid_argument unless the hidden sizes of `source_net` equal
// `target_net_arch`, e.g. "direct: the source q_network has hidden layers
// [64, 64], the target's net_arch is [256, 256]; ..."; `role` names the
// network, `setting` the target's setting.
void check_direct_net_arch(const Mlp<float>& source_net, const std::vector<std::int64_t>& target_net_arch,
                           const std::string& role, const std::string& setting = "net_arch");

}  // namespace qshape
