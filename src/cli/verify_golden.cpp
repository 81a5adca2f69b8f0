// qshape verify-golden FILE.csv [--precision double|float] [--numpy2]
#include <iostream>
#include <map>
#include <string>

#include "commands.hpp"
#include "qshape/golden.hpp"

namespace qshape::cli {

void add_verify_golden_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("verify-golden",
                                 "Replay a Gymnasium golden CSV (all episodes as one batch) and compare every step");
  auto path = std::make_shared<std::string>();
  auto precision = std::make_shared<GoldenPrecision>(GoldenPrecision::Double);
  auto numpy2 = std::make_shared<bool>(false);
  cmd->add_option("file", *path, "golden CSV file (format: data/reference/README.md)")->required();
  const std::map<std::string, GoldenPrecision> precisions{{"double", GoldenPrecision::Double},
                                                          {"float", GoldenPrecision::Float}};
  cmd->add_option("--precision", *precision,
                  "double: reference kernel, free-running; float: fast kernel, one step at a time")
      ->transform(CLI::CheckedTransformer(precisions, CLI::ignore_case));
  cmd->add_flag("--numpy2", *numpy2, "Pendulum: numpy >= 2 promotion (float32 action terms)");
  cmd->callback([=] {
    const GoldenFile file = read_golden_csv(*path);
    const GoldenReport report = replay_golden(file, *precision, *numpy2);
    std::cout << *path << " " << (*precision == GoldenPrecision::Double ? "double" : "float")
              << (*numpy2 ? " numpy2" : "") << ": " << report.summary() << "\n";
    if (!report.passed()) throw ExitCode{1};
  });
}

}  // namespace qshape::cli
