// `accelpos stream` as a subprocess against the real `accelpos-server` binary (a subprocess on
// an ephemeral loopback port with a real SQLite file): the gateway path of the README's main
// job, its --json contract and its exit codes.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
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

class CliStream : public accelpos::cli_testing::CliServerTest {
 protected:
  CliStream() : CliServerTest("accelpos_cli_stream") {}
  void SetUp() override {
    CliServerTest::SetUp();
    ASSERT_NO_FATAL_FAILURE(StartCheckpointingServer("127.0.0.1:0"));
  }
  // Checkpoints after every batch, so that a restart resumes exactly where a stream stopped.
  void StartCheckpointingServer(const std::string& listen) {
    StartServer({"--checkpoint-every", "1"}, listen);
  }
  // Streams the thesis recording (simulator `seed`, 30 s at 10x) once uninterrupted, and once
  // with `stop` applied to the server `after_ms` into the stream and the server restarted on
  // the same address `down_ms` later: the second run must report losing the connection and
  // end with the same final result. `exit_after_restart_s`, when given, gets the seconds from
  // the restart to the gateway's exit.
  void ExpectTheSameResultAcrossAnInterruption(int seed, int after_ms,
                                               const std::function<void()>& stop, int down_ms = 0,
                                               double* exit_after_restart_s = nullptr) {
    const std::string sim = (dir_ / "sim").string();
    ASSERT_EQ(RunCli("sim --scenario thesis --seed " + std::to_string(seed) +
                     " --duration 30 --out " + sim)
                  .exit_code,
              0);
    const std::string common = " --speed 10 --create-sensor-set --json --calibration " + sim +
                               "/calibration.json --server " + address_;
    const CliRun whole = RunCli("stream " + sim + "/recording.csv --sensor-set whole" + common);
    ASSERT_EQ(whole.exit_code, 0) << whole.out;

    const std::string log = (dir_ / "interrupted.txt").string();
    const pid_t cli = accelpos::cli_testing::SpawnShell(
        accelpos::cli_testing::CliPath() + " stream " + sim +
        "/recording.csv --sensor-set interrupted" + common + " > " + log + " 2>&1");
    ASSERT_GT(cli, 0);
    std::this_thread::sleep_for(std::chrono::milliseconds(after_ms));
    const std::string address = address_;
    stop();
    std::this_thread::sleep_for(std::chrono::milliseconds(down_ms));
    ASSERT_NO_FATAL_FAILURE(StartCheckpointingServer(address));
    const auto restarted = std::chrono::steady_clock::now();
    int status = 0;
    waitpid(cli, &status, 0);
    if (exit_after_restart_s) {
      *exit_after_restart_s =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - restarted).count();
    }
    const std::string out = accelpos::cli_testing::ReadFileBytes(log);
    ASSERT_TRUE(WIFEXITED(status)) << out;
    ASSERT_EQ(WEXITSTATUS(status), 0) << out;
    EXPECT_NE(out.find("resuming"), std::string::npos) << out;  // it did lose the connection
    EXPECT_EQ(LastLine(out), LastLine(whole.out));
  }
};

TEST_F(CliStream, StreamsASimulatedRecordingAndPrintsTheResultLast) {
  const std::string sim = (dir_ / "sim").string();
  ASSERT_EQ(RunCli("sim --scenario thesis --seed 4 --duration 40 --out " + sim).exit_code, 0);
  const CliRun run =
      RunCli("stream " + sim + "/recording.csv --sensor-set cli-1 --server " + address_ +
             " --speed max --create-sensor-set --json --calibration " + sim + "/calibration.json");
  ASSERT_EQ(run.exit_code, 0) << run.out;
  // Estimates and convergence events came before the result.
  EXPECT_NE(run.out.find("\"event\":\"estimate\""), std::string::npos);
  EXPECT_NE(run.out.find("\"event\":\"convergence\""), std::string::npos);
  const auto result = nlohmann::json::parse(LastLine(run.out));
  EXPECT_EQ(result.at("method"), "rls");
  const auto truth =
      nlohmann::json::parse(accelpos::cli_testing::ReadFileBytes(sim + "/truth.json"));
  // rls with the true calibration on 40 s of the thesis: 0.5 % (rls_engine_test.cc says why).
  constexpr double kTolerance = 0.005;
  for (const char* key : {"distance_a1_a2_m", "distance_joint_a1_m", "distance_joint_a2_m"}) {
    const double t = truth.at(key).get<double>();
    EXPECT_NEAR(result.at(key).get<double>(), t, kTolerance * t) << key;
  }
  // The session and its stored result, through `sessions` and `results`.
  const CliRun sessions = RunCli("sessions list --sensor-set cli-1 --json --server " + address_);
  ASSERT_EQ(sessions.exit_code, 0) << sessions.out;
  const auto info = nlohmann::json::parse(LastLine(sessions.out));
  EXPECT_EQ(info.at("state"), "closed");
  const CliRun show = RunCli("sessions show " + info.at("session_id").get<std::string>() +
                             " --json --server " + address_);
  ASSERT_EQ(show.exit_code, 0) << show.out;
  const CliRun stored = RunCli("results cli-1 --final-only --json --server " + address_);
  ASSERT_EQ(stored.exit_code, 0) << stored.out;
  // One final result per engine of the session (rls and ekf-aug): the rls one is the one the
  // stream printed last.
  int rows = 0;
  std::istringstream lines(stored.out);
  for (std::string line; std::getline(lines, line);) {
    if (line.empty()) continue;
    const auto row = nlohmann::json::parse(line);
    ++rows;
    if (row.at("result").at("method") == "rls") {
      EXPECT_EQ(row.at("result").at("distance_a1_a2_m"), result.at("distance_a1_a2_m"));
    }
  }
  EXPECT_EQ(rows, 2);
  EXPECT_EQ(RunCli("sessions show s-unknown --server " + address_).exit_code, 4);
}

