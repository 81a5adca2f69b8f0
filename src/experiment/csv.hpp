// CSV files of the report and the tidy tables: RFC 4180 quoting, numbers in
// shortest round-trip form.
#pragma once

#include <charconv>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace qshape::csv {

// A field as CSV text: quoted (quotes doubled) if it holds a comma, quote or line break.
inline std::string field(const std::string& text) {
  if (text.find_first_of(",\"\n\r") == std::string::npos) return text;
  std::string quoted = "\"";
  for (char ch : text) quoted += ch == '"' ? std::string("\"\"") : std::string(1, ch);
  return quoted + "\"";
}

// Shortest text that reads back as the same double; empty for NaN.
inline std::string number(double v) {
  if (std::isnan(v)) return "";
  char text[64];
  const auto end = std::to_chars(text, text + sizeof text, v).ptr;
  return std::string(text, end);
}

// As number(), with ".0" added to integral values, so that readers that infer
// types (pandas) read a real: "3.0", "-0.5", "1e+20", "inf".
inline std::string real(double v) {
  std::string text = number(v);
  if (!text.empty() && text.find_first_of(".eEn") == std::string::npos) text += ".0";
  return text;
}

// A CSV file being written, one row at a time.
class File {
 public:
  explicit File(std::filesystem::path path) : path_(std::move(path)), out_(path_) {
    if (!out_) throw std::runtime_error("cannot write " + path_.string() + ": " + std::strerror(errno));
  }
  void row(const std::vector<std::string>& fields) {
    for (std::size_t i = 0; i < fields.size(); ++i) out_ << (i ? "," : "") << field(fields[i]);
    out_ << "\n";
  }
  void close() {
    out_.close();
    if (!out_) throw std::runtime_error("cannot write " + path_.string() + ": write failed");
  }

 private:
  std::filesystem::path path_;
  std::ofstream out_;
};

}  // namespace qshape::csv
