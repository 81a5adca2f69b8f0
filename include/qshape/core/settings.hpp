// Typed, bounded settings of an algorithm, filled in layers: the struct's
// defaults, a preset file (data/presets/<algo>/<name>.toml), a user config
// file, then `--set key=value` overrides. Every error names the key, the
// value and where it came from (file:line, or "command line").
#pragma once

#include <cmath>
#include <cstdlib>
#include <cstdint>
#include <functional>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <variant>
#include <vector>

namespace qshape {

// One value read from a TOML file or a `key=value` override.
struct SettingValue {
  std::variant<bool, std::int64_t, double, std::string, std::vector<std::int64_t>> value;
  std::string where;  // "file.toml:12" or "command line"
};

struct SettingEntry {
  std::string key;
  SettingValue value;
};

// Reads a flat TOML file of `key = value` lines (integers, floats, strings,
// booleans, integer arrays); throws std::runtime_error naming the file and
// line of a syntax error or of an unsupported value type.
std::vector<SettingEntry> read_settings_file(const std::string& path);
// Parses "key=value" (value in TOML syntax, bare words taken as strings).
SettingEntry parse_setting_override(const std::string& text);

// The settings of one Config struct: name, type, bounds and documentation
// of every field, in a fixed order (the order of to_toml).
template <class Config>
class SettingsSchema {
 public:
  explicit SettingsSchema(std::string owner) : owner_(std::move(owner)) {}

  // An integer field in [min, max].
  void add(const std::string& key, std::int64_t Config::*member, std::int64_t min, std::int64_t max,
           std::string doc) {
    fields_.push_back({key, std::move(doc),
                       [=, this](Config& c, const SettingValue& v) {
                         const auto* x = std::get_if<std::int64_t>(&v.value);
                         if (!x) fail(key, v, "must be an integer");
                         if (*x < min || *x > max) fail(key, v, "must be in [" + show(min) + ", " + show(max) + "]");
                         c.*member = *x;
                       },
                       [=](const Config& c) { return show(c.*member); }});
  }
  // A real field in [min, max] (integers accepted).
  void add(const std::string& key, double Config::*member, double min, double max, std::string doc) {
    fields_.push_back({key, std::move(doc),
                       [=, this](Config& c, const SettingValue& v) {
                         double x;
                         if (const auto* d = std::get_if<double>(&v.value))
                           x = *d;
                         else if (const auto* i = std::get_if<std::int64_t>(&v.value))
                           x = static_cast<double>(*i);
                         else
                           fail(key, v, out_of_range(v) ? "must be a finite number" : "must be a number");
                         if (!std::isfinite(x)) fail(key, v, "must be a finite number");
                         if (!(x >= min && x <= max)) fail(key, v, "must be in [" + show(min) + ", " + show(max) + "]");
                         c.*member = x;
                       },
                       [=](const Config& c) { return show(c.*member); }});
  }
  // A string field, one of `allowed`.
  void add(const std::string& key, std::string Config::*member, std::vector<std::string> allowed, std::string doc) {
    fields_.push_back({key, std::move(doc),
                       [=, this](Config& c, const SettingValue& v) {
                         const auto* x = std::get_if<std::string>(&v.value);
                         std::string choices;
                         for (const auto& a : allowed) choices += (choices.empty() ? "" : ", ") + a;
                         if (!x) fail(key, v, "must be one of " + choices);
                         bool ok = false;
                         for (const auto& a : allowed) ok |= a == *x;
                         if (!ok) fail(key, v, "must be one of " + choices);
                         c.*member = *x;
                       },
                       [=](const Config& c) { return "\"" + c.*member + "\""; }});
  }
  // A boolean field.
  void add(const std::string& key, bool Config::*member, std::string doc) {
    fields_.push_back({key, std::move(doc),
                       [=, this](Config& c, const SettingValue& v) {
                         const auto* x = std::get_if<bool>(&v.value);
                         if (!x) fail(key, v, "must be true or false");
                         c.*member = *x;
                       },
                       [=](const Config& c) { return std::string(c.*member ? "true" : "false"); }});
  }
  // A non-empty list of integers, each in [min, max].
  void add(const std::string& key, std::vector<std::int64_t> Config::*member, std::int64_t min, std::int64_t max,
           std::string doc) {
    fields_.push_back({key, std::move(doc),
                       [=, this](Config& c, const SettingValue& v) {
                         const auto* x = std::get_if<std::vector<std::int64_t>>(&v.value);
                         if (!x || x->empty()) fail(key, v, "must be a non-empty list of integers, e.g. [64, 64]");
                         for (auto e : *x)
                           if (e < min || e > max) fail(key, v, "entries must be in [" + show(min) + ", " + show(max) + "]");
                         c.*member = *x;
                       },
                       [=](const Config& c) {
                         std::string s = "[";
                         for (std::size_t k = 0; k < (c.*member).size(); ++k) s += (k ? ", " : "") + show((c.*member)[k]);
                         return s + "]";
                       }});
  }

