// Running external tools (netconvert, duarouter, randomTrips.py, sumo, curl)
// as child processes: posix_spawn, stdout/stderr captured, a wall-clock
// timeout, and errors that carry the tool's stderr tail.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "common/status.h"

namespace mtc::scenarios {

struct ProcessOptions {
  std::string cwd;                         // empty: inherit
  std::map<std::string, std::string> env;  // added to / overriding the parent environment
  double timeout_s = 300;                  // SIGKILL after this long
  size_t max_capture_bytes = 1 << 20;      // per stream; the tail is kept
};

struct ProcessResult {
  int exit_code = -1;  // -1 when killed by a signal
  int signal = 0;      // the signal that ended it, 0 if none
  bool timed_out = false;
  std::string out;  // captured stdout (tail)
  std::string err;  // captured stderr (tail)
};

// Runs argv[0] (looked up on PATH when it has no '/') to completion. Returns
// the result whatever the exit code; a non-OK status only when the process
// could not be started. Blocking; thread-safe.
StatusOr<ProcessResult> RunProcess(const std::vector<std::string>& argv,
                                   const ProcessOptions& options = {});

// RunProcess, then maps failure (non-zero exit, signal, timeout) to an error
// "<what>: <tool> exited with N: <stderr tail>".
StatusOr<ProcessResult> RunTool(const std::string& what, const std::vector<std::string>& argv,
                                const ProcessOptions& options = {});

// Removes the "<!-- generated on <date> by Eclipse SUMO ... -->" comment that
// SUMO tools put at the top of their XML output (a date and the absolute
// paths of the run), so that equal inputs give byte-equal files and content
// hashes. The commands are kept in the build log instead. Rewrites `path`
// atomically; OK when there is no such comment.
Status StripGeneratorComment(const std::string& path);

// Last `max_lines` non-empty lines of `text`, joined with " | ".
std::string TailLines(const std::string& text, size_t max_lines = 6);

}  // namespace mtc::scenarios
