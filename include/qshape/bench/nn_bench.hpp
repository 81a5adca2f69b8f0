// The neural-network benchmark, shared by bench/bench_nn.cpp (Google
// Benchmark) and the command line (`qshape bench nn`), so both time the same
// code.
//
// FLOP counting (multiply and add count as two, bias, ReLU, loss and Adam
// are not counted): a layer of in x out on a batch B costs 2*in*out*B per
// GEMM. One DQN update runs the online forward, the target forward, the
// weight-gradient GEMM of every layer and the input-gradient GEMM of every
// layer but the first, so with F = sum over layers of 2*in*out*B it costs
// 3F + (F minus the first layer's share).
//
// One actor-critic update is one ActorCriticAgent<float>::train_step (the
// path training runs), with F(net) as above on the batch B, F1(net) the
// first layer's share, A the actor and C each critic (nc critics: 2 for TD3,
// 1 for DDPG). Every step costs
//   target actor forward F(A) + nc target critic forwards nc F(C)   (targets)
//   + nc (critic forward F(C) + dW F(C) + dX F(C) - F1(C))         (critics)
// and every policy_delay-th step (TD3 2, DDPG 1) also the actor update:
//   actor forward F(A) + critic 1 forward F(C) + critic 1 input gradient
//   through all its layers F(C) (no dW: the critic is frozen there)
//   + actor dW F(A) + actor dX F(A) - F1(A).
// The actor update is amortised over policy_delay: flops() is the mean per
// train_step, and the timing is the mean over many consecutive train_steps,
// so a TD3 figure is the mean of a critic-only and a critic+actor step.
// Target smoothing noise, tanh, the action map, losses, Adam and the Polyak
// updates are not counted.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "qshape/agents/actor_critic.hpp"
#include "qshape/nn/adam.hpp"
#include "qshape/nn/mlp.hpp"
#include "qshape/agents/replay_buffer.hpp"

namespace qshape {

// Counted FLOPs of one DQN update of a net of `sizes` on a batch (see above).
double dqn_update_flops(const std::vector<Eigen::Index>& sizes, Eigen::Index batch);
// Counted FLOPs of one actor-critic train_step (see above), the actor update
// amortised over policy_delay.
double actor_critic_update_flops(const std::vector<Eigen::Index>& actor_sizes,
                                 const std::vector<Eigen::Index>& critic_sizes, std::size_t num_critics,
                                 std::int64_t policy_delay, Eigen::Index batch);

// The single-thread float GEMM rate (GFLOP/s) of an n x n x n product
// measured now: the median of `repetitions` timings of at least 0.2 s each.
double gemm_gflops_now(Eigen::Index n = 1024, int repetitions = 3);
// The same rate with `threads` single-thread GEMMs running at once, one per
// thread (the machine's own limit for that many single-threaded jobs):
// gemm_gflops_now(n, repetitions) of each thread, in thread order.
std::vector<double> concurrent_gemm_gflops(int threads, Eigen::Index n = 1024, int repetitions = 1);

// CPU seconds consumed so far by the calling thread. The benchmarks time
// with it rather than the wall clock, so that a busy shared machine
// (preemption) does not count against the code under test.
double thread_cpu_seconds();
// CPU seconds (user + system) consumed so far by the whole process.
double process_cpu_seconds();
// Seconds the host has taken from this (virtual) machine's CPUs since boot,
// summed over its CPUs: the "steal" column of Linux's /proc/stat. On a
// shared VM this is the time our runnable threads waited for the host; a
// negative value means the machine does not report it.
double host_steal_seconds();

// One benchmark case, timings as the median over repetitions.
struct NnBenchResult {
  std::string name;                       // e.g. "dqn_update [6, 256, 256, 3] batch 128"
  double microseconds_per_update = 0.0;   // median thread CPU time of one call
  double gflops = 0.0;                    // counted FLOPs / median time, in GFLOP/s
  double gemm_gflops = 0.0;               // large single-thread GEMM rate of the same run
};

// One DQN-like update of a float online/target pair, as SB3's DQN.train step:
// target inference on next_obs, TD targets r + 0.99 (1 - terminated) max_a Q',
// online forward on obs, Huber loss on the taken action of each column,
// backward, clip_grad_norm 10, Adam step (lr 1e-4). The batches come from a
// fixed pool of random transitions, cycled.
class DqnUpdateBench {
 public:
  // sizes as for Mlp (at least {obs, actions}), batch >= 1.
  DqnUpdateBench(std::vector<Eigen::Index> sizes, Eigen::Index batch, std::uint64_t seed = 0);
  // Performs one update.
  void run();
  // Counted FLOPs of one update (see the header comment).
  double flops() const { return flops_; }
  // "dqn_update [sizes] batch B".
  const std::string& name() const { return name_; }
  // Huber loss of the last update.
  double last_loss() const { return last_loss_; }

 private:
  using Matrix = Eigen::MatrixXf;
  static constexpr Eigen::Index kPoolBatches = 16;

