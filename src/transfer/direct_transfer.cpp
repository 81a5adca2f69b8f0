#include "qshape/transfer/direct_transfer.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "qshape/core/rng.hpp"

namespace qshape {

namespace {

std::string sizes_text(const std::vector<Eigen::Index>& sizes) {
  std::string s = "[";
  for (std::size_t k = 0; k < sizes.size(); ++k) s += (k ? ", " : "") + std::to_string(sizes[k]);
  return s + "]";
}

std::string hidden_text(const Mlp<float>& net) {
  const auto& sizes = net.sizes();
  return sizes_text(std::vector<Eigen::Index>(sizes.begin() + 1, sizes.end() - 1));
}

std::string arch_text(const std::vector<std::int64_t>& arch) {
  return sizes_text(std::vector<Eigen::Index>(arch.begin(), arch.end()));
}

std::string number_text(double x) {
  std::ostringstream s;
  s << x;
  return s.str();
}

std::string spaces_text(const ActionSpace& source, const ActionSpace& target) {
  return "source " + source.describe() + ", target " + target.describe();
}

std::string task_text(const Task& task) {
  return "target task '" + task.name + "' (" + task.family_name() + ", " + std::to_string(task.obs_dim()) +
         " observations, " + task.action_space.describe() + ")";
}

}  // namespace

bool torques_match(double a, double b) { return std::abs(a - b) <= 1e-9 * std::max(1.0, std::abs(a)); }

std::vector<long long> direct_row_map(const ActionSpace& source, const ActionSpace& target) {
  if (!source.is_discrete() || !target.is_discrete())
    throw std::invalid_argument("direct: output rows are matched by torque, which needs two discrete spaces; got " +
                                spaces_text(source, target));
  std::vector<long long> rows;
  bool shared = false;
  for (const double t : target.torques()) {
    long long row = -1;
    for (std::size_t j = 0; j < source.torques().size(); ++j) {
      if (!torques_match(t, source.torques()[j])) continue;
      if (row >= 0)
        throw std::invalid_argument("direct: target torque " + number_text(t) + " matches two source torques (" +
                                    spaces_text(source, target) + ")");
      row = static_cast<long long>(j);
    }
    shared |= row >= 0;
    rows.push_back(row);
  }
  if (!shared)
    throw std::invalid_argument("direct: the target shares no torque with the source (" + spaces_text(source, target) +
                                "), so no output row can be kept; use scratch or shaping");
  return rows;
}

namespace {

// source_q with its output rows rearranged per direct_row_map; fresh_row(w, b, k) fills target row k that has no source row.
template <class FreshRow>
Mlp<float> map_output_rows(const Mlp<float>& source_q, const ActionSpace& source, const ActionSpace& target,
                           FreshRow fresh_row) {
  const auto rows = direct_row_map(source, target);
  if (source_q.output_size() != static_cast<Eigen::Index>(source.num_actions()))
    throw std::invalid_argument("direct: the source Q-network " + sizes_text(source_q.sizes()) + " has " +
                                std::to_string(source_q.output_size()) + " outputs, its action space " +
                                source.describe() + " has " + std::to_string(source.num_actions()) + " actions");
  if (source_q.num_layers() < 2)
    throw std::invalid_argument("direct: the source Q-network " + sizes_text(source_q.sizes()) +
                                " has no hidden layer to transfer");
  std::vector<Eigen::Index> sizes = source_q.sizes();
  sizes.back() = static_cast<Eigen::Index>(target.num_actions());
  Mlp<float> q(sizes);
  const int out = q.num_layers() - 1;
  for (int l = 0; l < out; ++l) {
    q.weight(l) = source_q.weight(l);
    q.bias(l) = source_q.bias(l);
  }
  auto w = q.weight(out);
  auto b = q.bias(out);
  for (std::size_t k = 0; k < rows.size(); ++k) {
    const auto r = static_cast<Eigen::Index>(k);
    if (rows[k] >= 0) {
      w.row(r) = source_q.weight(out).row(rows[k]);
      b(r) = source_q.bias(out)(rows[k]);
    } else {
      fresh_row(w.row(r), b(r), k);
    }
  }
  return q;
}

}  // namespace

Mlp<float> direct_q_network(const Mlp<float>& source_q, const ActionSpace& source, const ActionSpace& target,
                            std::uint64_t seed) {
  const Eigen::Index fan_in = source_q.sizes()[source_q.sizes().size() - 2];
  const double bound = 1.0 / std::sqrt(static_cast<double>(fan_in));
  return map_output_rows(source_q, source, target, [&](auto w_row, float& b, std::size_t k) {
    RandomStream rng(stream_key(seed, k, kDirectInitDomain));
    for (Eigen::Index c = 0; c < fan_in; ++c) w_row(c) = static_cast<float>(rng.next_uniform(-bound, bound));
    b = static_cast<float>(rng.next_uniform(-bound, bound));
  });
}

AdamState<float> direct_q_optimizer(const Mlp<float>& source_q, const AdamState<float>& state,
                                    const ActionSpace& source, const ActionSpace& target) {
  if (state.first_moment.size() != source_q.parameters().size() ||
      state.second_moment.size() != source_q.parameters().size())
    throw std::invalid_argument("direct: the source optimiser state has " + std::to_string(state.first_moment.size()) +
                                " entries, the source Q-network " + std::to_string(source_q.parameters().size()));
  const auto zero_row = [](auto w_row, float& b, std::size_t) {
    w_row.setZero();
    b = 0;
  };
  AdamState<float> mapped;
  mapped.first_moment = map_output_rows(Mlp<float>(source_q.sizes(), state.first_moment), source, target, zero_row)
                            .parameters();
  mapped.second_moment = map_output_rows(Mlp<float>(source_q.sizes(), state.second_moment), source, target, zero_row)
                             .parameters();
  mapped.step_count = state.step_count;
  return mapped;
}

Mlp<float> direct_q_network(const Mlp<float>& source_q, const Task& source, const Task& target, std::uint64_t seed) {
  if (source.family != target.family)
    throw std::invalid_argument("direct: source task '" + source.name + "' is " + source.family_name() + ", " +
                                task_text(target) + " is another environment");
  if (source_q.input_size() != static_cast<Eigen::Index>(target.obs_dim()))
    throw std::invalid_argument("direct: the source Q-network " + sizes_text(source_q.sizes()) + " of task '" +
                                source.name + "' reads " + std::to_string(source_q.input_size()) +
                                " observations, the " + task_text(target) + " has " +
                                std::to_string(target.obs_dim()));
  return direct_q_network(source_q, source.action_space, target.action_space, seed);
}

void check_direct_actor_critic(const Mlp<float>& source_actor, const std::vector<Mlp<float>>& source_critics,
                               const Task& target) {
  if (target.action_space.is_discrete())
    throw std::invalid_argument("direct: a source actor and critics need a continuous target; the " +
                                task_text(target) + " is discrete");
  const auto obs = static_cast<Eigen::Index>(target.obs_dim());
  if (source_actor.input_size() != obs || source_actor.output_size() != 1)
    throw std::invalid_argument("direct: the source actor " + sizes_text(source_actor.sizes()) + " maps " +
                                std::to_string(source_actor.input_size()) + " observations to " +
                                std::to_string(source_actor.output_size()) + " actions, the " + task_text(target) +
                                " needs " + std::to_string(obs) + " -> 1");
  if (source_critics.empty()) throw std::invalid_argument("direct: no source critic for the " + task_text(target));
  for (std::size_t i = 0; i < source_critics.size(); ++i) {
    const Mlp<float>& critic = source_critics[i];
    if (critic.input_size() != obs + 1 || critic.output_size() != 1)
      throw std::invalid_argument("direct: the source critic_" + std::to_string(i) + " " + sizes_text(critic.sizes()) +
                                  " does not read [observation; torque] of the " + task_text(target) + " (needs " +
                                  std::to_string(obs + 1) + " -> 1)");
    if (critic.sizes() != source_critics.front().sizes())
      throw std::invalid_argument("direct: the source critics differ in shape: critic_0 " +
                                  sizes_text(source_critics.front().sizes()) + ", critic_" + std::to_string(i) + " " +
                                  sizes_text(critic.sizes()));
  }
}

DirectActorCritic direct_actor_critic(const Mlp<float>& source_actor, const std::vector<Mlp<float>>& source_critics,
                                      const ActionSpace& source_space, const Task& target,
                                      const std::vector<std::int64_t>& target_net_arch_actor,
                                      const std::vector<std::int64_t>& target_net_arch_critic,
                                      std::size_t target_num_critics) {
  if (source_space.is_discrete())
    throw std::invalid_argument("direct: the source action space " + source_space.describe() +
                                " is discrete (a DQN source), the " + task_text(target) + " needs an actor-critic source");
  check_direct_actor_critic(source_actor, source_critics, target);
  check_direct_net_arch(source_actor, target_net_arch_actor, "actor", "net_arch_actor");
  check_direct_net_arch(source_critics.front(), target_net_arch_critic, "critic_0", "net_arch_critic");
  if (target_num_critics == 0 || target_num_critics > source_critics.size())
    throw std::invalid_argument("direct: the source has " + std::to_string(source_critics.size()) +
                                " critic(s), the target learner needs " + std::to_string(target_num_critics) +
                                "; a td3 target needs a td3 source (twin critics cannot be copied from one)");
  // TD3 -> DDPG keeps critic_0, the critic the TD3 actor was trained against.
  return {source_actor, std::vector<Mlp<float>>(source_critics.begin(),
                                                source_critics.begin() + static_cast<long>(target_num_critics))};
}

void check_direct_net_arch(const Mlp<float>& source_net, const std::vector<std::int64_t>& target_net_arch,
                           const std::string& role, const std::string& setting) {
  const auto& sizes = source_net.sizes();
  const bool same = sizes.size() == target_net_arch.size() + 2 &&
                    std::equal(target_net_arch.begin(), target_net_arch.end(), sizes.begin() + 1);
  if (!same)
    throw std::invalid_argument("direct: the source " + role + " has hidden layers " + hidden_text(source_net) +
                                ", the target's " + setting + " is " + arch_text(target_net_arch) +
                                "; direct starts from the source weights, so set " + setting + " = " +
                                hidden_text(source_net));
}

}  // namespace qshape
