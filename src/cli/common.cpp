// Helpers shared by the subcommands.
#include <filesystem>
#include <stdexcept>

#include "commands.hpp"
#include "qshape/io/output_guard.hpp"

namespace qshape::cli {

void check_output_path(const std::string& option, const std::string& out) { check_writable_output(option, out); }

void check_output(const std::string& option, const std::string& out, const std::vector<std::string>& inputs,
                  bool force) {
  check_writable_output(option, out);
  check_not_an_input(option, out, std::vector<std::filesystem::path>(inputs.begin(), inputs.end()));
  check_not_existing(option, out, force);
  remove_stale_temporaries(out);
}

}  // namespace qshape::cli
