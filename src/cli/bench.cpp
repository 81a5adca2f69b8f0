// qshape bench nn|envs|potential|train [--json FILE]; the JSON records the build (kernels/build_info.hpp)
#include <cstdio>
#include <fstream>
#include <stdexcept>

#include <iostream>

#include "commands.hpp"
#include "conventions.hpp"
#include "qshape/bench/env_benchmark.hpp"
#include "qshape/bench/potential_benchmark.hpp"
#include "qshape/bench/nn_bench.hpp"
#include "qshape/bench/train_bench.hpp"
#include "qshape/kernels/build_info.hpp"
#include "qshape/kernels/kernel_target.hpp"
#include "qshape/kernels/fma_peak.hpp"

namespace qshape::cli {

namespace {

// Opens `path` for a JSON report, failing before the benchmark runs.
std::ofstream open_json(const std::string& path) {
  std::ofstream out(path);
  if (!out) throw std::runtime_error("cannot write JSON report '" + path + "'");
  return out;
}

void run_bench_nn(const std::string& json, const std::string& kernel_target) {
  std::ofstream out;
  if (!json.empty()) out = open_json(json);
  std::fprintf(stderr, "bench nn: timing the FMA peak, a large GEMM and DQN, TD3, DDPG updates (single thread, "
                       "thread CPU time)...\n");
  const auto peaks = kernels::fma_peak_per_target();  // before the hold: the peaks of every target
  if (!kernel_target.empty()) kernels::hold_kernel_target(kernel_target);
  const std::string target = kernels::kernel_target();
  const auto results = run_nn_bench();
  const double gemm = results.front().gflops;
  // The limit of the target the layers ran at (the best, the first, unless held).
  double peak = peaks.empty() ? kernels::fma_peak_gflops() : peaks.front().second;
  for (const auto& [name, gflops] : peaks)
    if (name == target) peak = gflops;
  std::printf("kernels: %s\nFMA peak (one thread, register-only loop), GFLOP/s:", build_info().kernel_target.c_str());
  for (const auto& [name, gflops] : peaks) std::printf(" %s %.1f", name.c_str(), gflops);
  std::printf("\n%-52s %14s %10s %9s %9s\n", "case", "us/update", "GFLOP/s", "of peak", "of GEMM");
  for (const auto& r : results)
    std::printf("%-52s %14.1f %10.1f %8.0f%% %8.0f%%\n", r.name.c_str(), r.microseconds_per_update, r.gflops,
                100.0 * r.gflops / peak, 100.0 * r.gflops / gemm);
  if (!json.empty()) {
    out << "{\n  \"benchmark\": \"nn\",\n  \"build\": " << build_info_json() << ",\n  \"kernel_target\": \"" << target
        << "\",\n  \"fma_peak_gflops\": " << peak
        << ",\n  \"fma_peak_per_target\": {";
    for (std::size_t i = 0; i < peaks.size(); ++i)
      out << (i ? ", " : "") << "\"" << peaks[i].first << "\": " << peaks[i].second;
    out << "},\n  \"results\": [\n";
    for (std::size_t i = 0; i < results.size(); ++i) {
      const auto& r = results[i];
      out << "    {\"name\": \"" << r.name << "\", \"microseconds_per_update\": " << r.microseconds_per_update
          << ", \"gflops\": " << r.gflops << ", \"gemm_gflops\": " << r.gemm_gflops
          << ", \"share_of_fma_peak\": " << r.gflops / peak << "}" << (i + 1 < results.size() ? "," : "") << "\n";
    }
    out << "  ]\n}\n";
  }
}

void run_bench_envs(const std::string& json, int repetitions, const std::string& kernel_target) {
  if (!kernel_target.empty()) kernels::hold_kernel_target(kernel_target);
  std::ofstream out;
  if (!json.empty()) out = open_json(json);
  const std::string target = kernels::kernel_target();
  std::fprintf(stderr, "bench envs: float steps on Highway target %s\n", target.c_str());
  const double memcpy_gbs = bench::memcpy_gb_per_second();
  std::vector<bench::EnvBenchResult> results;
  bench::EnvBenchOptions options;
  options.repetitions = repetitions;
  const auto grid = bench::standard_env_bench_grid();
  for (const auto& config : grid) {
    std::fprintf(stderr, "bench envs: %zu/%zu %s %s batch %zu threads %d\n", results.size() + 1, grid.size(),
                 bench::to_string(config.env), bench::to_string(config.precision), config.num_envs, config.threads);
    results.push_back(bench::run_env_benchmark(config, options));
  }
  bench::print_env_bench_table(std::cout, results, memcpy_gbs);
  if (!json.empty()) {
    out << "{\n  \"benchmark\": \"envs\",\n  \"build\": " << build_info_json() << ",\n  \"kernel_target\": \""
        << target << "\",\n  \"memcpy_gb_per_second\": " << memcpy_gbs << ",\n  \"results\": [\n";
    for (std::size_t i = 0; i < results.size(); ++i) {
      const auto& r = results[i];
      out << "    {\"env\": \"" << bench::to_string(r.config.env) << "\", \"precision\": \""
          << bench::to_string(r.config.precision) << "\", \"batch\": " << r.config.num_envs
          << ", \"threads\": " << r.config.threads << ", \"median_steps_per_second\": " << r.median_steps_per_second
          << ", \"min_steps_per_second\": " << r.min_steps_per_second
          << ", \"max_steps_per_second\": " << r.max_steps_per_second
          << ", \"bytes_per_env_step\": " << r.bytes_per_env_step << "}" << (i + 1 < results.size() ? "," : "")
          << "\n";
    }
    out << "  ]\n}\n";
  }
}

void run_bench_potential(const std::string& json) {
  std::ofstream out;
  if (!json.empty()) out = open_json(json);
  std::fprintf(stderr, "bench potential: both forms over |Z| x d x batch, next to GEMM and memcpy...\n");
  const auto report = bench::run_potential_benchmark();
  bench::print_potential_bench_table(std::cout, report);
  if (!json.empty()) bench::write_potential_bench_json(out, report);
}

void run_bench_train(const std::string& json, int repetitions) {
  std::ofstream out;
  if (!json.empty()) out = open_json(json);
  std::fprintf(stderr, "bench train: whole training loops with and without shaping (single thread, CPU time, "
                       "median of %d)...\n", repetitions);
  const auto results = run_train_bench(repetitions);
  std::printf("%-36s %8s %8s %12s %12s %14s %14s %9s\n", "case", "steps", "updates", "scratch s", "shaping s",
              "scratch upd/s", "shaping upd/s", "cost");
  for (const auto& r : results)
    std::printf("%-36s %8lld %8lld %12.3f %12.3f %14.0f %14.0f %8.1f%%\n", r.name.c_str(), r.steps, r.updates,
                r.plain_seconds, r.shaped_seconds, r.plain_updates_per_second, r.shaped_updates_per_second,
                100.0 * r.shaping_cost());
  if (!json.empty()) {
    out << "{\n  \"benchmark\": \"train\",\n  \"build\": " << build_info_json() << ",\n  \"repetitions\": "
        << repetitions << ",\n  \"results\": [\n";
    for (std::size_t i = 0; i < results.size(); ++i) {
      const auto& r = results[i];
      out << "    {\"name\": \"" << r.name << "\", \"steps\": " << r.steps << ", \"updates\": " << r.updates
          << ", \"scratch_seconds\": " << r.plain_seconds << ", \"shaping_seconds\": " << r.shaped_seconds
          << ", \"shaping_cost\": " << r.shaping_cost() << "}" << (i + 1 < results.size() ? "," : "") << "\n";
    }
    out << "  ]\n}\n";
  }
}

}  // namespace

void add_bench_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("bench", "Throughput benchmarks measured against this machine's limits");
  cmd->require_subcommand(1);
  auto json = std::make_shared<std::string>();

