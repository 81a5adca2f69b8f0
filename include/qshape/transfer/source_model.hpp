// The transfer method's view of a trained source agent: the frozen network
// whose last hidden layer is the embedding, the set Z of source embeddings
// and values, and the potential Phi they define over target-task states and
// actions, or one of its controls (docs/design.md, "Methods and controls").
//
// Embedding networks: a DQN source embeds states, z(s) = the last hidden
// layer of /model/q_network after its ReLU; an actor-critic source embeds
// state-action pairs, z(s, a) = the last hidden layer of /model/critic_0 on
// the input [s; a], a the source's scaled action in [-1, 1] (SB3's units).
// A target's torque reaches the source critic through the source task's
// UnitActionMap::unit, whatever the target's own action map.
#pragma once

#include "qshape/core/eigen.hpp"

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "qshape/transfer/method.hpp"
#include "qshape/nn/adam.hpp"
#include "qshape/nn/mlp.hpp"
#include "qshape/nn/potential_model.hpp"
#include "qshape/core/run_info.hpp"
#include "qshape/envs/task.hpp"

namespace qshape {

// Content hash of a network, "fnv1a64:" + 16 hex digits: 64-bit FNV-1a over
// the layer sizes (each as a little-endian int64) followed by the parameter
// arena (float32 little-endian, PyTorch parameters() order: W_0 column-major
// as (out x in) ... ). Identifies which model produced a Z file; it is not
// cryptographic. docs/hdf5_layout.md shows how to recompute it with numpy.
std::string network_hash(const Mlp<float>& net);
// The same hash over the bytes of a text ("fnv1a64:" + 16 hex digits).
std::string text_hash(std::string_view text);

// A trained source agent read from a run file.
struct SourceModel {
  std::string path;            // the run file it came from
  RunInfo info;                // task, algo, seed, config of the source run
  Task task;                   // the source task
  std::string network_name;    // "q_network" (dqn) or "critic_0" (td3, ddpg)
  Mlp<float> embedding_net;    // the network whose last hidden layer is z
  std::optional<Mlp<float>> actor;  // the source policy of td3/ddpg sources
  std::vector<Mlp<float>> critics;  // every critic of td3/ddpg sources (critic_0 first), for `direct`
  std::string model_hash;      // network_hash(embedding_net)
  std::optional<UnitActionMap> unit_map;  // the source task's action map (actor-critic sources)
  // The Adam state each network trained with, in from_networks' order (q_network;
  // actor, critic_0, ...); empty if unknown (run files written before it was stored).
  std::vector<AdamState<float>> optimizers;

  // A source from networks (a run file's, qshape/io/run_file.hpp, or a run
  // that just trained): `nets` holds q_network for dqn, or actor then
  // critic_0, critic_1... for td3/ddpg, and `optimizers` their Adam states in
  // the same order (or none). Throws if they do not fit the algo and task;
  // `path` only names the source in messages.
  static SourceModel from_networks(std::string path, RunInfo info, Task task, const std::vector<const Mlp<float>*>& nets,
                                   std::vector<AdamState<float>> optimizers = {});

  // True for actor-critic sources, whose embedding reads an action.
  bool takes_action() const { return actor.has_value(); }
  // Observation size the network reads.
  Eigen::Index obs_dim() const;
  // d, the embedding width.
  Eigen::Index embedding_dim() const { return embedding_net.embedding_size(); }

  // The source's scaled action for a torque (actor-critic sources).
  float unit_action(double torque) const { return static_cast<float>(unit_map->unit(torque)); }

