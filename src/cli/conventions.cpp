#include "conventions.hpp"

#include <sys/ioctl.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cstdio>
#include <filesystem>
#include <iostream>

#include "exit_codes.hpp"
#include "qshape/core/data_dir.hpp"

namespace qshape::cli {

namespace {

bool is_digit(char c) { return c >= '0' && c <= '9'; }

std::string not_an_integer(const std::string& text) { return text + " is not an integer"; }

// Optimal string alignment distance: insertions, deletions, substitutions
// and transpositions of neighbours ("trian" -> "train") cost one each.
std::size_t edit_distance(const std::string& a, const std::string& b) {
  const std::size_t n = a.size(), m = b.size();
  std::vector<std::vector<std::size_t>> d(n + 1, std::vector<std::size_t>(m + 1));
  for (std::size_t i = 0; i <= n; ++i) d[i][0] = i;
  for (std::size_t j = 0; j <= m; ++j) d[0][j] = j;
  for (std::size_t i = 1; i <= n; ++i)
    for (std::size_t j = 1; j <= m; ++j) {
      d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1)});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1]) d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
    }
  return d[n][m];
}

// The stems of the .toml files in dir, sorted.
std::vector<std::string> toml_stems(const std::filesystem::path& dir) {
  std::vector<std::string> names;
  std::error_code error;
  for (const auto& e : std::filesystem::directory_iterator(dir, error))
    if (e.path().extension() == ".toml") names.push_back(e.path().stem().string());
  std::sort(names.begin(), names.end());
  return names;
}

// The subcommand `argv` selects, the deepest that parsed (app itself if none).
CLI::App* selected(CLI::App& app) {
  CLI::App* current = &app;
  for (;;) {
    const auto parsed = current->get_subcommands();
    if (parsed.empty()) return current;
    current = parsed.front();
  }
}

// "qshape train" for the train subcommand.
std::string command_path(const CLI::App* app) {
  std::string path;
  for (const CLI::App* a = app; a != nullptr; a = a->get_parent())
    path = a->get_parent() == nullptr ? "qshape" + path : " " + a->get_name() + path;
  return path;
}

std::vector<std::string> subcommand_names(const CLI::App* app) {
  std::vector<std::string> names;
  for (const CLI::App* sub : app->get_subcommands([](const CLI::App*) { return true; })) names.push_back(sub->get_name());
  return names;
}

// The long and short names of app's options, with their dashes.
std::vector<std::string> option_names(const CLI::App* app) {
  std::vector<std::string> names;
  for (const CLI::Option* opt : app->get_options()) {
    for (const auto& name : opt->get_lnames()) names.push_back("--" + name);
    for (const auto& name : opt->get_snames()) names.push_back("-" + name);
  }
  return names;
}

// An option-looking word (not "-", "--" or a negative number).
bool looks_like_option(const std::string& word) {
  return word.size() > 1 && word[0] == '-' && word != "--" && !is_digit(word[1]) && word[1] != '.';
}

std::string with_suggestion(std::string message, const std::string& word, const std::vector<std::string>& names) {
  const std::string near = nearest_name(word, names);
  if (!near.empty()) message += "; did you mean '" + near + "'?";
  return message;
}

}  // namespace

