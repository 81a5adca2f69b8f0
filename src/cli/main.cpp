// qshape: batched simulation and training for transfer RL across action spaces.
#include <csignal>
#include <exception>
#include <iostream>

#include "commands.hpp"
#include "mpi_world.hpp"

int main(int argc, char** argv) {
  // Past a file-size limit (ulimit -f) a write then fails with EFBIG, which
  // is reported, instead of killing the process without a word.
  std::signal(SIGXFSZ, SIG_IGN);
  qshape::cli::restore_default_signals();
  CLI::App app{"qshape: batched simulation and training for transfer RL across action spaces"};
  app.require_subcommand(1);
  qshape::cli::add_verify_golden_command(app);
  qshape::cli::add_bench_command(app);
  qshape::cli::add_train_command(app);
  qshape::cli::add_eval_command(app);
  qshape::cli::add_sample_z_command(app);
  qshape::cli::add_potential_command(app);
  qshape::cli::add_experiment_command(app);
  qshape::cli::add_report_command(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;  // --help; or a usage error
  } catch (const qshape::cli::ExitCode& e) {
    return e.code;
  } catch (const std::exception& e) {
    std::cerr << "qshape: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
