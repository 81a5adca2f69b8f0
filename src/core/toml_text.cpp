#include "qshape/core/toml_text.hpp"

#include <string>

namespace qshape {

namespace {

bool is_key_start(char c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-' ||
         c == '"' || c == '\'';
}

bool is_blank(char c) { return c == ' ' || c == '\t'; }

bool is_ascii(char c) { return static_cast<unsigned char>(c) < 0x80; }

// Scans TOML text as toml++ tokenises it: comments, the four kinds of
// strings, brackets (for telling table headers from arrays) and lines.
class Scanner {
 public:
  explicit Scanner(std::string_view text) : text_(text) {
    if (starts_with("\xEF\xBB\xBF")) i_ = 3;  // a UTF-8 byte order mark, which toml++ skips
  }

  std::optional<TomlHazard> run() {
    while (i_ < text_.size()) {
      const char c = text_[i_];
      if (c == '\n') {
        newline();
      } else if (c == '#') {
        while (i_ < text_.size() && text_[i_] != '\n') ++i_;
        continue;
      } else if (c == '"' || c == '\'') {
        if (auto hazard = string(c)) return hazard;
        line_start_ = false;
        value_expected_ = false;
        continue;
      } else if (c == '}' && value_expected_) {
        return hazard("a '}' where an array expects a value");
      } else if (c == '[' && line_start_ && open_.empty()) {
        if (auto hazard = table_header()) return hazard;
        continue;
      } else if (c == '[' || c == '{') {
        open_.push_back(c);
        value_expected_ = c == '[';
        line_start_ = false;
      } else if (c == ']' || c == '}') {
        if (!open_.empty()) open_.pop_back();
        value_expected_ = false;
        line_start_ = false;
      } else if (c == ',') {
        value_expected_ = !open_.empty() && open_.back() == '[';
        line_start_ = false;
      } else if (!is_ascii(c)) {
        return hazard("a non-ASCII character outside a string or comment");
      } else if (!is_blank(c) && c != '\r') {
        line_start_ = false;
        value_expected_ = false;
      }
      ++i_;
    }
    return std::nullopt;
  }

 private:
  TomlHazard hazard(const std::string& message) const { return {line_, message}; }

  void newline() {
    ++line_;
    line_start_ = true;
  }

  bool starts_with(std::string_view s) const { return text_.substr(i_, s.size()) == s; }

  // At a '[' that starts a line: "[" or "[[", blanks, then a key.
  std::optional<TomlHazard> table_header() {
    ++i_;
    while (i_ < text_.size() && is_blank(text_[i_])) ++i_;
    if (i_ < text_.size() && text_[i_] == '[') ++i_;
    while (i_ < text_.size() && is_blank(text_[i_])) ++i_;
    if (i_ < text_.size() && !is_key_start(text_[i_]) && text_[i_] != ']')
      return hazard("a table header must start with a key");
    line_start_ = false;
    return std::nullopt;
  }

  // At the opening quote `q` of a string; leaves i_ past its end.
  std::optional<TomlHazard> string(char q) {
    const std::string_view triple = q == '"' ? "\"\"\"" : "'''";
    if (starts_with(triple)) {
      i_ += 3;
      while (i_ < text_.size()) {
        const char c = text_[i_];
        if (starts_with(triple)) {
          i_ += 3;
          for (int extra = 0; extra < 2 && i_ < text_.size() && text_[i_] == q; ++extra) ++i_;
          return std::nullopt;
        }
        if (c == '\n') newline();
        if (c == '\\' && q == '"') {
          // toml++ asks whether the next non-blank character is whitespace.
          const std::size_t after = ++i_;
          while (i_ < text_.size() && (is_blank(text_[i_]) || text_[i_] == '\r' || text_[i_] == '\n')) {
            if (text_[i_] == '\n') newline();
            ++i_;
          }
          if (i_ < text_.size() && !is_ascii(text_[i_]))
            return hazard("a non-ASCII character after a backslash in a multi-line string");
          if (i_ == after && i_ < text_.size()) ++i_;  // the escaped character
          continue;
        }
        ++i_;
      }
      return std::nullopt;
    }
    ++i_;
    while (i_ < text_.size() && text_[i_] != q && text_[i_] != '\n') {
      if (text_[i_] == '\\' && q == '"' && i_ + 1 < text_.size() && text_[i_ + 1] != '\n') ++i_;
      ++i_;
    }
    if (i_ < text_.size() && text_[i_] == q) ++i_;
    return std::nullopt;
  }

  std::string_view text_;
  std::size_t i_ = 0;
  std::uint32_t line_ = 1;
  std::string open_;             // brackets and braces of values open here, innermost last
  bool value_expected_ = false;  // just past an array's '[' or ','
  bool line_start_ = true;  // only blanks so far on this line
};

}  // namespace

std::optional<TomlHazard> find_toml_hazard(std::string_view text) { return Scanner(text).run(); }

}  // namespace qshape