std::string parse_integer(const std::string& text, std::int64_t min, std::uint64_t max) {
  std::size_t i = 0;
  const std::size_t n = text.size();
  bool negative = false;
  if (i < n && (text[i] == '+' || text[i] == '-')) negative = text[i++] == '-';
  std::string digits;
  std::size_t fraction = 0;
  while (i < n && is_digit(text[i])) digits += text[i++];
  if (i < n && text[i] == '.') {
    ++i;
    while (i < n && is_digit(text[i])) digits += text[i++], ++fraction;
  }
  if (digits.empty()) throw std::invalid_argument(not_an_integer(text));
  long long exponent = 0;
  if (i < n && (text[i] == 'e' || text[i] == 'E')) {
    ++i;
    bool minus = false;
    if (i < n && (text[i] == '+' || text[i] == '-')) minus = text[i++] == '-';
    if (i == n || !is_digit(text[i])) throw std::invalid_argument(not_an_integer(text));
    while (i < n && is_digit(text[i])) exponent = std::min(exponent * 10 + (text[i++] - '0'), 100000LL);
    if (minus) exponent = -exponent;
  }
  if (i < n) {
    const std::string suffixes = "kMGT";
    const auto s = suffixes.find(text[i]);
    if (s == std::string::npos) throw std::invalid_argument(not_an_integer(text));
    exponent += 3 * static_cast<long long>(s + 1);
    ++i;
  }
  if (i != n) throw std::invalid_argument(not_an_integer(text));

  // value = digits x 10^(exponent - fraction); written out if it is an integer.
  digits.erase(0, std::min(digits.find_first_not_of('0'), digits.size()));
  long long shift = exponent - static_cast<long long>(fraction);
  if (!digits.empty() && shift < 0) {
    const auto drop = static_cast<std::size_t>(-shift);
    if (drop > digits.size() || digits.find_first_not_of('0', digits.size() - drop) != std::string::npos)
      throw std::invalid_argument(not_an_integer(text));
    digits.erase(digits.size() - drop);
    shift = 0;
  }
  const std::string at_least = "must be at least " + std::to_string(min) + ", got " + text;
  const std::string at_most = "must be at most " + std::to_string(max) + ", got " + text;
  if (digits.empty()) digits = "0";
  else if (digits.size() + static_cast<std::size_t>(shift) > 20) throw std::invalid_argument(negative ? at_least : at_most);
  else digits.append(static_cast<std::size_t>(shift), '0');

  std::uint64_t magnitude = 0;
  const auto [end, error] = std::from_chars(digits.data(), digits.data() + digits.size(), magnitude);
  if (error != std::errc() || end != digits.data() + digits.size())
    throw std::invalid_argument(negative ? at_least : at_most);
  if (negative && magnitude != 0) {
    // -magnitude >= min, that is magnitude <= -min, computed without overflow.
    const std::uint64_t limit = min < 0 ? static_cast<std::uint64_t>(-(min + 1)) + 1 : 0;
    if (magnitude > limit) throw std::invalid_argument(at_least);
    return "-" + digits;
  }
  if (magnitude > max) throw std::invalid_argument(at_most);
  if (min > 0 && magnitude < static_cast<std::uint64_t>(min)) throw std::invalid_argument(at_least);
  return digits;
}

CLI::Validator integer_in(std::int64_t min, std::uint64_t max) {
  CLI::Validator v(
      [min, max](std::string& value) {
        try {
          value = parse_integer(value, min, max);
        } catch (const std::invalid_argument& e) {
          return std::string(e.what());
        }
        return std::string();
      },
      "");
  return v;
}

std::string nearest_name(const std::string& word, const std::vector<std::string>& names) {
  const auto strip = [](const std::string& s) { return s.substr(std::min(s.find_first_not_of('-'), s.size())); };
  const std::string w = strip(word);
  std::string best;
  std::size_t best_distance = std::max<std::size_t>(1, (w.size() + 1) / 3) + 1;  // near enough: about a third
  for (const auto& name : names) {
    const std::string candidate = strip(name);
    std::size_t d = edit_distance(w, candidate);
    if (w.size() >= 2 && candidate.rfind(w, 0) == 0) d = std::min<std::size_t>(d, 1);  // a prefix: "--pres"
    if (d < best_distance) best_distance = d, best = name;
  }
  return best;
}

std::string unknown_name(const std::string& what, const std::string& word, const std::vector<std::string>& names) {
  return with_suggestion("unknown " + what + " '" + word + "'", word, names) + " (known " + what + "s: " +
         joined(names) + ")";
}

