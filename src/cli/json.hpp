// A small writer of the JSON that --json prints (schemas: docs/cli.md).
#pragma once

#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <optional>
#include <ostream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <type_traits>
#include <vector>

#include "commands.hpp"

namespace qshape::cli {

class JsonWriter {
 public:
  explicit JsonWriter(std::ostream& out) : out_(out) {}

  JsonWriter& begin_object() { return open('{'); }
  JsonWriter& end_object() { return close('}'); }
  JsonWriter& begin_array() { return open('['); }
  JsonWriter& end_array() { return close(']'); }
  // The key of the next value in an object.
  JsonWriter& key(const std::string& name) {
    separate();
    write_string(name);
    out_ << ": ";
    after_key_ = true;
    return *this;
  }
  JsonWriter& value(const std::string& s) { return separate(), write_string(s), *this; }
  JsonWriter& value(const char* s) { return value(std::string(s)); }
  JsonWriter& value(bool b) { return separate(), out_ << (b ? "true" : "false"), *this; }
  template <class T>
    requires(std::is_integral_v<T> && !std::is_same_v<T, bool>)
  JsonWriter& value(T x) {
    return separate(), out_ << static_cast<long long>(x), *this;
  }
  JsonWriter& value(std::uint64_t x) { return separate(), out_ << x, *this; }
  // Non-finite numbers (NaN: not measured, no threshold) are null.
  JsonWriter& value(double x) {
    separate();
    if (!std::isfinite(x)) return out_ << "null", *this;
    char text[32];  // the shortest text that reads back as x
    const auto end = std::to_chars(text, text + sizeof text, x).ptr;
    out_ << std::string_view(text, static_cast<std::size_t>(end - text));
    return *this;
  }
  JsonWriter& value(const std::optional<double>& x) { return x ? value(*x) : null(); }
  JsonWriter& value(const std::vector<double>& xs) {
    begin_array();
    for (double x : xs) value(x);
    return end_array();
  }
  JsonWriter& null() { return separate(), out_ << "null", *this; }
  template <class T>
  JsonWriter& field(const std::string& name, const T& x) {
    return key(name).value(x);
  }
  // Ends the document with a newline.
  void finish() { out_ << "\n"; }

 private:
  JsonWriter& open(char c) {
    separate();
    out_ << c;
    first_ = true;
    return *this;
  }
  JsonWriter& close(char c) {
    out_ << c;
    first_ = false;
    return *this;
  }
  void separate() {
    if (after_key_) {
      after_key_ = false;
      return;
    }
    if (!first_) out_ << ", ";
    first_ = false;
  }
  void write_string(const std::string& s) {
    out_ << '"';
    for (const char c : s) {
      const auto u = static_cast<unsigned char>(c);
      if (c == '"' || c == '\\') out_ << '\\' << c;
      else if (c == '\n') out_ << "\\n";
      else if (c == '\t') out_ << "\\t";
      else if (u < 0x20) {
        char esc[8];
        std::snprintf(esc, sizeof esc, "\\u%04x", u);
        out_ << esc;
      } else out_ << c;
    }
    out_ << '"';
  }

  std::ostream& out_;
  bool first_ = true;
  bool after_key_ = false;
};

// Where --json FILE writes: stdout for "-", else FILE, checked before any
// work (its directory exists) and written once there is something to write.
class JsonOutput {
 public:
  explicit JsonOutput(std::string path) : path_(std::move(path)) {
    if (active() && !to_stdout()) check_output_path("--json", path_);
  }
  bool active() const { return !path_.empty(); }
  bool to_stdout() const { return path_ == "-"; }  // then the JSON is all that goes to stdout
  std::ostream& stream() {
    if (to_stdout()) return std::cout;
    if (!file_.is_open()) {
      file_.open(path_);
      if (!file_) throw std::runtime_error("--json: cannot write '" + path_ + "'");
    }
    return file_;
  }

 private:
  std::string path_;
  std::ofstream file_;
};

}  // namespace qshape::cli
