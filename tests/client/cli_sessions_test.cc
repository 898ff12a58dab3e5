// `accelpos sessions list|show|close`, `accelpos results` and the local commands' --json, as
// subprocesses against the real `accelpos-server` binary (ephemeral loopback port, real SQLite
// file). A gateway killed mid-stream leaves its session open; `sessions close` computes and
// stores its results.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <sys/wait.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include "tests/client/cli_testing.h"

namespace {

namespace fs = std::filesystem;
using accelpos::cli_testing::CliRun;
using accelpos::cli_testing::LastLine;
using accelpos::cli_testing::RunCli;

class CliSessions : public accelpos::cli_testing::CliServerTest {
 protected:
  CliSessions() : CliServerTest("accelpos_cli_sessions") {}
  void SetUp() override {
    CliServerTest::SetUp();
    ASSERT_NO_FATAL_FAILURE(StartServer({"--checkpoint-every", "1"}));
  }
};

std::vector<nlohmann::json> JsonLines(const std::string& out) {
  std::vector<nlohmann::json> lines;
  std::istringstream in(out);
  for (std::string line; std::getline(in, line);) {
    lines.push_back(nlohmann::json::parse(line, nullptr, /*allow_exceptions=*/false));
  }
  return lines;
}

TEST_F(CliSessions, AnAbandonedSessionIsListedClosedAndItsResultsQueried) {
  const std::string sim = (dir_ / "sim").string();
  const CliRun made = RunCli("sim --scenario thesis --seed 8 --duration 40 --json --out " + sim);
  ASSERT_EQ(made.exit_code, 0) << made.out;
  // sim --json: one object saying what it wrote.
  const auto written = nlohmann::json::parse(LastLine(made.out));
  EXPECT_EQ(written.at("samples").get<long long>(), 40000);
  EXPECT_TRUE(fs::exists(written.at("recording").get<std::string>()));

  // A gateway that dies after ~2 s of a 4 s stream (40 s at 10x): its session stays open.
  const std::string cmd = accelpos::cli_testing::CliPath() + " stream " + sim +
                          "/recording.csv --sensor-set left --speed 10 --create-sensor-set "
                          "--calibration " +
                          sim + "/calibration.json --server " + address_ + " > /dev/null 2>&1";
  const pid_t gateway = accelpos::cli_testing::SpawnShell(("exec " + cmd));
  ASSERT_GT(gateway, 0);
  std::this_thread::sleep_for(std::chrono::milliseconds(2000));
  kill(gateway, SIGKILL);
  int status = 0;
  waitpid(gateway, &status, 0);

  const CliRun open =
      RunCli("sessions list --sensor-set left --state open --json --server " + address_);
  ASSERT_EQ(open.exit_code, 0) << open.out;
  const auto listed = JsonLines(open.out);
  ASSERT_EQ(listed.size(), 1u) << open.out;
  const std::string id = listed[0].at("session_id").get<std::string>();

  const CliRun closed = RunCli("sessions close " + id + " --json --server " + address_);
  ASSERT_EQ(closed.exit_code, 0) << closed.out;
  const auto results = JsonLines(closed.out);
  ASSERT_FALSE(results.empty()) << closed.out;
  for (const auto& r : results) EXPECT_TRUE(r.contains("method")) << r.dump();

  const CliRun show = RunCli("sessions show " + id + " --json --server " + address_);
  ASSERT_EQ(show.exit_code, 0) << show.out;
  EXPECT_EQ(nlohmann::json::parse(LastLine(show.out)).at("state"), "closed");
  // Closing twice: the session is no longer open.
  EXPECT_EQ(RunCli("sessions close " + id + " --server " + address_).exit_code, 4);

  // Its stored results: by session, and none after a bound in the future.
  const CliRun stored =
      RunCli("results left --session " + id + " --final-only --json --server " + address_);
  ASSERT_EQ(stored.exit_code, 0) << stored.out;
  const auto rows = JsonLines(stored.out);
  ASSERT_EQ(rows.size(), results.size()) << stored.out;
  for (const auto& r : rows) {
    EXPECT_EQ(r.at("session_id"), id);
    EXPECT_EQ(r.at("kind"), "final");
  }
  const CliRun later =
      RunCli("results left --since 2999-01-01T00:00:00Z --json --server " + address_);
  ASSERT_EQ(later.exit_code, 0) << later.out;
  EXPECT_TRUE(later.out.empty()) << later.out;
  EXPECT_EQ(RunCli("results left --since yesterday --server " + address_).exit_code, 4);

  // health --json.
  const CliRun health = RunCli("health --json --server " + address_);
  ASSERT_EQ(health.exit_code, 0) << health.out;
  EXPECT_EQ(nlohmann::json::parse(LastLine(health.out)).at("status"), "SERVING");
}

// An unknown flag is a usage error: exit 2 and one line naming it (and nothing is run).
TEST(CliUsage, UnknownFlagIsOneLineAndExitTwo) {
  // Otherwise valid command lines (CLI11 names the first problem it meets).
  for (const char* command :
       {"solve /dev/null --frobnicate", "upload /dev/null --sensor-set s --frobnicate",
        "sessions list --sensor-set s --frobnicate", "health --frobnicate"}) {
    const CliRun run = RunCli(command);
    EXPECT_EQ(run.exit_code, 2) << command << ": " << run.out;
    EXPECT_NE(run.out.find("frobnicate"), std::string::npos) << run.out;
    EXPECT_EQ(std::count(run.out.begin(), run.out.end(), '\n'), 1) << command << ": " << run.out;
  }
}

// Read-only calls are retried with backoff on UNAVAILABLE (net_common.h): a health check
// started while the server is still down succeeds once it comes up, within the deadline.
TEST_F(CliSessions, ReadCommandsRetryWhileTheServerComesUp) {
  const std::string address = address_;
  StopServer();
  const std::string log = (dir_ / "health.txt").string();
  const std::string cmd = accelpos::cli_testing::CliPath() +
                          " health --json --timeout 20 --server " + address + " > " + log + " 2>&1";
  const pid_t cli = accelpos::cli_testing::SpawnShell(cmd);
  ASSERT_GT(cli, 0);
  // The first attempt fails at once (connection refused); the server is back 0.3 s later,
  // well inside the retries' expected 2.7 s (the chance that four random delays add up to
  // less than 0.3 s is below 1e-3).
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  ASSERT_NO_FATAL_FAILURE(StartServer({}, address));
  int status = 0;
  waitpid(cli, &status, 0);
  const std::string out = accelpos::cli_testing::ReadFileBytes(log);
  ASSERT_TRUE(WIFEXITED(status)) << out;
  EXPECT_EQ(WEXITSTATUS(status), 0) << out;
  EXPECT_NE(out.find("SERVING"), std::string::npos) << out;
}

}  // namespace
