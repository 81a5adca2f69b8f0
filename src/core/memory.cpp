#include "qshape/core/memory.hpp"

#include <sys/resource.h>

#include <cstdio>
#include <fstream>
#include <stdexcept>

namespace qshape {

namespace {

// The value of the line "<key>: N kB" of a /proc file, in bytes.
std::optional<std::uint64_t> kilobytes_field(const char* path, const std::string& key) {
  std::ifstream in(path);
  const std::string format = key + ": %llu kB";
  unsigned long long kilobytes = 0;
  for (std::string line; std::getline(in, line);)
    if (std::sscanf(line.c_str(), format.c_str(), &kilobytes) == 1) return std::uint64_t{kilobytes} * 1024;
  return std::nullopt;
}

// What the soft limit `resource` leaves above `used` bytes, if it is set.
std::optional<std::uint64_t> left_under(int resource, std::optional<std::uint64_t> used) {
  struct rlimit limit {};
  if (::getrlimit(resource, &limit) != 0 || limit.rlim_cur == RLIM_INFINITY) return std::nullopt;
  const std::uint64_t cap = limit.rlim_cur, now = used.value_or(0);
  return cap > now ? cap - now : 0;
}

std::optional<std::uint64_t> room_cap;

}  // namespace

std::optional<std::uint64_t> memory_available_bytes() { return kilobytes_field("/proc/meminfo", "MemAvailable"); }

std::optional<MemoryRoom> memory_room() {
  std::optional<MemoryRoom> room;
  const auto consider = [&room](std::optional<std::uint64_t> bytes, const char* limit) {
    if (bytes && (!room || *bytes < room->bytes)) room = MemoryRoom{*bytes, limit};
  };
  consider(memory_available_bytes(), "MemAvailable");
  consider(left_under(RLIMIT_AS, kilobytes_field("/proc/self/status", "VmSize")), "RLIMIT_AS (ulimit -v)");
  consider(left_under(RLIMIT_DATA, kilobytes_field("/proc/self/status", "VmData")), "RLIMIT_DATA (ulimit -d)");
  consider(room_cap, "the process's own cap");
  return room;
}

void cap_memory_room(std::uint64_t bytes) { room_cap = bytes; }

std::string gigabytes(std::uint64_t bytes) {
  char text[32];
  std::snprintf(text, sizeof text, "%.2f GB", static_cast<double>(bytes) / 1e9);
  return text;
}

void check_memory(std::uint64_t needed, const std::string& what, const std::string& hint,
                  const std::optional<MemoryRoom>& room) {
  if (room && needed > room->bytes)
    throw std::runtime_error(what + " needs about " + gigabytes(needed) + ", but " + gigabytes(room->bytes) +
                             " are left (" + room->limit + "): " + hint);
}

void check_claimed_bytes(std::uint64_t bytes, const std::string& what) {
  constexpr std::uint64_t kUnchecked = std::uint64_t{64} << 20;
  if (bytes > kUnchecked) check_memory(bytes, what, "the file is damaged, or too large for this machine");
}

}  // namespace qshape
