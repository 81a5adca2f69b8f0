#include "qshape/transfer/source_model.hpp"

#include "qshape/core/algo.hpp"

#include <algorithm>
#include <bit>
#include <cstdio>
#include <stdexcept>

#include "qshape/core/rng.hpp"

namespace qshape {

namespace {

constexpr std::uint64_t kFnvOffset = 0xcbf29ce484222325ULL;
constexpr std::uint64_t kFnvPrime = 0x100000001b3ULL;

// FNV-1a over bytes, in memory order (little-endian on every machine qshape builds on).
void fnv1a(std::uint64_t& h, const void* data, std::size_t bytes) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < bytes; ++i) {
    h ^= p[i];
    h *= kFnvPrime;
  }
}

std::string hash_text(std::uint64_t h) {
  char text[32];
  std::snprintf(text, sizeof text, "fnv1a64:%016llx", static_cast<unsigned long long>(h));
  return text;
}

std::string shape_text(const Eigen::Ref<const Eigen::MatrixXf>& m) {
  return std::to_string(m.rows()) + " x " + std::to_string(m.cols());
}

}  // namespace

std::string network_hash(const Mlp<float>& net) {
  static_assert(std::endian::native == std::endian::little, "network_hash assumes a little-endian machine");
  std::uint64_t h = kFnvOffset;
  for (const auto size : net.sizes()) {
    const auto s = static_cast<std::int64_t>(size);
    fnv1a(h, &s, sizeof s);
  }
  const auto params = net.parameters();
  fnv1a(h, params.data(), static_cast<std::size_t>(params.size()) * sizeof(float));
  return hash_text(h);
}

std::string text_hash(std::string_view text) {
  std::uint64_t h = kFnvOffset;
  fnv1a(h, text.data(), text.size());
  return hash_text(h);
}

SourceModel SourceModel::from_networks(std::string path, RunInfo info, Task task,
                                       const std::vector<const Mlp<float>*>& nets,
                                       std::vector<AdamState<float>> optimizers) {
  const AlgoTraits& traits = algo_traits(info.algo);
  const bool dqn = traits.discrete;
  if (nets.size() < (dqn ? 1u : 2u) || (dqn && nets.size() != 1))
    throw std::invalid_argument(path + ": a " + algo_name(info.algo) + " source needs " +
                                (dqn ? "its q_network" : "its actor and critics"));
  SourceModel source{.path = std::move(path),
                     .info = std::move(info),
                     .task = std::move(task),
                     .network_name = traits.embedding_network,
                     .embedding_net = *nets[dqn ? 0 : 1],
                     .actor = std::nullopt,
                     .critics = {},
                     .model_hash = {},
                     .unit_map = std::nullopt,
                     .optimizers = {}};
  if (!optimizers.empty()) {
    if (optimizers.size() != nets.size())
      throw std::invalid_argument(source.path + ": " + std::to_string(optimizers.size()) + " optimiser states for " +
                                  std::to_string(nets.size()) + " networks");
    for (std::size_t i = 0; i < nets.size(); ++i)
      if (optimizers[i].first_moment.size() != nets[i]->parameters().size() ||
          optimizers[i].second_moment.size() != nets[i]->parameters().size())
        throw std::runtime_error(source.path + ": the optimiser state of network " + std::to_string(i) +
                                 " does not match its parameter count");
    source.optimizers = std::move(optimizers);
  }
  if (!dqn) {
    if (source.task.action_space.is_discrete())
      throw std::runtime_error(source.path + ": a " + algo_name(source.info.algo) + " source on the discrete task '" +
                               source.task.name + "'");
    source.unit_map.emplace(source.task);
    source.actor = *nets[0];
    for (std::size_t i = 1; i < nets.size(); ++i) source.critics.push_back(*nets[i]);
  }
  if (source.embedding_net.num_layers() < 2)
    throw std::runtime_error(source.path + ": /model/" + source.network_name + " has no hidden layer to embed with");
  const auto expected_obs = static_cast<Eigen::Index>(source.task.obs_dim());
  if (source.obs_dim() != expected_obs)
    throw std::runtime_error(source.path + ": /model/" + source.network_name + " reads " +
                             std::to_string(source.obs_dim()) + " observations, task '" + source.task.name +
                             "' has " + std::to_string(expected_obs));
  source.model_hash = network_hash(source.embedding_net);
  return source;
}