// `stream -`: a gateway process pipes its CSV in. Through a pipe (not seekable) the session
// gets the same batches, so the result equals the one streamed from the file.
TEST_F(CliStream, ReadsTheRecordingFromAPipeWithTheSameResultAsFromTheFile) {
  const std::string sim = (dir_ / "sim").string();
  ASSERT_EQ(RunCli("sim --scenario thesis --seed 5 --duration 20 --out " + sim).exit_code, 0);
  const std::string common = " --server " + address_ +
                             " --speed max --create-sensor-set --json --calibration " + sim +
                             "/calibration.json";
  const CliRun from_file =
      RunCli("stream " + sim + "/recording.csv --sensor-set cli-file" + common);
  ASSERT_EQ(from_file.exit_code, 0) << from_file.out;
  const std::string cmd = "cat " + sim + "/recording.csv | " + accelpos::cli_testing::CliPath() +
                          " stream - --sensor-set cli-pipe" + common + " 2>&1";
  std::string out;
  FILE* pipe = popen(cmd.c_str(), "r");
  ASSERT_NE(pipe, nullptr);
  std::array<char, 4096> buf{};
  while (std::fgets(buf.data(), buf.size(), pipe) != nullptr) out += buf.data();
  const int status = pclose(pipe);
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << out;
  EXPECT_EQ(nlohmann::json::parse(LastLine(out)), nlohmann::json::parse(LastLine(from_file.out)));
}

TEST_F(CliStream, UnknownSensorSetIsRefusedWithExitCodeFour) {
  const std::string sim = (dir_ / "sim").string();
  ASSERT_EQ(RunCli("sim --scenario thesis --seed 4 --duration 10 --out " + sim).exit_code, 0);
  const CliRun run = RunCli("stream " + sim + "/recording.csv --sensor-set nobody --server " +
                            address_ + " --speed max");
  EXPECT_EQ(run.exit_code, 4) << run.out;
  EXPECT_NE(run.out.find("nobody"), std::string::npos) << run.out;
}

// The gateway's promise (CLI issue): after a server restart in mid-stream it reconnects with
// backoff, resumes the session from its last durable checkpoint, resends what was not
// durable, and the final result is identical to an uninterrupted run.
TEST_F(CliStream, ResumesAfterAServerRestartWithTheSameResult) {
  // SIGTERM about a third of the way in (30 s of data at 10x: 3 s of streaming): the server
  // drains and checkpoints every session.
  ExpectTheSameResultAcrossAnInterruption(4, 1000, [this] { StopServer(); });
}

// A server down for 1.5 s: the gateway resumes as soon as it is back, not seconds later. The
// stream's pacing has 0.5 s of data left by then (3 s of streaming, stopped at 1 s, 1.5 s
// down), so an exit within 5 s of the restart leaves a margin of about 5x. Before the
// retries asked the channel to connect (client/net_common.h WaitToRetry), gRPC 1.51's channel
// kept failing every resume with the old "connection refused" for ≈ 7.5 s after the restart.
TEST_F(CliStream, ResumesPromptlyAfterTheServerWasDown) {
  double exit_s = -1.0;
  ExpectTheSameResultAcrossAnInterruption(
      5, 1000, [this] { StopServer(); }, /*down_ms=*/1500, &exit_s);
  EXPECT_GE(exit_s, 0.0);
  EXPECT_LT(exit_s, 5.0);
}

// The same after a crash (SIGKILL: no drain, no final checkpoint). The server restores the
// session from its last durable checkpoint; the gateway still holds every batch not yet
// covered by durable_seq and resends from there, so nothing is lost or applied twice.
TEST_F(CliStream, ResumesAfterAServerCrashWithTheSameResult) {
  ExpectTheSameResultAcrossAnInterruption(6, 1200, [this] { KillServer(); });
}

