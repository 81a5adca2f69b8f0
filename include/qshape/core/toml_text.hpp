// A check of TOML text before toml++ parses it: on some malformed text
// Debian's toml++ 3.3 reaches undefined behaviour (an unreachable branch, a
// violated assumption) instead of reporting a parse error. Every reader of
// TOML (settings, task and grid files) runs this check first.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace qshape {

struct TomlHazard {
  std::uint32_t line = 0;  // 1-based
  std::string message;     // what is wrong, without the line
};

// The first place of `text` toml++ 3.3 cannot parse safely: a non-ASCII
// character outside strings and comments (never valid TOML), a table header
// that does not start with a key, a '}' where an array expects a value, or a
// non-ASCII character after a backslash of a multi-line basic string
// (whitespace between them allowed).
std::optional<TomlHazard> find_toml_hazard(std::string_view text);

}  // namespace qshape
