// Guards around the files a command writes: no output may be one of its
// inputs, an existing output is kept unless the user forces it, the output's
// directory must be writable before any work, temporaries of dead writers
// are cleaned, and a grid holds an advisory lock on what it writes.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace qshape {

// Throws std::invalid_argument if `out` (given as `option`) is the same file
// as any of `inputs` (same device and inode, whatever the names), so that
// writing it cannot destroy an input. Inputs that do not exist are ignored.
void check_not_an_input(const std::string& option, const std::filesystem::path& out,
                        const std::vector<std::filesystem::path>& inputs);

// Throws std::invalid_argument if `out` exists and `force` is false.
void check_not_existing(const std::string& option, const std::filesystem::path& out, bool force);

// Throws std::invalid_argument unless the directory of `out` exists, is a
// directory this process can create files in, and `out` is not a directory.
void check_writable_output(const std::string& option, const std::filesystem::path& out);

// Removes `<path>.tmp.<pid>` files (AtomicFileWriter's temporaries) whose
// pid is no running process of this machine; returns how many it removed.
int remove_stale_temporaries(const std::filesystem::path& path);
// The same for every `<name>.tmp.<pid>` file of `directory`.
int remove_stale_temporaries_in(const std::filesystem::path& directory);

// An exclusive advisory lock (flock) held for the object's life on the file
// `<target>.lock`, which records the holder's pid and host; the lock file is
// removed on release. A second holder is refused at once with a
// std::runtime_error naming the holder.
class OutputLock {
 public:
  OutputLock() = default;
  // Takes the lock for `target` (a results file or a checkpoint directory).
  explicit OutputLock(const std::filesystem::path& target);
  OutputLock(OutputLock&& other) noexcept;
  OutputLock& operator=(OutputLock&& other) noexcept;
  OutputLock(const OutputLock&) = delete;
  OutputLock& operator=(const OutputLock&) = delete;
  ~OutputLock();

  const std::filesystem::path& path() const { return path_; }

 private:
  void release();
  std::filesystem::path path_;
  int fd_ = -1;
};

// The lock file of `target`: "<target>.lock".
std::filesystem::path lock_path(const std::filesystem::path& target);

}  // namespace qshape
