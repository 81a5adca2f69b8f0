// qshape sample-z --model SOURCE.h5 --episodes 10 --out Z.h5 [--seed S] [--policy greedy]
//
// Rolls out the source policy for n episodes as one batch and writes the set
// Z and the trajectories to a Z file (docs/hdf5_layout.md, "Z file").
#include <cstdio>
#include <filesystem>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>

#include "commands.hpp"
#include "conventions.hpp"
#include "qshape/experiment/resources.hpp"
#include "qshape/transfer/source_model.hpp"
#include "qshape/io/run_file.hpp"
#include "qshape/io/z_file.hpp"

namespace qshape::cli {

namespace {

struct SampleZOptions {
  std::string model;
  std::int64_t episodes = 10;
  std::string out;
  std::uint64_t seed = 0;
  std::string policy = "greedy";
  bool force = false;
};

void run_sample_z(const SampleZOptions& o) {
  check_output("--out", o.out, {o.model}, o.force);
  const SourceModel source = load_source_model(o.model);
  // Z and its trajectories, their copy in the file being written, and the rollout batch.
  const std::vector<Eigen::Index>& sizes = source.embedding_net.sizes();
  const std::size_t obs_dim = source.task.obs_dim();
  check_memory(2 * estimate_z_bytes(o.episodes, source.embedding_net.embedding_size(), obs_dim) +
                   estimate_batch_bytes(o.episodes, {sizes.begin(), sizes.end()}, obs_dim),
               "qshape sample-z: " + std::to_string(o.episodes) + " episodes", "lower --episodes");
  ZRollout rollout;
  const ZSet z = sample_z(source, o.episodes, o.seed, o.policy, &rollout);
  write_z_file(o.out, z, rollout);
  std::printf("%s: |Z| = %lld pairs, d = %lld (%s of %s on %s, %s), %lld %s episodes, mean return %.2f\n",
              o.out.c_str(), static_cast<long long>(z.embeddings.cols()), static_cast<long long>(z.embeddings.rows()),
              z.network_name.c_str(), algo_name(source.info.algo).c_str(), z.source_task.c_str(), z.model_hash.c_str(),
              static_cast<long long>(o.episodes), rollout.policy.c_str(), rollout.mean_return());
}

}  // namespace

void add_sample_z_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("sample-z", "Roll out a source model and write its set Z (embeddings, values, "
                                             "trajectories) to a Z file (HDF5)");
  auto o = std::make_shared<SampleZOptions>();
  cmd->add_option("--model", o->model, "source run file written by qshape train")->required();
  cmd->add_option("--episodes", o->episodes, "source episodes, run as one batch")
      ->transform(integer_in(1, kInt64Max))
      ->capture_default_str();
  cmd->add_option("--out", o->out, "Z file to write")->required();
  cmd->add_option("--seed", o->seed, "seed of the environment batch and of the policy noise")
      ->transform(integer_in(0, kUint64Max))
      ->capture_default_str();
  cmd->add_option("--policy", o->policy,
                  "greedy, epsilon:<eps> (dqn sources) or gaussian:<std in the actor's scaled space> (td3/ddpg)")
      ->capture_default_str();
  cmd->add_flag("--force", o->force, "replace an existing --out file");
  cmd->callback([o] { run_sample_z(*o); });
}

}  // namespace qshape::cli
