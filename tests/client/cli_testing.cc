#include "tests/client/cli_testing.h"

#include <array>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include <csignal>

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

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

int SpawnShell(const std::string& command) {
  const pid_t pid = fork();
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", command.c_str(), nullptr);
    _exit(127);
  }
  return pid;
}

std::string ServerPath() {
  const char* dir = std::getenv("ACCELPOS_BINARY_DIR");
  return std::string(dir ? dir : "build") + "/server/accelpos-server";
}

bool ServerProcess::Start(const std::string& listen, const std::string& db,
                          const std::vector<std::string>& extra_args, std::string* error) {
  Stop();
  int out_pipe[2];
  if (pipe(out_pipe) != 0) {
    *error = "pipe() failed";
    return false;
  }
  const std::string server = ServerPath();
  std::vector<std::string> args = {server, "--listen", listen, "--db", db};
  args.insert(args.end(), extra_args.begin(), extra_args.end());
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_ = fork();
  if (pid_ < 0) {
    *error = "fork() failed";
    return false;
  }
  if (pid_ == 0) {
    dup2(out_pipe[1], STDOUT_FILENO);
    close(out_pipe[0]);
    if (!stderr_path_.empty()) {
      const int err = open(stderr_path_.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      if (err >= 0) dup2(err, STDERR_FILENO);
    }
    execv(server.c_str(), argv.data());
    _exit(127);
  }
  close(out_pipe[1]);
  out_ = fdopen(out_pipe[0], "r");
  std::array<char, 256> line{};
  if (!out_ || fgets(line.data(), line.size(), out_) == nullptr) {
    *error = "the server printed nothing (" + server + ")";
    return false;
  }
  const std::string first(line.data());
  if (first.rfind("listening on ", 0) != 0) {
    *error = "unexpected first line: " + first;
    return false;
  }
  address_ = first.substr(13, first.find('\n') - 13);
  return true;
}

void ServerProcess::Stop() {
  if (pid_ > 0) {
    kill(pid_, SIGTERM);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
  }
  if (out_) std::fclose(out_);
  out_ = nullptr;
}

void ServerProcess::Kill() {
  if (pid_ > 0) {
    kill(pid_, SIGKILL);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
  }
  if (out_) std::fclose(out_);
  out_ = nullptr;
}

void CliServerTest::SetUp() {
  dir_ = std::filesystem::temp_directory_path() /
         (prefix_ + "_" + std::to_string(::getpid()) + "_" +
          ::testing::UnitTest::GetInstance()->current_test_info()->name());
  std::filesystem::remove_all(dir_);
  std::filesystem::create_directories(dir_);
}

void CliServerTest::TearDown() {
  server_.Stop();
  std::filesystem::remove_all(dir_);
}

void CliServerTest::StartServer(const std::vector<std::string>& extra_args,
                                const std::string& listen) {
  std::string error;
  ASSERT_TRUE(server_.Start(listen, (dir_ / "server.sqlite").string(), extra_args, &error))
      << error;
  address_ = server_.address();
}

}  // namespace accelpos::cli_testing