  Eigen::Index batch_;
  Mlp<float> online_;
  Mlp<float> target_;
  Adam<float> adam_;
  MlpScratch<float> scratch_;
  Matrix obs_;                         // obs x (kPoolBatches * batch)
  Matrix next_obs_;                    // obs x (kPoolBatches * batch)
  std::vector<Eigen::Index> actions_;  // kPoolBatches * batch
  Eigen::VectorXf rewards_;            // kPoolBatches * batch
  Eigen::VectorXf terminated_;         // kPoolBatches * batch, 0 or 1
  Matrix q_next_;                      // actions x batch
  Matrix td_target_;                   // 1 x batch
  Matrix q_taken_;                     // 1 x batch
  Matrix d_q_taken_;                   // 1 x batch
  Matrix d_q_;                         // actions x batch
  Eigen::Index next_batch_ = 0;
  double flops_ = 0.0;
  double last_loss_ = 0.0;
  std::string name_;
};

// One TD3 or DDPG update (ActorCriticAgent<float>::train_step) on Pendulum
// shapes (obs 3, action 1, torque space [-2, 2]), SB3 defaults for the algo
// (TD3: twin critics, policy_delay 2, target noise 0.2 clipped at 0.5; DDPG:
// one critic, policy_delay 1), actor and critic hidden layers `hidden`, on
// minibatches of `batch` random transitions from a fixed pool, cycled.
class ActorCriticUpdateBench {
 public:
  ActorCriticUpdateBench(const std::string& algo, std::vector<std::int64_t> hidden, Eigen::Index batch,
                         std::uint64_t seed = 0);
  // Performs one train_step.
  void run();
  // Counted FLOPs of one train_step, the actor update amortised (see the header comment).
  double flops() const { return flops_; }
  // "td3_update actor/critic [400, 300] batch B".
  const std::string& name() const { return name_; }
  // Critic loss of the last update.
  double last_critic_loss() const { return last_loss_; }

 private:
  static constexpr std::size_t kPoolBatches = 8;
  std::unique_ptr<ActorCriticAgent<float>> agent_;
  std::vector<Minibatch> pool_;
  RandomStream rng_;
  std::size_t next_batch_ = 0;
  double flops_ = 0.0;
  double last_loss_ = 0.0;
  std::string name_;
};

// C (n x n) = A (n x n) * B (n x n) in float on one thread, through the
// dense layers' product (kernels::dense_forward): the reference rate the MLP
// update is compared with.
class GemmBench {
 public:
  explicit GemmBench(Eigen::Index n, std::uint64_t seed = 0);
  // Performs one product.
  void run();
  // 2 n^3.
  double flops() const { return 2.0 * static_cast<double>(n_) * static_cast<double>(n_) * static_cast<double>(n_); }
  // "gemm n x n x n".
  const std::string& name() const { return name_; }

 private:
  Eigen::Index n_;
  Eigen::MatrixXf a_, b_, c_;  // n x n each
  Eigen::VectorXf zero_bias_;  // n
  std::string name_;
};

// One GEMM rate sample of a long parallel job (an experiment grid).
struct GemmSample {
  double time = 0;          // seconds since the job started
  std::int64_t worker = 0;  // the worker that measured it
  double gflops = 0;        // its single-thread GEMM rate
};

// The job's GEMM rate as a time average: each worker's samples joined by
// straight lines over the time between its first and last (one sample: its
// value), then the mean over the workers. 0 if there are no samples.
double time_averaged_gflops(const std::vector<GemmSample>& samples);

// Samples the single-thread GEMM rate all through a long parallel job, so
// that a limit computed from it follows a shared machine's drift rather than
// its state at two moments. Each worker calls between_runs(w) before each of
// its runs; at most once per `interval_seconds` per worker, that times a GEMM
// of n x n x n for at least `sample_seconds` of the worker's CPU time while
// the other workers go on with theirs. Thread-safe for distinct workers.
class GemmSampler {
 public:
  GemmSampler(std::size_t workers, double interval_seconds = 30.0, double sample_seconds = 0.05,
              Eigen::Index n = 1024);
  ~GemmSampler();
  GemmSampler(const GemmSampler&) = delete;
  GemmSampler& operator=(const GemmSampler&) = delete;

  // Worker `worker` (< workers) is between two runs: samples if its last
  // sample (or the sampler's construction) is `interval_seconds` ago.
  void between_runs(std::size_t worker);
  // Rates that workers 0, 1, ... measured together just now, one each
  // (concurrent_gemm_gflops as the job starts and ends).
  void add_all(const std::vector<double>& gflops);
  // Every sample so far, times since the sampler's construction, in the
  // order taken.
  std::vector<GemmSample> samples() const;

 private:
  struct Worker;
  double seconds_since_start() const;
  std::chrono::steady_clock::time_point start_;
  double interval_seconds_, sample_seconds_;
  Eigen::Index n_;
  std::vector<std::unique_ptr<Worker>> workers_;  // each touched only by its worker
  mutable std::mutex lock_;                       // guards samples_
  std::vector<GemmSample> samples_;
};

struct NnBenchOptions {
  int repetitions = 5;       // timings per case; the median is reported
  double min_seconds = 0.2;  // each timing runs the case at least this long
  Eigen::Index gemm_size = 1024;
};

// Times the large GEMM, the DQN updates of [6, 64, 64, 3] batch 32 and
// [6, 256, 256, 3] batch 128 and the TD3 and DDPG updates of actor/critic
// [400, 300] at batch 100 and 256, taking turns within each repetition so
// that a change in the machine's load hits all cases alike; returns the GEMM
// first, then the updates in that order, each with gemm_gflops set. Throws std::invalid_argument
// for repetitions < 1 or min_seconds < 0.
std::vector<NnBenchResult> run_nn_bench(const NnBenchOptions& options = {});

}  // namespace qshape
