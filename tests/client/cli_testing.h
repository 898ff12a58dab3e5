#pragma once
// Running the real `accelpos` binary as a subprocess in the client integration tests.
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include <gtest/gtest.h>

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

// Starts `/bin/sh -c command` in the background (a gateway or watcher running beside the
// test); the caller waitpid()s it. -1 when fork() failed.
int SpawnShell(const std::string& command);

// $ACCELPOS_BINARY_DIR/server/accelpos-server.
std::string ServerPath();

// The real `accelpos-server` as a subprocess: started on LISTEN (e.g. 127.0.0.1:0) with the
// SQLite file DB, its bound address read from its first stdout line ("listening on
// HOST:PORT"); stopped with SIGTERM (its graceful shutdown) by Stop() or the destructor.
class ServerProcess {
 public:
  ServerProcess() = default;
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;
  ~ServerProcess() { Stop(); }
  // False with *error set when it did not come up.
  bool Start(const std::string& listen, const std::string& db,
             const std::vector<std::string>& extra_args, std::string* error);
  void Stop();
  // SIGKILL: a crash, no drain, no final checkpoint (what was not durable is lost).
  void Kill();
  const std::string& address() const { return address_; }
  // The next Start()s write the server's stderr (its log) to `path` (empty: inherited).
  void set_stderr_path(std::string path) { stderr_path_ = std::move(path); }

 private:
  int pid_ = -1;
  std::string stderr_path_;
  std::FILE* out_ = nullptr;
  std::string address_;
};

// Fixture of the tests that drive the CLI against a real server: a fresh folder per test
// (dir_, under the temp folder, named after the suite prefix, the process and the test; removed
// at the end) and a server on it (its SQLite file dir_/server.sqlite), which a subclass starts
// in its SetUp or a test starts itself.
class CliServerTest : public ::testing::Test {
 protected:
  explicit CliServerTest(std::string folder_prefix) : prefix_(std::move(folder_prefix)) {}
  void SetUp() override;
  void TearDown() override;
  // Fatal failure (ASSERT) when the server does not come up: wrap in ASSERT_NO_FATAL_FAILURE.
  void StartServer(const std::vector<std::string>& extra_args = {},
                   const std::string& listen = "127.0.0.1:0");
  void StopServer() { server_.Stop(); }
  void KillServer() { server_.Kill(); }

  std::filesystem::path dir_;
  ServerProcess server_;
  std::string address_;  // of the running server, once started

 private:
  std::string prefix_;
};

}  // namespace accelpos::cli_testing
