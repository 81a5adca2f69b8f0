// Google Benchmark for the environment batches: env-steps/s of Pendulum and
// Acrobot in double (reference kernel) and float (fast kernel), batch sizes 1
// to 2^20, 1 and 2 threads, through the real step() with the random policy
// and auto-resets of bench/env_benchmark.hpp; beside it the memcpy rate of
// 256 MiB, so that env_GB_per_s (env-steps/s x bytes_per_env_step) can be
// read against the memory bandwidth. Wall-clock rates, medians over 5
// repetitions by default; run with
//   bench_envs --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <cstring>
#include <string>
#include <vector>

#include "qshape/bench/env_benchmark.hpp"

namespace {

using qshape::bench::EnvKind;
using qshape::bench::Precision;

// Arguments: env (0 Pendulum, 1 Acrobot), precision (0 double, 1 float),
// batch size, threads. Counters: env_steps_per_s, bytes_per_env_step,
// env_GB_per_s.
void BM_EnvStep(benchmark::State& state) {
  const auto env = state.range(0) == 0 ? EnvKind::Pendulum : EnvKind::Acrobot;
  const auto precision = state.range(1) == 0 ? Precision::Double : Precision::Float;
  const auto n = static_cast<std::size_t>(state.range(2));
  const qshape::bench::ThreadCountGuard threads(static_cast<int>(state.range(3)));
  const auto runner = qshape::bench::make_env_runner(env, precision, n, 0);
  for (auto _ : state) runner->step();
  const auto env_steps = static_cast<double>(state.iterations()) * static_cast<double>(n);
  const auto bytes = static_cast<double>(qshape::bench::bytes_per_env_step(env, precision));
  state.counters["env_steps_per_s"] = benchmark::Counter(env_steps, benchmark::Counter::kIsRate);
  state.counters["bytes_per_env_step"] = bytes;
  state.counters["env_GB_per_s"] = benchmark::Counter(env_steps * bytes * 1e-9, benchmark::Counter::kIsRate);
  state.SetLabel(std::string(qshape::bench::to_string(env)) + " " + qshape::bench::to_string(precision));
}
BENCHMARK(BM_EnvStep)
    ->ArgNames({"env", "float", "batch", "threads"})
    ->ArgsProduct({{0, 1}, {0, 1}, {1, 16, 256, 4096, 65536, 1048576}, {1, 2}})
    ->UseRealTime()
    ->MinWarmUpTime(0.02)
    ->MinTime(0.1)
    ->Repetitions(5)
    ->Unit(benchmark::kMicrosecond);

// memcpy of 256 MiB on one thread: copy_GB_per_s counts bytes copied,
// traffic_GB_per_s bytes read + written (10^9 bytes per GB).
void BM_Memcpy(benchmark::State& state) {
  const auto bytes = static_cast<std::size_t>(state.range(0));
  std::vector<char> src(bytes, 1), dst(bytes, 0);
  std::memcpy(dst.data(), src.data(), bytes);  // faults both buffers in before timing
  for (auto _ : state) {
    std::memcpy(dst.data(), src.data(), bytes);
    benchmark::DoNotOptimize(dst.data());
    benchmark::ClobberMemory();
  }
  const auto copied = static_cast<double>(state.iterations()) * static_cast<double>(bytes);
  state.counters["copy_GB_per_s"] = benchmark::Counter(copied * 1e-9, benchmark::Counter::kIsRate);
  state.counters["traffic_GB_per_s"] = benchmark::Counter(2 * copied * 1e-9, benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Memcpy)->Arg(256 << 20)->UseRealTime()->Repetitions(5)->Unit(benchmark::kMillisecond);

}  // namespace
