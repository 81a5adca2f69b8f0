// The training benchmark (`qshape bench train`): what reward shaping costs
// inside the real training loops. Each case trains the same config twice on
// a target task, once from scratch and once with shaping from a frozen
// source network of the source's shape (random weights: the cost does not
// depend on them) and a random Z, and reports updates per CPU second of the
// whole loop (acting, environment, buffer, potentials and updates). For DQN
// the shaping cost is one source forward per environment step (Phi(s'); Phi(s)
// is carried over) and two cached floats per sample; for DDPG/TD3 it is one
// source-critic forward per step (Phi(s, a)) and one batched source-critic
// forward per update (Phi(s', a')).
#pragma once

#include <string>
#include <vector>

namespace qshape {

struct TrainBenchResult {
  std::string name;                  // e.g. "dqn zoo acrobot-restricted"
  long long steps = 0;               // environment steps per run
  long long updates = 0;             // gradient steps per run
  double plain_seconds = 0;          // median CPU seconds, scratch
  double shaped_seconds = 0;         // median CPU seconds, shaping
  double plain_updates_per_second = 0;
  double shaped_updates_per_second = 0;
  // shaped_seconds / plain_seconds - 1 (the bar: <= 10% DQN, <= 35% DDPG/TD3).
  double shaping_cost() const { return shaped_seconds / plain_seconds - 1; }
};

// Runs every case `repetitions` times each way (medians), single thread.
std::vector<TrainBenchResult> run_train_bench(int repetitions);

}  // namespace qshape