// A file with a malformed row far into it fails before anything is sent (the file is read
// through first), naming the line: no session is opened, no sensor set created.
TEST_F(CliStream, MalformedRowAnywhereInAFileSendsNothing) {
  const std::string sim = (dir_ / "sim").string();
  ASSERT_EQ(RunCli("sim --scenario thesis --seed 4 --duration 10 --out " + sim).exit_code, 0);
  const std::string csv = accelpos::cli_testing::ReadFileBytes(sim + "/recording.csv");
  // Break the row that starts the file's last tenth.
  std::size_t at = csv.size() * 9 / 10;
  at = csv.find('\n', at) + 1;
  const int line = 1 + static_cast<int>(std::count(csv.begin(), csv.begin() + at, '\n'));
  const std::string bad = (dir_ / "bad.csv").string();
  {
    std::ofstream f(bad);
    f << csv.substr(0, at) << "zz" << csv.substr(csv.find(',', at));
  }
  const CliRun run = RunCli("stream " + bad +
                            " --sensor-set fresh --create-sensor-set --speed max "
                            "--calibration " +
                            sim + "/calibration.json --server " + address_);
  EXPECT_EQ(run.exit_code, 1) << run.out;
  EXPECT_NE(run.out.find("line " + std::to_string(line)), std::string::npos) << run.out;
  EXPECT_EQ(RunCli("sensor-set get fresh --server " + address_).exit_code, 4);
}

TEST(CliStreamNoServer, UnreachableServerExitsWithThree) {
  const auto dir =
      fs::temp_directory_path() / ("accelpos_cli_stream_none_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  ASSERT_EQ(RunCli("sim --scenario thesis --seed 4 --duration 10 --out " + dir.string()).exit_code,
            0);
  // Port 1 on loopback: nothing listens there.
  const CliRun run = RunCli("stream " + dir.string() +
                            "/recording.csv --sensor-set x --server 127.0.0.1:1 --speed max");
  EXPECT_EQ(run.exit_code, 3) << run.out;
  fs::remove_all(dir);
}

}  // namespace

// `accelpos-server --log-format json`: every stderr line of a session's life is one JSON
// object with ts, level, msg, and the session's events carry its id and sensor set.
TEST_F(CliStream, ServerLogsOneJsonObjectPerLineWithTheSessionId) {
  StopServer();
  const std::string log = (dir_ / "server.log").string();
  server_.set_stderr_path(log);
  ASSERT_NO_FATAL_FAILURE(StartServer({"--log-format", "json"}));
  const std::string sim = (dir_ / "sim").string();
  ASSERT_EQ(RunCli("sim --scenario thesis --seed 4 --duration 10 --out " + sim).exit_code, 0);
  const CliRun run =
      RunCli("stream " + sim + "/recording.csv --sensor-set logged --server " + address_ +
             " --speed max --create-sensor-set --json --calibration " + sim + "/calibration.json");
  ASSERT_EQ(run.exit_code, 0) << run.out;
  const CliRun sessions = RunCli("sessions list --sensor-set logged --json --server " + address_);
  ASSERT_EQ(sessions.exit_code, 0) << sessions.out;
  const std::string id =
      nlohmann::json::parse(LastLine(sessions.out)).at("session_id").get<std::string>();
  StopServer();  // SIGTERM: the shutdown line is written too

  std::istringstream lines(accelpos::cli_testing::ReadFileBytes(log));
  std::vector<std::string> messages;
  for (std::string line; std::getline(lines, line);) {
    const auto event = nlohmann::json::parse(line, nullptr, /*allow_exceptions=*/false);
    ASSERT_TRUE(event.is_object()) << "not a JSON object: " << line;
    ASSERT_TRUE(event.contains("ts") && event.contains("level") && event.contains("msg")) << line;
    // RFC 3339 UTC with milliseconds: 2026-12-14T04:36:51.123Z.
    const std::string ts = event.at("ts").get<std::string>();
    EXPECT_EQ(ts.size(), 24u) << ts;
    EXPECT_EQ(ts.back(), 'Z') << ts;
    const std::string msg = event.at("msg").get<std::string>();
    messages.push_back(msg);
    if (msg == "session opened" || msg == "session closed") {
      EXPECT_EQ(event.value("session", ""), id) << line;
      EXPECT_EQ(event.value("sensor_set", ""), "logged") << line;
    }
  }
  for (const char* expected : {"session opened", "session closed", "shutting down"}) {
    EXPECT_NE(std::find(messages.begin(), messages.end(), expected), messages.end())
        << expected << " was not logged";
  }
}

TEST_F(CliStream, ServerRefusesAnUnknownLogFormatNamingTheFlag) {
  const std::string command =
      accelpos::cli_testing::ServerPath() + " --log-format xml --db " + (dir_ / "x.db").string();
  std::string out;
  std::array<char, 512> buf{};
  std::FILE* p = popen((command + " 2>&1").c_str(), "r");
  ASSERT_NE(p, nullptr);
  while (std::fgets(buf.data(), buf.size(), p)) out += buf.data();
  const int status = pclose(p);
  EXPECT_EQ(WEXITSTATUS(status), 2) << out;
  EXPECT_NE(out.find("--log-format: 'xml' is not text or json"), std::string::npos) << out;
}
