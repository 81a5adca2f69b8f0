// Small text helpers for messages.
#pragma once

#include <string>
#include <vector>

namespace qshape {

// "a, b, c".
inline std::string joined(const std::vector<std::string>& names) {
  std::string s;
  for (const auto& name : names) s += (s.empty() ? "" : ", ") + name;
  return s;
}

}  // namespace qshape