Eigen::Index SourceModel::obs_dim() const {
  return embedding_net.input_size() - (takes_action() ? 1 : 0);
}

void SourceModel::embed_with(const Mlp<float>& net, const Eigen::Ref<const Eigen::MatrixXf>& obs,
                             const Eigen::Ref<const Eigen::MatrixXf>& actions, Eigen::MatrixXf& z,
                             Eigen::MatrixXf& out, MlpScratch<float>& scratch) const {
  const Eigen::Index b = obs.cols();
  if (obs.rows() != obs_dim())
    throw std::invalid_argument("source " + network_name + " embeds " + std::to_string(obs_dim()) +
                                "-dimensional observations, got " + shape_text(obs));
  z.resize(embedding_dim(), b);
  out.resize(net.output_size(), b);
  if (!takes_action()) {
    net.infer(obs, out, z, scratch);
    return;
  }
  if (actions.rows() != 1 || actions.cols() != b)
    throw std::invalid_argument("source critic embeds (s, a) pairs: actions must be 1 x " + std::to_string(b) +
                                ", got " + shape_text(actions));
  Eigen::MatrixXf input(obs.rows() + 1, b);
  input.topRows(obs.rows()) = obs;
  input.bottomRows(1) = actions;
  net.infer(input, out, z, scratch);
}

namespace {

// Z's q-values permuted by a Fisher-Yates shuffle drawn from `seed`.
Eigen::VectorXf shuffled_values(const Eigen::VectorXf& values, std::uint64_t seed) {
  Eigen::VectorXf shuffled = values;
  RandomStream rng(stream_key(seed, 0, kShuffledPotentialDomain));
  for (Eigen::Index i = shuffled.size() - 1; i > 0; --i)
    std::swap(shuffled(i), shuffled(static_cast<Eigen::Index>(rng.next_below(static_cast<std::uint64_t>(i) + 1))));
  return shuffled;
}

}  // namespace

ShapingPotential::ShapingPotential(SourceModel source, const ZSet* z, const Task& target, PotentialKind kind,
                                   std::uint64_t seed)
    : source_(std::move(source)), kind_(kind) {
  if (static_cast<Eigen::Index>(target.obs_dim()) != source_.obs_dim() || target.family != source_.task.family)
    throw std::invalid_argument("target task '" + target.name + "' (" + target.family_name() + ", " +
                                std::to_string(target.obs_dim()) + " observations) does not fit the source model " +
                                source_.path + " (task '" + source_.task.name + "', " +
                                std::to_string(source_.obs_dim()) + " observations)");
  if (target.action_space.is_discrete() != source_.task.action_space.is_discrete())
    throw std::invalid_argument("target task '" + target.name + "' has action space " +
                                target.action_space.describe() + ", the source model " + source_.path +
                                " was trained on " + source_.task.action_space.describe());
  if (kind == PotentialKind::SourceValue) {
    if (!takes_action()) {
      const auto& source_torques = source_.task.action_space.torques();
      for (double torque : target.action_space.torques()) {
        const auto it = std::find(source_torques.begin(), source_torques.end(), torque);
        if (it != source_torques.end()) value_rows_.push_back(static_cast<Eigen::Index>(it - source_torques.begin()));
      }
      if (value_rows_.empty())
        throw std::invalid_argument("potential source-value: target task '" + target.name + "' " +
                                    target.action_space.describe() + " shares no torque with the source model " +
                                    source_.path + " " + source_.task.action_space.describe());
    }
    return;
  }
  if (!z) throw std::invalid_argument("potential " + potential_name(kind) + " needs a Z sampled from the source");
  if (z->model_hash != source_.model_hash)
    throw std::invalid_argument("Z was produced by model " + z->model_hash + " (" + z->network_name +
                                "), but the source model " + source_.path + " is " + source_.model_hash + " (" +
                                source_.network_name + ")");
  if (z->embeddings.rows() != source_.embedding_dim())
    throw std::invalid_argument("Z holds " + std::to_string(z->embeddings.rows()) +
                                "-dimensional embeddings, the source model " + source_.path + " embeds into " +
                                std::to_string(source_.embedding_dim()) + " dimensions");
  switch (kind) {
    case PotentialKind::Z:
      potential_.emplace(z->embeddings, z->values);
      break;
    case PotentialKind::Constant:
      if (z->values.size() == 0) throw std::invalid_argument("potential constant: Z is empty");
      if (!z->values.allFinite()) throw std::invalid_argument("potential constant: Z holds a non-finite q-value");
      constant_ = static_cast<float>(z->values.cast<double>().mean());
      break;
    case PotentialKind::Shuffled:
      potential_.emplace(z->embeddings, shuffled_values(z->values, seed));
      break;
    case PotentialKind::RandomEmbedding: {
      if (z->states.cols() != z->values.size() || z->states.rows() != source_.obs_dim() ||
          (takes_action() && z->actions.cols() != z->values.size()))
        throw std::invalid_argument("potential random-embedding needs Z's states and actions (a Z file with its "
                                    "episodes)");
      RandomStream init(stream_key(seed, 0, kRandomEmbeddingDomain));
      random_net_.emplace(source_.embedding_net.sizes(), init);
      Eigen::MatrixXf embeddings;
      source_.embed_with(*random_net_, z->states, z->actions, embeddings, out_, scratch_);
      potential_.emplace(embeddings, z->values);
      break;
    }
    case PotentialKind::SourceValue:
      break;
  }
}

