// Subcommands of the `qshape` program. Each add_* registers its options and
// its handler on the parent app; a handler reports failure by throwing.
#pragma once

#include <CLI/CLI.hpp>

namespace qshape::cli {

// Thrown by a handler that has already printed its outcome and must only
// set the exit code (for example a failed verification).
struct ExitCode {
  int code;
};

void add_verify_golden_command(CLI::App& app);
void add_bench_command(CLI::App& app);
void add_train_command(CLI::App& app);
void add_eval_command(CLI::App& app);
void add_sample_z_command(CLI::App& app);
void add_potential_command(CLI::App& app);
void add_experiment_command(CLI::App& app);

}  // namespace qshape::cli
