// Helpers shared by the subcommands.
#include <filesystem>
#include <stdexcept>

#include "commands.hpp"

namespace qshape::cli {

void check_output_path(const std::string& option, const std::string& out) {
  namespace fs = std::filesystem;
  const fs::path path(out);
  const fs::path directory = path.parent_path().empty() ? fs::path(".") : path.parent_path();
  std::error_code error;
  if (!fs::is_directory(directory, error))
    throw std::invalid_argument(option + " '" + out + "': directory '" + directory.string() + "' does not exist");
  if (fs::is_directory(path, error)) throw std::invalid_argument(option + " '" + out + "' is a directory");
}

std::vector<Task> read_user_tasks(const std::vector<std::string>& files) {
  std::vector<Task> tasks;
  for (const auto& file : files) {
    auto more = read_task_file(file);
    tasks.insert(tasks.end(), more.begin(), more.end());
  }
  return tasks;
}

}  // namespace qshape::cli
