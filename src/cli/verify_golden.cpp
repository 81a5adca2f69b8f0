// qshape verify-golden FILE.csv [--precision double|float] [--numpy2]
#include <iostream>
#include <string>

#include "commands.hpp"
#include "conventions.hpp"
#include "exit_codes.hpp"
#include "qshape/envs/golden.hpp"

namespace qshape::cli {

void add_verify_golden_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("verify-golden",
                                 "Replay a Gymnasium golden CSV (all episodes as one batch) and compare every step");
  auto path = std::make_shared<std::string>();
  auto precision = std::make_shared<std::string>("double");
  auto numpy2 = std::make_shared<bool>(false);
  cmd->add_option("file", *path, "golden CSV file (format: data/reference/README.md)")->required();
  cmd->add_option("--precision", *precision,
                  "double: reference kernel, free-running; float: fast kernel, one step at a time")
      ->check(one_of("precision", {"double", "float"}))
      ->type_name("double|float")
      ->capture_default_str();
  cmd->add_flag("--numpy2", *numpy2, "Pendulum: numpy >= 2 promotion (float32 action terms)");
  cmd->callback([=] {
    const GoldenFile file = read_golden_csv(*path);
    const GoldenPrecision kind = *precision == "double" ? GoldenPrecision::Double : GoldenPrecision::Float;
    const GoldenReport report = replay_golden(file, kind, *numpy2);
    std::cout << *path << " " << *precision
              << (*numpy2 ? " numpy2" : "") << ": " << report.summary() << "\n";
    if (!report.passed()) throw ExitCode{exit_code::kError};
  });
}

}  // namespace qshape::cli
