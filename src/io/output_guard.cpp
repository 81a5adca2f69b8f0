#include "qshape/io/output_guard.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cstring>
#include <stdexcept>
#include <system_error>
#include <utility>

namespace qshape {

namespace fs = std::filesystem;

namespace {

fs::path directory_of(const fs::path& path) { return path.parent_path().empty() ? fs::path(".") : path.parent_path(); }

std::string host_name() {
  char name[256] = {};
  if (::gethostname(name, sizeof name - 1) != 0) return "unknown host";
  return name;
}

// True unless `pid` is certainly no running process of this machine.
bool may_be_running(long pid) {
  if (pid <= 0) return true;
  return ::kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH;
}

}  // namespace

void check_not_an_input(const std::string& option, const fs::path& out, const std::vector<fs::path>& inputs) {
  struct stat written {};
  if (::stat(out.c_str(), &written) != 0) return;  // a new file is no input
  for (const auto& input : inputs) {
    struct stat read {};
    if (input.empty() || ::stat(input.c_str(), &read) != 0) continue;
    if (read.st_dev == written.st_dev && read.st_ino == written.st_ino)
      throw std::invalid_argument(option + " '" + out.string() + "' is the input file '" + input.string() +
                                  "'; writing it would destroy that input: choose another output");
  }
}

void check_not_existing(const std::string& option, const fs::path& out, bool force) {
  std::error_code error;
  if (!force && fs::exists(fs::symlink_status(out, error)))
    throw std::invalid_argument(option + " '" + out.string() + "' exists; pass --force to replace it");
}

void check_writable_output(const std::string& option, const fs::path& out) {
  const fs::path directory = directory_of(out);
  std::error_code error;
  if (!fs::is_directory(directory, error))
    throw std::invalid_argument(option + " '" + out.string() + "': directory '" + directory.string() +
                                "' does not exist");
  if (fs::is_directory(out, error)) throw std::invalid_argument(option + " '" + out.string() + "' is a directory");
  // A real file, not access(2): that says yes to root on a read-only filesystem.
  const fs::path probe = directory / (".qshape-probe." + std::to_string(::getpid()));
  const int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
  if (fd < 0) {
    const int saved = errno;
    throw std::invalid_argument(option + " '" + out.string() + "': cannot create files in directory '" +
                                directory.string() + "': " + std::strerror(saved));
  }
  ::close(fd);
  ::unlink(probe.c_str());
}

namespace {

// Removes the files of `directory` named "<x>.tmp.<pid>" whose pid runs no
// more, for the names x that `matches`.
template <class Matches>
int remove_dead_writers_temporaries(const fs::path& directory, Matches matches) {
  constexpr std::string_view infix = ".tmp.";
  std::error_code error;
  std::vector<fs::path> stale;
  for (fs::directory_iterator it(directory, error), end; !error && it != end; it.increment(error)) {
    const std::string name = it->path().filename().string();
    const auto at = name.rfind(infix);
    if (at == std::string::npos || !matches(std::string_view(name).substr(0, at))) continue;
    long pid = 0;
    const char* first = name.data() + at + infix.size();
    const char* last = name.data() + name.size();
    const auto [end_of_number, ec] = std::from_chars(first, last, pid);
    if (ec != std::errc{} || end_of_number != last || pid == ::getpid() || may_be_running(pid)) continue;
    stale.push_back(it->path());
  }
  int removed = 0;
  for (const auto& file : stale) removed += fs::remove(file, error) ? 1 : 0;
  return removed;
}

}  // namespace

int remove_stale_temporaries(const fs::path& path) {
  const std::string target = path.filename().string();
  return remove_dead_writers_temporaries(directory_of(path), [&](std::string_view x) { return x == target; });
}

int remove_stale_temporaries_in(const fs::path& directory) {
  return remove_dead_writers_temporaries(directory, [](std::string_view) { return true; });
}

fs::path lock_path(const fs::path& target) {
  fs::path lock = target;
  while (!lock.empty() && !lock.has_filename()) lock = lock.parent_path();  // "dir/" -> "dir"
  lock += ".lock";
  return lock;
}

OutputLock::OutputLock(const fs::path& target) : path_(lock_path(target)) {
  // A holder removes the lock file as it releases it; a lock taken on a file
  // that was removed meanwhile is no lock, so check and retry.
  for (int attempt = 0; attempt < 100; ++attempt) {
    fd_ = ::open(path_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd_ < 0) {
      const int saved = errno;
      throw std::runtime_error("cannot create lock file '" + path_.string() + "': " + std::strerror(saved));
    }
    if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
      const int saved = errno;
      char text[512] = {};
      const ssize_t got = ::pread(fd_, text, sizeof text - 1, 0);
      ::close(fd_);
      fd_ = -1;
      if (saved != EWOULDBLOCK)
        throw std::runtime_error("cannot lock '" + path_.string() + "': " + std::strerror(saved));
      std::string holder = got > 0 ? std::string(text, static_cast<std::size_t>(got)) : "";
      while (!holder.empty() && (holder.back() == '\n' || holder.back() == ' ')) holder.pop_back();
      throw std::runtime_error("'" + target.string() + "' is in use by another qshape process (" +
                               (holder.empty() ? "pid unknown" : holder) + "; lock file '" + path_.string() +
                               "'): wait for it to finish, or write elsewhere");
    }
    struct stat held {}, named {};
    if (::fstat(fd_, &held) == 0 && ::stat(path_.c_str(), &named) == 0 && held.st_ino == named.st_ino &&
        held.st_dev == named.st_dev) {
      const std::string me = "pid " + std::to_string(::getpid()) + " on host " + host_name() + "\n";
      const bool named = ::ftruncate(fd_, 0) == 0 && ::pwrite(fd_, me.data(), me.size(), 0) > 0;
      (void)named;  // unnamed, the lock holds all the same
      return;
    }
    ::close(fd_);
    fd_ = -1;
  }
  throw std::runtime_error("cannot lock '" + path_.string() + "': it keeps being replaced");
}

OutputLock::OutputLock(OutputLock&& other) noexcept
    : path_(std::move(other.path_)), fd_(std::exchange(other.fd_, -1)) {}

OutputLock& OutputLock::operator=(OutputLock&& other) noexcept {
  if (this != &other) {
    release();
    path_ = std::move(other.path_);
    fd_ = std::exchange(other.fd_, -1);
  }
  return *this;
}

OutputLock::~OutputLock() { release(); }

void OutputLock::release() {
  if (fd_ < 0) return;
  ::unlink(path_.c_str());  // while still held: a waiter then retries on a new file
  ::close(fd_);
  fd_ = -1;
}

}  // namespace qshape
