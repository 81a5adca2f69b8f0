// The environment throughput benchmark, shared by bench/bench_envs.cpp
// (Google Benchmark) and the command line, so both time the same code.
//
// What one measured env-step is: the real PendulumBatch/AcrobotBatch::step()
// (validation, OpenMP chunks, the reference kernel for double, the fast one
// for float, auto-resets) preceded by a uniform random policy that writes the
// action column (RandomPolicy: a pure function of seed, env and step, drawn
// from rng.hpp's counter-based streams), split over the same threads in the
// same contiguous chunks as the step. Episode phases are staggered at start
// (env i begins at episode step i mod time_limit), so every step resets about
// n / time_limit envs -- the steady state of a long run -- and any window of
// steps carries its share of resets.
//
// Bytes per env-step (bytes_per_env_step): the sizes of the per-env columns
// that one step reads plus those it writes, each column once per direction
// however many passes touch it (a column read and written counts twice; the
// action column, written by the policy and read by the step, too). Resets
// (1/time_limit of the envs, about 100 bytes each) add under one byte and are
// left out. Read against the memcpy traffic rate (bytes read + written per
// second), it tells how far a figure is from the memory-bandwidth limit once
// the batch outgrows the caches.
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
#include <vector>

#include "qshape/envs/acrobot.hpp"
#include "qshape/kernels/parallel_chunks.hpp"
#include "qshape/core/aligned.hpp"
#include "qshape/envs/pendulum.hpp"
#include "qshape/core/rng.hpp"

namespace qshape::bench {

enum class EnvKind { Pendulum, Acrobot };
enum class Precision { Double, Float };  // Double: reference kernel; Float: fast kernel

inline const char* to_string(EnvKind e) { return e == EnvKind::Pendulum ? "pendulum" : "acrobot"; }
inline const char* to_string(Precision p) { return p == Precision::Double ? "double" : "float"; }

// Stream domain of the benchmark's random policy (env resets use kEnvResetDomain).
inline constexpr std::uint64_t kRandomPolicyDomain = 2;

// The policy is compiled for 512-bit vectors where GCC targets x86-64, whose
// tuning prefers 256-bit ones: a 64-bit multiply then covers 8 lanes, not 4,
// in the same time (up to the matching pop_options below).
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#pragma GCC push_options
#pragma GCC target("prefer-vector-width=512")
#endif

// Envs per thread below which the policy fill stays on the calling thread
// (the fill takes about 0.2 ns per env: a smaller share is not worth a fork).
inline constexpr std::size_t kPolicyMinChunk = 4096;

// Calls fn(begin, end) on contiguous chunks of [0, n) over the OpenMP
// threads, split like the batch step's chunks (equal, starting on multiples
// of 64), so that in a large batch each thread writes the actions it then
// steps. One chunk runs on the calling thread, outside any parallel region.
template <class Fn>
void for_policy_chunks(std::size_t n, Fn fn) {
  detail::parallel_chunks(n, kPolicyMinChunk, fn);
}

// Uniform random policy over a batch, a pure function of (seed, env i,
// step t) whatever the thread count or the batch split: the action of env i
// at step t comes from draw i / 2 of stream (seed, t) of domain
// kRandomPolicyDomain, its high half for even i and its low half for odd i.
// Two envs per 64-bit draw halve the generator's 64-bit multiplies, its
// bottleneck; streams keyed by step (rather than by env, counting steps) need
// one key per step, not a column of n keys read from memory every step.
class RandomPolicy {
 public:
  explicit RandomPolicy(std::uint64_t seed) : seed_(seed) {}

  // actions[i] = uniform torque in [low, high) at step t, for i < n.
  template <class Real>
  void fill_continuous(Real* actions, std::size_t n, std::uint64_t t, double low, double high) const {
    const std::uint64_t key = stream_key(seed_, t, kRandomPolicyDomain);
    const float lo = static_cast<float>(low);
    const float width = static_cast<float>(high - low) * 0x1.0p-24f;  // per unit of 24 random bits
    const auto torque = [=](std::uint64_t bits24) {
      return static_cast<Real>(lo + width * static_cast<float>(static_cast<std::int32_t>(bits24)));
    };
    for_policy_chunks(n, [=](std::size_t begin, std::size_t end) {  // begin is even
      const std::size_t pairs = (end - begin) / 2;
      Real* a = actions + begin;
      std::uint64_t x = key + (begin / 2 + 1) * kGoldenGamma;  // random_bits(key, j) = mix64(x)
#pragma omp simd linear(x : kGoldenGamma)
      for (std::size_t j = 0; j < pairs; ++j) {
        const std::uint64_t bits = mix64(x);
        a[2 * j] = torque(bits >> 40);
        a[2 * j + 1] = torque((bits >> 8) & 0xFFFFFF);
        x += kGoldenGamma;
      }
      if ((end - begin) % 2) a[2 * pairs] = torque(mix64(x) >> 40);
    });
  }

