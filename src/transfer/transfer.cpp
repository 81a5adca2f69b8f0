#include "qshape/transfer/transfer.hpp"

#include <stdexcept>

#include "qshape/core/algo.hpp"
#include "qshape/transfer/direct_transfer.hpp"

namespace qshape {

Transfer make_transfer(const std::string& method, const TargetLearner& learner, const Task& target,
                       const SourceModel* source, const ZSet* z, std::uint64_t seed) {
  Transfer transfer;
  transfer.spec = parse_method(method);
  const MethodSpec& spec = transfer.spec;
  transfer.shaping_scale = learner.shaping_scale;
  if (spec.method == Method::Scratch) return transfer;
  if (!source) throw std::invalid_argument("method '" + method + "' needs a source model (--source)");
  transfer.source_model = source->path;
  transfer.source_hash = source->model_hash;
  const bool discrete = algo_traits(learner.algo).discrete;
  if (discrete != algo_traits(source->info.algo).discrete)
    throw std::invalid_argument("the target learns with " + algo_name(learner.algo) + ", the source model " +
                                source->path + " was trained with " + algo_name(source->info.algo));
  if (target.family != source->task.family)
    throw std::invalid_argument("target task '" + target.name + "' is " + target.family_name() +
                                ", the source model " + source->path + " was trained on '" + source->task.name +
                                "' (" + source->task.family_name() + ")");

  if (spec.uses_shaping()) {
    if (!z && spec.potential != PotentialKind::SourceValue)
      throw std::invalid_argument("method '" + method + "' needs a Z file (--z) sampled from the source");
    transfer.potential.emplace(*source, z, target, spec.potential, seed);
  }
  if (spec.uses_source_weights()) {
    const bool carry = spec.optimizer == DirectOptimizer::Carry;
    if (carry && source->optimizers.empty())
      throw std::invalid_argument("method '" + method + "': the source model " + source->path +
                                  " holds no optimiser state (/optimizer; run files written before qshape stored "
                                  "it): retrain the source, or use a fresh optimiser (drop ':carry')");
    if (discrete) {
      check_direct_net_arch(source->embedding_net, learner.net_arch, "q_network");
      transfer.initial_q = direct_q_network(source->embedding_net, source->task, target, seed);
      if (carry)
        transfer.initial_optimizers.push_back(direct_q_optimizer(source->embedding_net, source->optimizers[0],
                                                                 source->task.action_space, target.action_space));
    } else {
      DirectActorCritic nets = direct_actor_critic(*source->actor, source->critics, source->task.action_space, target,
                                                   learner.net_arch, learner.net_arch_critic, learner.num_critics);
      transfer.initial_actor = std::move(nets.actor);
      transfer.initial_critics = std::move(nets.critics);
      // The actor's state, then the kept critics' (a TD3 source for a DDPG target keeps critic_0's).
      if (carry)
        transfer.initial_optimizers.assign(source->optimizers.begin(),
                                           source->optimizers.begin() + 1 +
                                               static_cast<std::ptrdiff_t>(transfer.initial_critics.size()));
    }
  }
  return transfer;
}

template <class Scalar>
void add_shaping_term(Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>> target,
                      const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& terminated,
                      const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& phi,
                      const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& phi_next,
                      double gamma, double scale, TerminalPotential terminal) {
  const Eigen::Index b = target.cols();
  for (const auto* m : {&terminated, &phi, &phi_next})
    if (m->rows() != 1 || m->cols() != b)
      throw std::invalid_argument("add_shaping_term: every row must be 1 x " + std::to_string(b) + ", got " +
                                  std::to_string(m->rows()) + " x " + std::to_string(m->cols()));
  if (target.rows() != 1) throw std::invalid_argument("add_shaping_term: the TD target must be one row");
  const auto g = static_cast<Scalar>(gamma);
  const auto s = static_cast<Scalar>(scale);
  if (terminal == TerminalPotential::Keep)
    target.array() += s * (g * phi_next.array() - phi.array());
  else
    target.array() += s * (g * (Scalar(1) - terminated.array()) * phi_next.array() - phi.array());
}

template void add_shaping_term<float>(Eigen::Ref<Eigen::MatrixXf>, const Eigen::Ref<const Eigen::MatrixXf>&,
                                      const Eigen::Ref<const Eigen::MatrixXf>&,
                                      const Eigen::Ref<const Eigen::MatrixXf>&, double, double, TerminalPotential);
template void add_shaping_term<double>(Eigen::Ref<Eigen::MatrixXd>, const Eigen::Ref<const Eigen::MatrixXd>&,
                                       const Eigen::Ref<const Eigen::MatrixXd>&,
                                       const Eigen::Ref<const Eigen::MatrixXd>&, double, double, TerminalPotential);

}  // namespace qshape