  auto* nn = cmd->add_subcommand("nn", "DQN, TD3 and DDPG update cost next to a large single-thread GEMM");
  nn->add_option("--json", *json, "also write the results as JSON");
  auto nn_target = std::make_shared<std::string>();
  nn->add_option("--kernel-target", *nn_target,
                 "run the float dense layers and Adam at this Highway target (AVX3_DL, AVX3, AVX2, SSE4, ...) "
                 "instead of the best one the CPU supports: the code of other machines");
  nn->callback([json, nn_target] { run_bench_nn(*json, *nn_target); });

  auto repetitions = std::make_shared<int>(5);
  auto* envs = cmd->add_subcommand("envs", "Env-steps/s of both environments and precisions, random actions and "
                                           "resets included, next to memcpy bandwidth");
  envs->add_option("--json", *json, "also write the results as JSON");
  envs->add_option("--repetitions", *repetitions, "timed repetitions per configuration (median reported)")
      ->transform(integer_in(1, 1000))
      ->capture_default_str();
  auto kernel_target = std::make_shared<std::string>();
  envs->add_option("--kernel-target", *kernel_target,
                   "run the float steps at this Highway target (AVX3_DL, AVX3, AVX2, SSE4, ...) instead of the best "
                   "one the CPU supports: the code of other machines");
  envs->callback([json, repetitions, kernel_target] { run_bench_envs(*json, *repetitions, *kernel_target); });

  auto* potential = cmd->add_subcommand("potential", "Queries/s of the explicit and folded potential, next to a "
                                                     "large GEMM and memcpy bandwidth");
  potential->add_option("--json", *json, "also write the results as JSON");
  potential->callback([json] { run_bench_potential(*json); });

  auto train_repetitions = std::make_shared<int>(3);
  auto* train = cmd->add_subcommand("train", "Updates/s of whole training loops with and without reward shaping");
  train->add_option("--json", *json, "also write the results as JSON");
  train->add_option("--repetitions", *train_repetitions, "timed runs per case and method (median reported)")
      ->transform(integer_in(1, 100))
      ->capture_default_str();
  train->callback([json, train_repetitions] { run_bench_train(*json, *train_repetitions); });
}

}  // namespace qshape::cli
