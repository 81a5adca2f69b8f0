// The environment throughput benchmark, shared by bench/bench_envs.cpp
// (Google Benchmark) and the command line, so both time the same code.
//
// What one measured env-step is: the real PendulumBatch/AcrobotBatch::step()
// (validation, OpenMP chunks, the reference kernel for double, the fast one
// for float, auto-resets) preceded by a uniform random policy that writes the
// action column (RandomPolicy: a pure function of seed, env and step, drawn
// from rng.hpp's counter-based streams). The policy fill is split over the
// same threads, in the same contiguous halves, as the step. Episode phases are staggered at
// start (env i begins at episode step i mod time_limit), so every step resets
// about n / time_limit envs -- the steady state of a long run -- and any window
// of steps carries its share of resets.
//
// Bytes per env-step (bytes_per_env_step) counts the columns the measured path
// reads and writes per env and step, each access once: the policy's action
// write, step()'s pre-pass over the actions, the kernel's state,
// observation, reward, flags and episode counters, and the scan of the two
// flag columns for finished episodes; resets (1/time_limit of the envs, about
// 100 bytes each) add under one byte and are left out. Read against the
// memcpy traffic rate (bytes read + written per second) it tells how far a
// figure is from the memory-bandwidth limit of its working set.
#pragma once

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <ostream>
#include <string>
#include <vector>

#include "qshape/acrobot.hpp"
#include "qshape/aligned.hpp"
#include "qshape/pendulum.hpp"
#include "qshape/rng.hpp"

namespace qshape::bench {

enum class EnvKind { Pendulum, Acrobot };
enum class Precision { Double, Float };  // Double: reference kernel; Float: fast kernel

inline const char* to_string(EnvKind e) { return e == EnvKind::Pendulum ? "pendulum" : "acrobot"; }
inline const char* to_string(Precision p) { return p == Precision::Double ? "double" : "float"; }

// Stream domain of the benchmark's random policy (env resets use kEnvResetDomain).
inline constexpr std::uint64_t kRandomPolicyDomain = 2;

// Envs per thread below which the policy fill stays on the calling thread.
inline constexpr std::size_t kPolicyMinChunk = 2048;

// Uniform random policy over a batch. The action of env i at step t comes
// from draw i of stream (seed, t) of domain kRandomPolicyDomain: a pure
// function of (seed, i, t), whatever the thread count or the batch split.
// Streams are keyed by step and count envs, rather than keyed by env and
// counting steps, so that a step needs one key, not a column of n 8-byte keys
// read from memory.
class RandomPolicy {
 public:
  explicit RandomPolicy(std::uint64_t seed) : seed_(seed) {}

  // actions[i] = uniform torque in [low, high) at step t, for i < n.
  template <class Real>
  void fill_continuous(Real* actions, std::size_t n, std::uint64_t t, double low, double high) const {
    std::uint64_t x = stream_key(seed_, t, kRandomPolicyDomain) + kGoldenGamma;  // random_bits(key, i) = mix64(x)
    const float lo = static_cast<float>(low);
    const float width = static_cast<float>(high - low);
#pragma omp parallel for simd schedule(static) if (parallel : n >= 2 * kPolicyMinChunk) linear(x : kGoldenGamma)
    for (std::size_t i = 0; i < n; ++i) {
      const auto top24 = static_cast<std::int32_t>(mix64(x) >> 40);
      actions[i] = static_cast<Real>(lo + width * (static_cast<float>(top24) * 0x1.0p-24f));
      x += kGoldenGamma;
    }
  }

  // actions[i] = uniform index in [0, num_actions) at step t, for i < n, by
  // Lemire's multiply-shift of the top 32 bits (bias below 2^-32 * num_actions).
  void fill_discrete(std::int32_t* actions, std::size_t n, std::uint64_t t, std::uint32_t num_actions) const {
    std::uint64_t x = stream_key(seed_, t, kRandomPolicyDomain) + kGoldenGamma;  // random_bits(key, i) = mix64(x)
#pragma omp parallel for simd schedule(static) if (parallel : n >= 2 * kPolicyMinChunk) linear(x : kGoldenGamma)
    for (std::size_t i = 0; i < n; ++i) {
      actions[i] = static_cast<std::int32_t>(((mix64(x) >> 32) * num_actions) >> 32);
      x += kGoldenGamma;
    }
  }

