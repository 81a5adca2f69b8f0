// What the libFuzzer targets share: the input as text, or as a file for the
// readers that take a path (HDF5 reads files; it is not instrumented).
#pragma once

#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <exception>
#include <filesystem>
#include <fstream>
#include <string>

#include "qshape/core/memory.hpp"

// Readers refuse sizes claimed beyond 1 GB, below the allocation limit
// libFuzzer aborts at (-rss_limit_mb=2048 in tools/fuzz.sh).
extern "C" int LLVMFuzzerInitialize(int*, char***) {
  qshape::cap_memory_room(std::uint64_t{1} << 30);
  return 0;
}

namespace qshape::fuzz {

inline std::string text_of(const std::uint8_t* data, std::size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

// Writes the input to this process's temporary file (in /dev/shm where it exists) and returns its path.
inline std::string file_of(const std::uint8_t* data, std::size_t size) {
  static const std::string path = [] {
    const std::filesystem::path dir = std::filesystem::is_directory("/dev/shm") ? "/dev/shm"
                                                                                 : std::filesystem::temp_directory_path();
    return (dir / ("qshape_fuzz_" + std::to_string(::getpid()))).string();
  }();
  std::ofstream(path, std::ios::binary | std::ios::trunc).write(reinterpret_cast<const char*>(data),
                                                                static_cast<std::streamsize>(size));
  return path;
}

// Runs `read`; a reader may refuse its input by throwing, never otherwise.
template <class Read>
void refuse_or_read(Read read) {
  try {
    read();
  } catch (const std::exception&) {
  }
}

}  // namespace qshape::fuzz