  // actions[i] = uniform index in [0, num_actions) at step t, for i < n, by
  // Lemire's multiply-shift of 32 random bits (bias below 2^-32 * num_actions).
  void fill_discrete(std::int32_t* actions, std::size_t n, std::uint64_t t, std::uint32_t num_actions) const {
    const std::uint64_t key = stream_key(seed_, t, kRandomPolicyDomain);
    const auto index = [=](std::uint64_t bits32) { return static_cast<std::int32_t>((bits32 * num_actions) >> 32); };
    for_policy_chunks(n, [=](std::size_t begin, std::size_t end) {  // begin is even
      const std::size_t pairs = (end - begin) / 2;
      std::int32_t* a = actions + begin;
      std::uint64_t x = key + (begin / 2 + 1) * kGoldenGamma;  // random_bits(key, j) = mix64(x)
#pragma omp simd linear(x : kGoldenGamma)
      for (std::size_t j = 0; j < pairs; ++j) {
        const std::uint64_t bits = mix64(x);
        a[2 * j] = index(bits >> 32);
        a[2 * j + 1] = index(bits & 0xFFFFFFFF);
        x += kGoldenGamma;
      }
      if ((end - begin) % 2) a[2 * pairs] = index(mix64(x) >> 32);
    });
  }

 private:
  std::uint64_t seed_;
};
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#pragma GCC pop_options
#endif

// Column bytes read plus written per env-step on the measured path (see the
// header comment).
inline std::size_t bytes_per_env_step(EnvKind env, Precision precision) {
  const std::size_t r = precision == Precision::Double ? 8 : 4;  // one Real
  const std::size_t step = 4, flags = 2;                         // episode_step, terminated + truncated
  if (env == EnvKind::Pendulum) {
    // read: action, th, thdot, episode_return, episode_step, flags (finish scan),
    //       and on the fast path sin th from obs;
    // write: action (policy), th, thdot, 3 obs, reward, episode_return, episode_step, flags
    const std::size_t read = 4 * r + step + flags + (precision == Precision::Float ? r : 0);
    const std::size_t write = 8 * r + step + flags;
    return read + write;
  }
  // read: int32 action, torque, 4 state, episode_return, episode_step, flags,
  //       and on the fast path sin/cos of both angles from obs;
  // write: int32 action (policy), torque (look-up), 4 state, 6 obs, reward, episode_return,
  //        episode_step, flags
  const std::size_t action = 4;
  const std::size_t read = action + 6 * r + step + flags + (precision == Precision::Float ? 4 * r : 0);
  const std::size_t write = action + 13 * r + step + flags;
  return read + write;
}

// One batch driven by the random policy: step() advances it by one env-step.
class EnvRunner {
 public:
  virtual ~EnvRunner() = default;
  // Fills the action column from the policy, then steps the batch once.
  virtual void step() = 0;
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
    const auto num_actions = static_cast<std::uint32_t>(batch_.action_space().num_actions());
    policy_.fill_discrete(actions_.data(), batch_.size(), t_++, num_actions);
    batch_.step(actions_.data());
  }

 private:
  AcrobotBatch<Real> batch_;
  RandomPolicy policy_;
  Column<std::int32_t> actions_;  // [n]
  std::uint64_t t_ = 0;
};

}  // namespace detail

// A runner for (env, precision) with n envs under `seed`.
inline std::unique_ptr<EnvRunner> make_env_runner(EnvKind env, Precision precision, std::size_t n, std::uint64_t seed) {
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
      for (std::size_t n : {std::size_t{1}, std::size_t{16}, std::size_t{256}, std::size_t{4096}, std::size_t{65536},
                            std::size_t{1048576}})
        for (int threads : {1, 2}) grid.push_back({env, precision, n, threads});
  return grid;
}

// Prints one line per result (env, precision, batch, threads, median and
// range of env-steps/s, bytes per env-step, implied GB/s) under a header
// naming the memcpy rate.
inline void print_env_bench_table(std::ostream& os, const std::vector<EnvBenchResult>& results, double memcpy_gbs) {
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