  // Applies entries in order; an unknown key is an error listing the known ones.
  void apply(Config& config, const std::vector<SettingEntry>& entries) const {
    for (const auto& e : entries) find(e.key, e.value.where).set(config, e.value);
  }
  // The whole config as TOML, one documented `key = value` line per field.
  std::string to_toml(const Config& config) const {
    std::string s;
    for (const auto& f : fields_) s += f.key + " = " + f.show(config) + "  # " + f.doc + "\n";
    return s;
  }
  std::vector<std::string> keys() const {
    std::vector<std::string> k;
    for (const auto& f : fields_) k.push_back(f.key);
    return k;
  }

 private:
  struct Field {
    std::string key;
    std::string doc;
    std::function<void(Config&, const SettingValue&)> set;
    std::function<std::string(const Config&)> show;
  };

  // A string that is a number too large for a double (1e999: TOML gives no float for it).
  static bool out_of_range(const SettingValue& v) {
    const auto* text = std::get_if<std::string>(&v.value);
    if (!text || text->empty()) return false;
    char* end = nullptr;
    const double x = std::strtod(text->c_str(), &end);
    return end == text->c_str() + text->size() && !std::isfinite(x);
  }

  const Field& find(const std::string& key, const std::string& where) const {
    for (const auto& f : fields_)
      if (f.key == key) return f;
    std::string known;
    for (const auto& f : fields_) known += (known.empty() ? "" : ", ") + f.key;
    throw std::invalid_argument(where + ": unknown " + owner_ + " setting '" + key + "'; known settings: " + known);
  }

  template <class T>
  static std::string show(T x) {
    if constexpr (std::is_floating_point_v<T>) {
      if (x == std::numeric_limits<T>::infinity()) return "inf";
      if (x == -std::numeric_limits<T>::infinity()) return "-inf";
    }
    std::ostringstream s;
    s.precision(17);
    s << x;
    std::string text = s.str();
    if constexpr (std::is_floating_point_v<T>)
      if (text.find_first_of(".eEn") == std::string::npos) text += ".0";
    return text;
  }
  static std::string describe(const SettingValue& v) {
    return std::visit(
        [](const auto& x) -> std::string {
          using T = std::decay_t<decltype(x)>;
          if constexpr (std::is_same_v<T, std::string>) return "\"" + x + "\"";
          else if constexpr (std::is_same_v<T, bool>) return x ? "true" : "false";
          else if constexpr (std::is_same_v<T, std::vector<std::int64_t>>) {
            std::string s = "[";
            for (std::size_t k = 0; k < x.size(); ++k) s += (k ? ", " : "") + std::to_string(x[k]);
            return s + "]";
          } else return show(x);
        },
        v.value);
  }
  [[noreturn]] void fail(const std::string& key, const SettingValue& v, const std::string& why) const {
    throw std::invalid_argument(v.where + ": " + owner_ + " setting " + key + " = " + describe(v) + " " + why);
  }

  std::string owner_;
  std::vector<Field> fields_;
};

}  // namespace qshape
