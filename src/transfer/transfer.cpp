#include "qshape/transfer/transfer.hpp"

#include <stdexcept>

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
  if ((learner.algo == "dqn") != (source->info.algo == "dqn"))
    throw std::invalid_argument("the target learns with " + learner.algo + ", the source model " + source->path +
                                " was trained with " + source->info.algo);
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
    if (learner.algo == "dqn") {
      check_direct_net_arch(source->embedding_net, learner.net_arch, "q_network");
      transfer.initial_q = direct_q_network(source->embedding_net, source->task, target, seed);
    } else {
      DirectActorCritic nets = direct_actor_critic(*source->actor, source->critics, source->task.action_space, target,
                                                   learner.net_arch, learner.net_arch_critic, learner.num_critics);
      transfer.initial_actor = std::move(nets.actor);
      transfer.initial_critics = std::move(nets.critics);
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
