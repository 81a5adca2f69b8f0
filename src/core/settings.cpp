#include "qshape/core/settings.hpp"

#include <toml++/toml.h>

#include <algorithm>
#include <fstream>
#include <iterator>

#include "qshape/core/toml_text.hpp"

namespace qshape {

namespace {

std::string where_of(const std::string& origin, const toml::source_region& region) {
  return origin + ":" + std::to_string(region.begin.line);
}

SettingValue convert(const toml::node& node, const std::string& where, const std::string& key) {
  SettingValue v{{}, where};
  if (auto b = node.as_boolean()) v.value = b->get();
  else if (auto i = node.as_integer()) v.value = i->get();
  else if (auto d = node.as_floating_point()) v.value = d->get();
  else if (auto s = node.as_string()) v.value = s->get();
  else if (auto a = node.as_array()) {
    std::vector<std::int64_t> list;
    for (const auto& e : *a) {
      auto i = e.as_integer();
      if (!i) throw std::invalid_argument(where + ": setting '" + key + "' must be a list of integers");
      list.push_back(i->get());
    }
    v.value = std::move(list);
  } else {
    throw std::invalid_argument(where + ": setting '" + key + "' has an unsupported type (tables are not settings)");
  }
  return v;
}

}  // namespace

std::vector<SettingEntry> read_settings_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open the settings file");
  const std::string text{std::istreambuf_iterator<char>(in), {}};
  if (const auto hazard = find_toml_hazard(text))
    throw std::runtime_error(path + ":" + std::to_string(hazard->line) + ": " + hazard->message);
  toml::table table;
  try {
    table = toml::parse(text, path);
  } catch (const toml::parse_error& e) {
    const auto& begin = e.source().begin;
    throw std::runtime_error(path + ":" + std::to_string(begin.line) + ": " + std::string(e.description()));
  }
  // toml++ orders a table by key; keep the file's line order instead.
  std::vector<std::pair<std::uint32_t, SettingEntry>> lines;
  for (const auto& [key, node] : table) {
    const std::string name(key.str());
    lines.push_back({node.source().begin.line, {name, convert(node, where_of(path, node.source()), name)}});
  }
  std::sort(lines.begin(), lines.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<SettingEntry> entries;
  for (auto& [line, entry] : lines) entries.push_back(std::move(entry));
  return entries;
}

SettingEntry parse_setting_override(const std::string& text) {
  const auto eq = text.find('=');
  if (eq == std::string::npos || eq == 0)
    throw std::invalid_argument("command line: setting '" + text + "' must have the form key=value");
  std::string key = text.substr(0, eq);
  std::string value = text.substr(eq + 1);
  while (!key.empty() && key.back() == ' ') key.pop_back();
  const std::string line = "v = " + value;
  toml::table table{{"v", value}};  // a bare word, e.g. algo=dqn, unless the value parses as TOML
  if (!find_toml_hazard(line)) {
    try {
      table = toml::parse(line);
    } catch (const toml::parse_error&) {
    }
  }
  return {key, convert(*table.get("v"), "command line", key)};
}

}  // namespace qshape
