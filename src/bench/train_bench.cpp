#include "qshape/bench/train_bench.hpp"

#include <algorithm>
#include <functional>

#include "qshape/agents/actor_critic.hpp"
#include "qshape/agents/dqn.hpp"
#include "qshape/bench/nn_bench.hpp"
#include "qshape/transfer/source_model.hpp"
#include "qshape/transfer/transfer.hpp"

namespace qshape {

namespace {

constexpr Eigen::Index kZSize = 2000;  // about 10 source episodes

double median(std::vector<double> x) {
  std::sort(x.begin(), x.end());
  const std::size_t n = x.size();
  return n % 2 ? x[n / 2] : 0.5 * (x[n / 2 - 1] + x[n / 2]);
}

std::vector<Eigen::Index> sizes_of(Eigen::Index in, const std::vector<std::int64_t>& hidden, Eigen::Index out) {
  std::vector<Eigen::Index> sizes{in};
  sizes.insert(sizes.end(), hidden.begin(), hidden.end());
  sizes.push_back(out);
  return sizes;
}

// The RunInfo of a source that exists only in memory.
RunInfo identity_of(const std::string& task, Algo algo) {
  RunInfo info;
  info.task = task;
  info.algo = algo;
  return info;
}

// A frozen source of the given shape with random weights, and a random Z stamped with its hash.
Transfer random_shaping(Algo algo, const std::string& source_task, const Task& target,
                        std::vector<Eigen::Index> sizes) {
  RandomStream rng(stream_key(1, 0, 99));
  const Mlp<float> embedding_net(sizes, rng);
  std::optional<Mlp<float>> actor;
  if (!algo_traits(algo).discrete) actor.emplace(std::vector<Eigen::Index>{sizes.front() - 1, 8, 1}, rng);
  std::vector<const Mlp<float>*> nets;
  if (actor) nets.push_back(&*actor);
  nets.push_back(&embedding_net);
  SourceModel source =
      SourceModel::from_networks("random " + algo_name(algo) + " source", identity_of(source_task, algo),
                                 task_by_name(source_task), nets);
  ZSet z;
  z.embeddings.resize(source.embedding_dim(), kZSize);
  for (Eigen::Index i = 0; i < z.embeddings.size(); ++i) z.embeddings.data()[i] = static_cast<float>(rng.next_unit());
  z.values.resize(kZSize);
  for (Eigen::Index i = 0; i < kZSize; ++i) z.values(i) = static_cast<float>(rng.next_uniform(-100, 0));
  z.model_hash = source.model_hash;
  Transfer transfer;
  transfer.spec = parse_method("shaping");
  transfer.potential.emplace(std::move(source), z, target);
  return transfer;
}

// Median CPU seconds of `repetitions` runs of train(transfer) and the run's counts.
TrainBenchResult time_both(const std::string& name, int repetitions,
                           const std::function<TrainCurves(Transfer*)>& train, const std::function<Transfer()>& shaping) {
  TrainBenchResult r;
  r.name = name;
  std::vector<double> plain, shaped;
  // The two arms take turns, and which one goes first alternates, so that a
  // drift of the machine's speed does not favour either.
  const auto time_plain = [&] {
    const double t0 = thread_cpu_seconds();
    const TrainCurves a = train(nullptr);
    plain.push_back(thread_cpu_seconds() - t0);
    r.steps = a.steps;
    r.updates = a.updates;
  };
  const auto time_shaped = [&] {
    Transfer transfer = shaping();
    const double t0 = thread_cpu_seconds();
    train(&transfer);
    shaped.push_back(thread_cpu_seconds() - t0);
  };
  for (int k = 0; k < repetitions; ++k) {
    if (k % 2 == 0) {
      time_plain();
      time_shaped();
    } else {
      time_shaped();
      time_plain();
    }
  }
  r.plain_seconds = median(plain);
  r.shaped_seconds = median(shaped);
  r.plain_updates_per_second = static_cast<double>(r.updates) / r.plain_seconds;
  r.shaped_updates_per_second = static_cast<double>(r.updates) / r.shaped_seconds;
  return r;
}

TrainBenchResult dqn_case(const std::string& preset, std::int64_t steps, std::int64_t learning_starts,
                          int repetitions) {
  DqnConfig c = dqn_preset(preset);
  c.total_timesteps = steps;
  c.learning_starts = learning_starts;
  c.eval_freq = 0;
  c.eval_episodes = 1;
  const Task target = task_by_name("acrobot-restricted");
  return time_both(
      "dqn " + preset + " acrobot-restricted", repetitions,
      [&](Transfer* t) { return train_dqn(c, target, 0, {}, t).curves; },
      [&] { return random_shaping(Algo::Dqn, "acrobot", target, sizes_of(6, c.net_arch, 3)); });
}

TrainBenchResult actor_critic_case(const std::string& algo, const std::string& preset, std::int64_t steps,
                                   int repetitions) {
  ActorCriticConfig c = actor_critic_preset(algo, preset);
  c.total_timesteps = steps;
  c.eval_freq = 0;
  c.eval_episodes = 1;
  const Task target = task_by_name("pendulum-restricted");
  return time_both(
      algo + " " + preset + " pendulum-restricted", repetitions,
      [&](Transfer* t) { return train_actor_critic(c, target, 0, {}, t).curves; },
      [&] { return random_shaping(algo_by_name(algo), "pendulum", target, sizes_of(4, c.net_arch_critic, 1)); });
}

}  // namespace

std::vector<TrainBenchResult> run_train_bench(int repetitions) {
  return {
      dqn_case("zoo", 4000, 0, repetitions),
      dqn_case("paper", 101000, 1000, repetitions),
      actor_critic_case("td3", "paper", 1200, repetitions),
      actor_critic_case("ddpg", "paper", 1200, repetitions),
      actor_critic_case("td3", "rltools", 4000, repetitions),
  };
}

}  // namespace qshape
