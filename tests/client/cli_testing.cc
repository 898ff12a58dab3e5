#include "tests/client/cli_testing.h"

#include <array>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include <sys/wait.h>

namespace accelpos::cli_testing {

std::string CliPath() {
  const char* dir = std::getenv("ACCELPOS_BINARY_DIR");
  return std::string(dir ? dir : "build") + "/client/accelpos";
}

CliRun RunCli(const std::string& args) {
  const std::string cmd = CliPath() + " " + args + " 2>&1";
  CliRun run;
  FILE* pipe = popen(cmd.c_str(), "r");
  if (!pipe) return run;
  std::array<char, 4096> buf{};
  size_t n = 0;
  while ((n = fread(buf.data(), 1, buf.size(), pipe)) > 0) run.out.append(buf.data(), n);
  const int status = pclose(pipe);
  run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return run;
}

std::string LastLine(const std::string& s) {
  const std::size_t end = s.find_last_not_of('\n');
  if (end == std::string::npos) return "";
  const std::size_t begin = s.rfind('\n', end);
  return s.substr(begin == std::string::npos ? 0 : begin + 1,
                  end + 1 - (begin == std::string::npos ? 0 : begin + 1));
}

std::string ReadFileBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace accelpos::cli_testing
