// qshape: batched simulation and training for transfer RL across action spaces.
// Exit statuses: exit_codes.hpp (the table in docs/cli.md).
#include <csignal>
#include <exception>
#include <iostream>

#include "commands.hpp"
#include "conventions.hpp"
#include "exit_codes.hpp"
#include "mpi_world.hpp"
#include "qshape/kernels/build_info.hpp"

int main(int argc, char** argv) {
  using namespace qshape::cli;
  // Past a file-size limit (ulimit -f) a write then fails with EFBIG, which
  // is reported, instead of killing the process without a word.
  std::signal(SIGXFSZ, SIG_IGN);
  restore_default_signals();
  CLI::App app{"qshape: batched simulation and training for transfer RL across action spaces", "qshape"};
  const qshape::BuildInfo& build = qshape::build_info();
  app.set_version_flag("--version", "qshape " + build.version + " (git " + build.git_commit + ")\ncompiler: " +
                                        build.compiler + "\nflags: " + build.compile_flags + "\nkernels: " +
                                        build.kernel_target + " (" + build.isa_features + ")");
  app.require_subcommand(1);
  // Before the subcommands, which copy it.
  app.footer("Exit status: 0 done, 1 error, 2 usage error, 3 some runs of a grid failed, 128 + N stopped by "
             "signal N (docs/cli.md).\n");
  add_verify_golden_command(app);
  add_bench_command(app);
  add_train_command(app);
  add_eval_command(app);
  add_sample_z_command(app);
  add_export_minari_command(app);
  add_potential_command(app);
  add_experiment_command(app);
  add_report_command(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return report_parse_error(app, e, argc, argv);
  } catch (const ExitCode& e) {
    return e.code;
  } catch (const UsageError& e) {
    std::cerr << "qshape: error: " << one_line(e.what()) << "\n";
    return exit_code::kUsage;
  } catch (const std::exception& e) {
    std::cerr << "qshape: error: " << one_line(e.what()) << "\n";
    return exit_code::kError;
  }
  return exit_code::kDone;
}