 private:
  std::uint64_t seed_;
};

// Column bytes read and written per env-step on the measured path (see the
// header comment for what is counted).
inline std::size_t bytes_per_env_step(EnvKind env, Precision precision) {
  const std::size_t r = precision == Precision::Double ? 8 : 4;  // one Real
  const std::size_t flags = 2, counter = 4;
  const std::size_t scan = flags;
  if (env == EnvKind::Pendulum) {
    const std::size_t policy = r;            // action written
    const std::size_t prepass = r;           // action finiteness check
    // read th, thdot, action, return, step (+ sin th from obs on the fast path);
    // write th, thdot, 3 obs, reward, return, step, 2 flags
    const std::size_t kernel_read = 4 * r + counter + (precision == Precision::Float ? r : 0);
    const std::size_t kernel_write = 7 * r + counter + flags;
    return policy + prepass + kernel_read + kernel_write + scan;
  }
  const std::size_t policy = 4;        // int32 action written
  const std::size_t prepass = 4 + r;   // action read, torque written
  // read torque, 4 state, return, step (+ 4 sin/cos from obs on the fast path);
  // write 4 state, 6 obs, reward, return, step, 2 flags
  const std::size_t kernel_read = 6 * r + counter + (precision == Precision::Float ? 4 * r : 0);
  const std::size_t kernel_write = 12 * r + counter + flags;
  return policy + prepass + kernel_read + kernel_write + scan;
}

// One batch driven by the random policy: step() advances it by one env-step.
class EnvRunner {
 public:
  virtual ~EnvRunner() = default;
  // Fills the action column from the policy, then steps the batch once.
  virtual void step() = 0;
  virtual std::size_t num_envs() const = 0;
};

namespace detail {

// Env i starts at episode step i mod time_limit (see the header comment).
template <class Batch>
void stagger_episodes(Batch& batch) {
  const int limit = batch.params().time_limit;
  for (std::size_t i = 0; i < batch.size(); ++i) batch.out.episode_step[i] = static_cast<std::int32_t>(i % limit);
}

template <class Real>
class PendulumRunner final : public EnvRunner {
 public:
  PendulumRunner(std::size_t n, std::uint64_t seed) : batch_(n, seed), policy_(seed), actions_(n) {
    stagger_episodes(batch_);
  }
  void step() override {
    const ActionSpace& space = batch_.action_space();
    policy_.fill_continuous(actions_.data(), batch_.size(), t_++, space.low(), space.high());
    batch_.step(actions_.data());
  }
  std::size_t num_envs() const override { return batch_.size(); }

 private:
  PendulumBatch<Real> batch_;
  RandomPolicy policy_;
  Column<Real> actions_;  // [n]
  std::uint64_t t_ = 0;
};

template <class Real>
class AcrobotRunner final : public EnvRunner {
 public:
  AcrobotRunner(std::size_t n, std::uint64_t seed) : batch_(n, seed), policy_(seed), actions_(n) {
    stagger_episodes(batch_);
  }
  void step() override {
    policy_.fill_discrete(actions_.data(), batch_.size(), t_++, static_cast<std::uint32_t>(batch_.action_space().num_actions()));
    batch_.step(actions_.data());
  }
  std::size_t num_envs() const override { return batch_.size(); }

 private:
  AcrobotBatch<Real> batch_;
  RandomPolicy policy_;
  Column<std::int32_t> actions_;  // [n]
  std::uint64_t t_ = 0;
};

}  // namespace detail

// A runner for (env, precision) with n envs under `seed`.
inline std::unique_ptr<EnvRunner> make_env_runner(EnvKind env, Precision precision, std::size_t n,
                                                  std::uint64_t seed) {
  if (env == EnvKind::Pendulum) {
    if (precision == Precision::Double) return std::make_unique<detail::PendulumRunner<double>>(n, seed);
    return std::make_unique<detail::PendulumRunner<float>>(n, seed);
  }
  if (precision == Precision::Double) return std::make_unique<detail::AcrobotRunner<double>>(n, seed);
  return std::make_unique<detail::AcrobotRunner<float>>(n, seed);
}

// Sets the OpenMP thread count for the lifetime of the guard.
class ThreadCountGuard {
 public:
  explicit ThreadCountGuard(int threads) : previous_(omp_get_max_threads()) { omp_set_num_threads(threads); }
  ~ThreadCountGuard() { omp_set_num_threads(previous_); }
  ThreadCountGuard(const ThreadCountGuard&) = delete;
  ThreadCountGuard& operator=(const ThreadCountGuard&) = delete;

 private:
  int previous_;
};

struct EnvBenchConfig {
  EnvKind env = EnvKind::Pendulum;
  Precision precision = Precision::Float;
  std::size_t num_envs = 4096;
  int threads = 1;
};

struct EnvBenchResult {
  EnvBenchConfig config;
  double median_steps_per_second = 0;  // env-steps/s, median over repetitions
  double min_steps_per_second = 0;
  double max_steps_per_second = 0;
  std::size_t steps_per_repetition = 0;  // batch steps timed per repetition
  std::size_t bytes_per_env_step = 0;
};

struct EnvBenchOptions {
  int repetitions = 5;
  double seconds_per_repetition = 0.05;  // at least one batch step per repetition
  std::uint64_t seed = 0;
};

// Median of a non-empty vector (the mean of the two middle values for an even count).
inline double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t m = v.size() / 2;
  return v.size() % 2 ? v[m] : 0.5 * (v[m - 1] + v[m]);
}

