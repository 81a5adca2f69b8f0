// qshape export-minari Z.h5 --root DIR [--dataset-id ID] [--tasks FILE] [--author NAME] [--author-email EMAIL]
//                      [--code-permalink URL] [--force]
//
// Writes the source trajectories of a Z file as a Minari dataset under DIR
// (docs/hdf5_layout.md, "Minari dataset"); MINARI_DATASETS_PATH=DIR then
// lets minari.load_dataset(ID) open it.
#include <cstdio>
#include <memory>
#include <string>

#include "commands.hpp"
#include "qshape/io/minari_dataset.hpp"
#include "qshape/io/task_file.hpp"

namespace qshape::cli {

namespace {

struct ExportMinariOptions {
  std::string z_file;
  std::string root;
  std::vector<std::string> task_files;
  MinariExport export_options;
};

void run_export_minari(ExportMinariOptions o) {
  o.export_options.user_tasks = read_task_files(o.task_files);
  const MinariDataset d = write_minari_dataset(o.z_file, o.root, o.export_options);
  std::printf("%s: %zu episodes, %lld steps (Minari dataset '%s'; MINARI_DATASETS_PATH=%s)\n", d.directory.c_str(),
              d.episodes, static_cast<long long>(d.steps), d.dataset_id.c_str(), o.root.c_str());
}

}  // namespace

void add_export_minari_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("export-minari", "Write the source trajectories of a Z file as a Minari dataset "
                                                  "(<root>/<dataset id>/data/main_data.hdf5 and metadata.json)");
  auto o = std::make_shared<ExportMinariOptions>();
  cmd->add_option("z_file", o->z_file, "Z file written by qshape sample-z")->required()->check(CLI::ExistingFile);
  cmd->add_option("--root", o->root, "Minari datasets root (MINARI_DATASETS_PATH); created if missing")->required();
  cmd->add_option("--dataset-id", o->export_options.dataset_id,
                  "[namespace/...]name-v<version> (default: the Z file's, qshape/<source task>-<algo>-z-v0)");
  cmd->add_option("--tasks", o->task_files, "TOML file of user-defined tasks, for a Z of such a source (repeatable)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--author", o->export_options.author, "the dataset's author (default: none)");
  cmd->add_option("--author-email", o->export_options.author_email, "the author's email (default: none)");
  cmd->add_option("--code-permalink", o->export_options.code_permalink, "link to the code that made it (default: none)");
  cmd->add_flag("--force", o->export_options.force, "replace the files of an existing dataset");
  cmd->callback([o] { run_export_minari(*o); });
}

}  // namespace qshape::cli
