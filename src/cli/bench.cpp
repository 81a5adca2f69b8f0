// qshape bench envs [--json FILE]
#include <iostream>

#include "commands.hpp"

namespace qshape::cli {

void add_bench_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("bench", "Throughput benchmarks measured against this machine's limits");
  cmd->require_subcommand(1);
  auto* envs = cmd->add_subcommand("envs", "Env-steps/s of both environments, both precisions");
  envs->callback([] { std::cout << "not yet\n"; });
}

}  // namespace qshape::cli
