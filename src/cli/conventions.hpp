// The conventions every subcommand shares (docs/cli.md): integers written
// as 100000, 100k or 1e5; the nearest name to a misspelt one; usage errors;
// the valid names that --help lists; terminal detection for progress.
#pragma once

#include <CLI/CLI.hpp>

#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "qshape/core/algo.hpp"

namespace qshape::cli {

// A mistake on the command line found after parsing but before any work (an
// unknown --threshold key, say): exits with exit_code::kUsage.
struct UsageError : std::invalid_argument {
  using std::invalid_argument::invalid_argument;
};

// The decimal digits of the integer `text` writes, or throws
// std::invalid_argument saying why not. Accepted: digits with an optional
// sign, a decimal point and exponent (1e5, 1.5e3, 2.5E+4) and one suffix
// k, M, G or T (x 10^3, 10^6, 10^9, 10^12), as long as the value is an
// integer in [min, max]: 1.5e3 is 1500, 1.5 and 2.5k5 are refused, and a
// value past the bounds is refused, never wrapped or clamped.
std::string parse_integer(const std::string& text, std::int64_t min, std::uint64_t max);

// A CLI11 transform applying parse_integer, so the option's own conversion
// then sees plain digits. Errors read "--steps: 1.5 is not an integer".
CLI::Validator integer_in(std::int64_t min, std::uint64_t max);
inline const std::uint64_t kInt64Max = static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max());
inline const std::uint64_t kUint64Max = std::numeric_limits<std::uint64_t>::max();
inline const std::uint64_t kIntMax = static_cast<std::uint64_t>(std::numeric_limits<int>::max());

// The name of `names` nearest to `word` (edit distance, a transposition
// counting as one edit), or "" if none is near enough to be a likely typo.
std::string nearest_name(const std::string& word, const std::vector<std::string>& names);

// "unknown algo 'dqm'; did you mean 'dqn'? (known algos: ddpg, dqn, td3)".
std::string unknown_name(const std::string& what, const std::string& word, const std::vector<std::string>& names);
// A CLI11 check that the value is one of `names` (message: unknown_name).
CLI::Validator one_of(const std::string& what, const std::vector<std::string>& names);

// "a, b, c".
std::string joined(const std::vector<std::string>& names);

// The presets of an algorithm (data/presets/<algo>/*.toml), sorted.
std::vector<std::string> preset_names(const std::string& algo);
// "dqn: paper, zoo; td3: paper, rltools, zoo; ...", for --help.
std::string presets_by_algo();

// Whether stderr is a terminal (progress is then drawn in place).
bool stderr_is_terminal();
// `line` cut to fit the width of the terminal on stderr (a line that wraps
// cannot be redrawn in place with \r); as it is if the width is unknown.
std::string fit_terminal(const std::string& line);

// `message` on one line: control characters (a newline, a NUL, an escape)
// shown as \n, \t or \xNN, so that a name read from the command line or a
// file cannot break or forge the error line.
std::string one_line(const std::string& message);

// The exit code for a parse error of `app` (help: 0, printed), after
// printing "qshape: error: ..." naming an unknown command or option and the
// nearest valid one; argv is the command line that failed.
int report_parse_error(CLI::App& app, const CLI::ParseError& error, int argc, const char* const* argv);

}  // namespace qshape::cli