const PotentialModel& ShapingPotential::model() const {
  if (!potential_) throw std::logic_error("potential " + potential_name(kind_) + " has no Z model");
  return *potential_;
}

void ShapingPotential::evaluate(const Eigen::Ref<const Eigen::MatrixXf>& obs,
                                const Eigen::Ref<const Eigen::MatrixXf>& torques, Eigen::Ref<Eigen::VectorXf> phi) {
  const Eigen::Index b = obs.cols();
  if (phi.size() != b)
    throw std::invalid_argument("ShapingPotential::evaluate: phi has " + std::to_string(phi.size()) +
                                " entries for " + std::to_string(b) + " queries");
  if (kind_ == PotentialKind::Constant) {
    if (obs.rows() != source_.obs_dim())
      throw std::invalid_argument("potential: observations are " + shape_text(obs) + ", expected " +
                                  std::to_string(source_.obs_dim()) + " rows");
    phi.setConstant(constant_);
    return;
  }
  if (takes_action()) {
    if (torques.rows() != 1 || torques.cols() != b)
      throw std::invalid_argument("an actor-critic source's potential needs torques 1 x " + std::to_string(b) +
                                  ", got " + shape_text(torques));
    units_.resize(1, b);
    for (Eigen::Index j = 0; j < b; ++j) units_(0, j) = source_.unit_action(torques(0, j));
  } else {
    units_.resize(0, b);
  }
  source_.embed_with(query_net(), obs, units_, z_, out_, scratch_);
  if (kind_ != PotentialKind::SourceValue) {
    potential_->folded_form(phi, z_);
  } else if (takes_action()) {
    phi = out_.row(0).transpose();
  } else {
    for (Eigen::Index j = 0; j < b; ++j) {
      float best = out_(value_rows_[0], j);
      for (const Eigen::Index row : value_rows_) best = std::max(best, out_(row, j));
      phi(j) = best;
    }
  }
}

void ShapingPotential::evaluate_feature_major(const float* obs, const float* torques, std::size_t n, float* phi) {
  const auto cols = static_cast<Eigen::Index>(n);
  obs_ = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(obs, source_.obs_dim(),
                                                                                                  cols);
  if (takes_action()) {
    if (!torques) throw std::invalid_argument("an actor-critic source's potential needs the torques");
    torques_ = Eigen::Map<const Eigen::MatrixXf>(torques, 1, cols);
  } else {
    torques_.resize(0, cols);
  }
  phi_.resize(cols);
  evaluate(obs_, torques_, phi_);
  std::copy(phi_.data(), phi_.data() + cols, phi);
}

}  // namespace qshape
