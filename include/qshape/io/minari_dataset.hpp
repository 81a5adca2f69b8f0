// A Z file's source trajectories as a Minari dataset, in Minari 0.5's local
// layout: <root>/<dataset_id>/data/main_data.hdf5, whose root holds nothing
// but the groups episode_0 .. episode_<n-1>, and
// <root>/<dataset_id>/data/metadata.json (docs/hdf5_layout.md, "Minari
// dataset"). Z's embeddings and values stay in the Z file.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "qshape/envs/task.hpp"

namespace qshape {

struct MinariExport {
  std::string dataset_id;      // "" : the Z file's dataset_id
  std::string author;          // "" : unknown (an empty list)
  std::string author_email;    // "" : unknown (an empty list)
  std::string code_permalink;  // "" : unknown
  std::vector<Task> user_tasks;  // where the Z file's source task is found if it is not built in
  bool force = false;            // replace the files of an existing dataset
};

// Throws std::invalid_argument unless `id` is a Minari dataset id:
// "[namespace/...]name-v<version>", each part of letters, digits, '_', '-' and '.', none "." or "..".
void check_minari_dataset_id(const std::string& id);

// What write_minari_dataset wrote.
struct MinariDataset {
  std::filesystem::path directory;  // <root>/<dataset_id>
  std::string dataset_id;
  std::size_t episodes = 0;
  std::int64_t steps = 0;
};

// Writes the dataset of the Z file `z_file` under `root` (created if
// missing). Throws
// std::invalid_argument for a bad id, a source task it cannot find or whose
// actions differ from the file's, and existing files without `force`;
// std::runtime_error naming the file on I/O errors or a malformed Z file.
MinariDataset write_minari_dataset(const std::string& z_file, const std::filesystem::path& root,
                                   const MinariExport& options);

}  // namespace qshape