  // z (d x B) and the network output (DQN: Q(s, .) num_actions x B;
  // actor-critic: Q(s, a) 1 x B) of `net` (embedding_net or a network of its
  // shape) for obs (obs_dim x B) and, for actor-critic sources, scaled
  // actions (1 x B; ignored and may be empty for DQN). Resizes z and out.
  // Throws std::invalid_argument on shapes that do not fit.
  void embed_with(const Mlp<float>& net, const Eigen::Ref<const Eigen::MatrixXf>& obs,
                  const Eigen::Ref<const Eigen::MatrixXf>& actions, Eigen::MatrixXf& z, Eigen::MatrixXf& out,
                  MlpScratch<float>& scratch) const;
  void embed(const Eigen::Ref<const Eigen::MatrixXf>& obs, const Eigen::Ref<const Eigen::MatrixXf>& actions,
             Eigen::MatrixXf& z, Eigen::MatrixXf& out, MlpScratch<float>& scratch) const {
    embed_with(embedding_net, obs, actions, z, out, scratch);
  }
};

// The set Z (its file: qshape/io/z_file.hpp).
struct ZSet {
  Eigen::MatrixXf embeddings;  // E (d x |Z|), e_i in column i
  Eigen::VectorXf values;      // q (|Z|), q_i = Q_source(s_i, a_i)
  Eigen::MatrixXf states;      // s_i (obs_dim x |Z|)
  Eigen::MatrixXf actions;     // a_i (1 x |Z|) in the source's scaled units (actor-critic sources; else 0 x |Z|)
  std::string model_hash;      // network_hash of the network that produced it
  std::string network_name;    // "q_network" or "critic_0"
  std::string source_task;     // the task the source rollouts ran on
};

// The potential of the shaped reward on a target task, Phi(s, a) for
// batches, of one kind (method.hpp):
//   z                 the paper's: the folded form of kernels/potential over Z;
//   constant          Phi = the mean of Z's q-values, everywhere;
//   shuffled          Z's q-values permuted across its embeddings (a
//                     permutation drawn from `seed`);
//   random-embedding  Z's q-values kept; Z's embeddings and the queries' both
//                     taken from an untrained network of the embedding
//                     network's shape (PyTorch init drawn from `seed`);
//   source-value      no Z: DQN max_a Q_source(s, a) over the target's
//                     torques the source also has; actor-critic
//                     Q1_source(s, a) (critic_0's output).
// Owns scratch memory: one per thread.
class ShapingPotential {
 public:
  // Checks that Z came from this source model (hash; Z may be null only for
  // source-value), that the embedding widths agree and that the target
  // task's observations and kind of actions fit the source network; throws
  // std::invalid_argument naming both sides otherwise.
  ShapingPotential(SourceModel source, const ZSet* z, const Task& target, PotentialKind kind, std::uint64_t seed);
  // The paper's potential (kind z).
  ShapingPotential(SourceModel source, const ZSet& z, const Task& target)
      : ShapingPotential(std::move(source), &z, target, PotentialKind::Z, 0) {}

  // True if Phi depends on the action (actor-critic sources).
  bool takes_action() const { return source_.takes_action(); }
  PotentialKind kind() const { return kind_; }
  const SourceModel& source() const { return source_; }
  // The network the queries are embedded with (kinds z, shuffled, random-embedding).
  const Mlp<float>& query_net() const { return random_net_ ? *random_net_ : source_.embedding_net; }
  // The Z model of kinds z, shuffled and random-embedding (throws for the others).
  const PotentialModel& model() const;

  // phi (B) = Phi(s_j, a_j) for obs (obs_dim x B) and torques (1 x B, the
  // torques the target learner commands, in N m; ignored for DQN sources).
  // phi_j depends on column j alone, whatever B.
  void evaluate(const Eigen::Ref<const Eigen::MatrixXf>& obs, const Eigen::Ref<const Eigen::MatrixXf>& torques,
                Eigen::Ref<Eigen::VectorXf> phi);
  // The same for n observations stored feature-major like environment
  // batches (obs[k * n + i]) and n torques (null for DQN sources).
  void evaluate_feature_major(const float* obs, const float* torques, std::size_t n, float* phi);

 private:
  SourceModel source_;
  PotentialKind kind_;
  std::optional<Mlp<float>> random_net_;     // random-embedding
  std::optional<PotentialModel> potential_;  // z, shuffled, random-embedding
  float constant_ = 0;                       // constant
  std::vector<Eigen::Index> value_rows_;     // source-value, DQN: source outputs of the target's torques
  MlpScratch<float> scratch_;
  Eigen::MatrixXf units_;    // [1 x B] the source's scaled actions of the queries
  Eigen::MatrixXf z_;        // [d x B]
  Eigen::MatrixXf out_;      // source network output
  Eigen::MatrixXf obs_;      // [obs_dim x n] evaluate_feature_major's observations
  Eigen::MatrixXf torques_;  // [1 x n] its torques
  Eigen::VectorXf phi_;      // [n] its potentials
};

}  // namespace qshape