// Seconds taken by `steps` batch steps of `runner`.
inline double time_steps(EnvRunner& runner, std::size_t steps) {
  const auto start = std::chrono::steady_clock::now();
  for (std::size_t s = 0; s < steps; ++s) runner.step();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Times one configuration: the warm-up doubles the step count until a
// repetition lasts options.seconds_per_repetition, then every repetition
// times that many batch steps.
inline EnvBenchResult run_env_benchmark(const EnvBenchConfig& config, const EnvBenchOptions& options = {}) {
  const ThreadCountGuard threads(config.threads);
  const auto runner = make_env_runner(config.env, config.precision, config.num_envs, options.seed);
  std::size_t steps = 1;
  while (time_steps(*runner, steps) < options.seconds_per_repetition) steps *= 2;
  std::vector<double> rates;
  for (int r = 0; r < options.repetitions; ++r)
    rates.push_back(static_cast<double>(steps * config.num_envs) / time_steps(*runner, steps));
  EnvBenchResult result;
  result.config = config;
  result.median_steps_per_second = median(rates);
  result.min_steps_per_second = *std::min_element(rates.begin(), rates.end());
  result.max_steps_per_second = *std::max_element(rates.begin(), rates.end());
  result.steps_per_repetition = steps;
  result.bytes_per_env_step = bytes_per_env_step(config.env, config.precision);
  return result;
}

// memcpy rate of `bytes` (median over repetitions, one thread), in GB/s of
// bytes copied; the memory traffic (read + write) is twice that.
inline double memcpy_gb_per_second(std::size_t bytes = std::size_t{256} << 20, int repetitions = 5) {
  std::vector<char> src(bytes, 1), dst(bytes, 0);
  std::memcpy(dst.data(), src.data(), bytes);  // faults both buffers in before timing
  std::vector<double> rates;
  for (int r = 0; r < repetitions; ++r) {
    const auto start = std::chrono::steady_clock::now();
    std::memcpy(dst.data(), src.data(), bytes);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    // A byte of the copy feeds the next source, so no copy can be elided.
    src[static_cast<std::size_t>(r)] = dst[bytes - 1 - static_cast<std::size_t>(r)];
    rates.push_back(static_cast<double>(bytes) / seconds * 1e-9);
  }
  return median(rates);
}

// The standard grid: both envs, both precisions, these batch sizes and thread counts.
inline std::vector<EnvBenchConfig> standard_env_bench_grid() {
  std::vector<EnvBenchConfig> grid;
  for (EnvKind env : {EnvKind::Pendulum, EnvKind::Acrobot})
    for (Precision precision : {Precision::Double, Precision::Float})
      for (std::size_t n : {std::size_t{1}, std::size_t{16}, std::size_t{256}, std::size_t{4096},
                            std::size_t{65536}, std::size_t{1048576}})
        for (int threads : {1, 2}) grid.push_back({env, precision, n, threads});
  return grid;
}

// Prints one line per result (env, precision, batch, threads, median and
// range of env-steps/s, bytes per env-step, implied GB/s) under a header
// naming the memcpy rate.
inline void print_env_bench_table(std::ostream& os, const std::vector<EnvBenchResult>& results,
                                  double memcpy_gbs) {
  char line[200];
  std::snprintf(line, sizeof line, "memcpy 256 MiB: %.1f GB/s copied (%.1f GB/s read + write)\n", memcpy_gbs,
                2 * memcpy_gbs);
  os << line;
  std::snprintf(line, sizeof line, "%-9s %-6s %8s %3s %12s %12s %12s %6s %8s\n", "env", "real", "batch", "thr",
                "median/s", "min/s", "max/s", "B/step", "GB/s");
  os << line;
  for (const EnvBenchResult& r : results) {
    std::snprintf(line, sizeof line, "%-9s %-6s %8zu %3d %12.4g %12.4g %12.4g %6zu %8.1f\n", to_string(r.config.env),
                  to_string(r.config.precision), r.config.num_envs, r.config.threads, r.median_steps_per_second,
                  r.min_steps_per_second, r.max_steps_per_second, r.bytes_per_env_step,
                  r.median_steps_per_second * static_cast<double>(r.bytes_per_env_step) * 1e-9);
    os << line;
  }
}

}  // namespace qshape::bench
