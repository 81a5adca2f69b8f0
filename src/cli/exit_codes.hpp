// The exit statuses of `qshape` (the table in docs/cli.md), in one place.
#pragma once

namespace qshape::cli::exit_code {

inline constexpr int kDone = 0;        // the command did what it was asked
inline constexpr int kError = 1;       // bad input found while running, or a failure (also: a golden replay differs)
inline constexpr int kUsage = 2;       // the command line is wrong: nothing was done
inline constexpr int kRunsFailed = 3;  // experiment: results written, but some runs failed or were skipped

// Stopped by a signal: 128 + its number, as a shell reports it.
inline constexpr int kSignalBase = 128;
inline constexpr int interrupted(int signal_number) { return kSignalBase + signal_number; }
inline constexpr int kHangup = interrupted(1);      // SIGHUP: 129
inline constexpr int kInterrupt = interrupted(2);   // SIGINT (Ctrl-C): 130
inline constexpr int kTerminate = interrupted(15);  // SIGTERM: 143

}  // namespace qshape::cli::exit_code
