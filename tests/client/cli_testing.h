#pragma once
// Running the real `accelpos` binary as a subprocess in the client integration tests.
#include <string>

namespace accelpos::cli_testing {

// $ACCELPOS_BINARY_DIR/client/accelpos (ctest sets the variable; "build" otherwise).
std::string CliPath();

struct CliRun {
  int exit_code = -1;  // -1: did not exit normally
  std::string out;     // stdout and stderr, interleaved
};

// Runs `accelpos ARGS` through the shell and collects its output.
CliRun RunCli(const std::string& args);

// The last non-empty line of `s` (the machine-readable result of --json commands).
std::string LastLine(const std::string& s);

std::string ReadFileBytes(const std::string& path);

}  // namespace accelpos::cli_testing
