// Subcommands of the `qshape` program. Each add_* registers its options and
// its handler on the parent app; a handler reports failure by throwing.
#pragma once

#include <CLI/CLI.hpp>

#include <string>
#include <vector>

#include "qshape/envs/task.hpp"
#include "qshape/io/task_file.hpp"

namespace qshape::cli {

// Thrown by a handler that has already printed its outcome and must only
// set the exit code (for example a failed verification).
struct ExitCode {
  int code;
};

// Fails before any work, not after it, if `out` (the value of `option`)
// cannot be written: its directory must exist and take new files, and it
// must not be a directory.
void check_output_path(const std::string& option, const std::string& out);
// check_output_path, and `out` must be none of `inputs` (same device and
// inode) and must not exist unless `force`; then removes the temporaries of
// earlier writers of `out` that run no more.
void check_output(const std::string& option, const std::string& out, const std::vector<std::string>& inputs,
                  bool force);

void add_verify_golden_command(CLI::App& app);
void add_bench_command(CLI::App& app);
void add_train_command(CLI::App& app);
void add_eval_command(CLI::App& app);
void add_sample_z_command(CLI::App& app);
void add_export_minari_command(CLI::App& app);
void add_potential_command(CLI::App& app);
void add_experiment_command(CLI::App& app);
void add_report_command(CLI::App& app);

}  // namespace qshape::cli
