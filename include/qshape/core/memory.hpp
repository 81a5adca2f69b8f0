// How much memory a command may still take, for checks made before it
// allocates: what the kernel reports available and what the process's limits
// (ulimit -v, ulimit -d) leave.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace qshape {

// Bytes the kernel reports as available (MemAvailable in /proc/meminfo), if readable.
std::optional<std::uint64_t> memory_available_bytes();

// The memory left to this process and the limit that sets it.
struct MemoryRoom {
  std::uint64_t bytes = 0;
  std::string limit;  // "MemAvailable", "RLIMIT_AS (ulimit -v)" or "RLIMIT_DATA (ulimit -d)"
};

// The least of MemAvailable and of what RLIMIT_AS and RLIMIT_DATA leave above
// the process's address space and data now (VmSize, VmData); nullopt if none is known.
std::optional<MemoryRoom> memory_room();

// Caps what memory_room() reports at `bytes` from now on (a fuzzing
// harness's allocation limit, so that readers refuse what it would abort on).
void cap_memory_room(std::uint64_t bytes);

// "1.23 GB", decimal units.
std::string gigabytes(std::uint64_t bytes);

// Throws std::runtime_error "<what> needs about X GB, but Y GB are left
// (<limit>): <hint>" if `needed` exceeds `room` (no check when room is unknown).
void check_memory(std::uint64_t needed, const std::string& what, const std::string& hint,
                  const std::optional<MemoryRoom>& room = memory_room());

// Throws as check_memory does if `bytes`, a size an input file claims (a
// dataset's shape, a replay buffer's capacity), exceeds the memory left, so
// that a small damaged file cannot make a reader allocate gigabytes. Claims
// up to 64 MB pass unchecked.
void check_claimed_bytes(std::uint64_t bytes, const std::string& what);

}  // namespace qshape