CLI::Validator one_of(const std::string& what, const std::vector<std::string>& names) {
  return CLI::Validator(
      [what, names](const std::string& value) {
        if (std::find(names.begin(), names.end(), value) != names.end()) return std::string();
        if (names.empty() && what == "algo") {  // the algorithms are the data directory's presets/
          try {
            data_path("presets");
          } catch (const std::exception& e) {
            return std::string(e.what());
          }
        }
        return unknown_name(what, value, names);
      },
      "");
}

std::string joined(const std::vector<std::string>& names) {
  std::string s;
  for (const auto& name : names) s += (s.empty() ? "" : ", ") + name;
  return s;
}

std::vector<std::string> preset_names(const std::string& algo) {
  return toml_stems(data_path("presets") / algo);
}

std::string presets_by_algo() {
  std::string s;
  for (const auto& algo : algo_names()) s += (s.empty() ? "" : "; ") + algo + ": " + joined(preset_names(algo));
  return s;
}

bool stderr_is_terminal() { return ::isatty(STDERR_FILENO) == 1; }

std::string fit_terminal(const std::string& line) {
  winsize size{};
  if (::ioctl(STDERR_FILENO, TIOCGWINSZ, &size) != 0 || size.ws_col < 2) return line;
  return line.substr(0, static_cast<std::size_t>(size.ws_col) - 1);
}

std::string one_line(const std::string& message) {
  std::string out;
  for (const char c : message) {
    const auto byte = static_cast<unsigned char>(c);
    if (c == '\n') out += "\\n";
    else if (c == '\t') out += "\\t";
    else if (byte < 0x20 || byte == 0x7f) {
      char escaped[8];
      std::snprintf(escaped, sizeof escaped, "\\x%02x", byte);
      out += escaped;
    } else {
      out += c;
    }
  }
  return out;
}

int report_parse_error(CLI::App& app, const CLI::ParseError& error, int argc, const char* const* argv) {
  if (error.get_exit_code() == static_cast<int>(CLI::ExitCodes::Success)) return app.exit(error);  // --help
  // An unknown command: the first word that is neither an option nor a
  // subcommand of a command that needs one.
  std::string message;
  const CLI::App* context = &app;
  for (int i = 1; i < argc && message.empty(); ++i) {
    const std::string word = argv[i];
    if (looks_like_option(word)) break;
    if (context->get_subcommands([](const CLI::App*) { return true; }).empty()) break;
    const auto names = subcommand_names(context);
    if (std::find(names.begin(), names.end(), word) != names.end()) {
      context = context->get_subcommand(word);
    } else if (context->get_require_subcommand_min() > 0) {
      message = with_suggestion("unknown command '" + word + "'", word, names) + " (commands: " + joined(names) + ")";
    } else {
      break;
    }
  }
  if (message.empty()) {
    context = selected(app);
    // An unknown option, before what CLI11 reports first (a required option
    // missing, as it may well be: --otu for --out), in the command it was
    // given to (the deepest first).
    for (const CLI::App* a = context; a != nullptr && message.empty(); a = a->get_parent()) {
      for (const auto& word : a->remaining()) {
        if (!looks_like_option(word)) continue;
        const std::string name = word.substr(0, word.find('='));
        message = with_suggestion("unknown option '" + name + "' for '" + command_path(a) + "'", name,
                                  option_names(a));
        context = a;
        break;
      }
    }
  }
  if (message.empty()) {
    message = error.what();
    if (dynamic_cast<const CLI::RequiredError*>(&error) != nullptr && context->get_subcommands().empty() &&
        context->get_require_subcommand_min() > 0)
      message = "a command is required (commands: " + joined(subcommand_names(context)) + ")";
  }
  std::cerr << "qshape: error: " << one_line(message) << "\nTry '" << command_path(context) << " --help'.\n";
  return exit_code::kUsage;
}

}  // namespace qshape::cli
