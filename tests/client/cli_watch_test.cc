// `accelpos watch` as a subprocess against the real `accelpos-server` binary (a subprocess on an
// ephemeral loopback port with a real SQLite file) while `accelpos stream` feeds the session:
// it follows the session to its close and ends with the same result line; its exit codes.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <string>
#include <thread>

#include <sys/wait.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include "tests/client/cli_testing.h"

namespace {

namespace fs = std::filesystem;
using accelpos::cli_testing::CliRun;
using accelpos::cli_testing::LastLine;
using accelpos::cli_testing::RunCli;

class CliWatch : public accelpos::cli_testing::CliServerTest {
 protected:
  CliWatch() : CliServerTest("accelpos_cli_watch") {}
  void SetUp() override {
    CliServerTest::SetUp();
    ASSERT_NO_FATAL_FAILURE(StartServer());
  }
};

TEST_F(CliWatch, FollowsAStreamedSessionToItsResult) {
  const std::string sim = (dir_ / "sim").string();
  ASSERT_EQ(RunCli("sim --scenario thesis --seed 4 --duration 30 --out " + sim).exit_code, 0);
  // 30 s of data at 5x: about 6 s of streaming, time enough for the watcher to attach.
  const std::string log = (dir_ / "stream.txt").string();
  const std::string cmd = accelpos::cli_testing::CliPath() + " stream " + sim +
                          "/recording.csv --sensor-set watched --speed 5 --create-sensor-set "
                          "--json --calibration " +
                          sim + "/calibration.json --server " + address_ + " > " + log + " 2>&1";
  const pid_t gateway = accelpos::cli_testing::SpawnShell(cmd);
  ASSERT_GT(gateway, 0);
  // Until the gateway has opened its session, watching its sensor set is NOT_FOUND (4); a
  // bounded number of attempts, 100 ms apart (the open takes a fraction of a second).
  constexpr int kAttempts = 40;
  CliRun watch;
  for (int i = 0; i < kAttempts; ++i) {
    watch = RunCli("watch --sensor-set watched --json --server " + address_);
    if (watch.exit_code != 4) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  int status = 0;
  waitpid(gateway, &status, 0);
  const std::string streamed = accelpos::cli_testing::ReadFileBytes(log);
  ASSERT_TRUE(WIFEXITED(status)) << streamed;
  ASSERT_EQ(WEXITSTATUS(status), 0) << streamed;
  ASSERT_EQ(watch.exit_code, 0) << watch.out;
  // The session it followed, estimates on the way, and the gateway's final result last.
  const auto opened = nlohmann::json::parse(watch.out.substr(0, watch.out.find('\n')));
  EXPECT_EQ(opened.at("event"), "opened");
  EXPECT_NE(streamed.find(opened.at("session_id").get<std::string>()), std::string::npos);
  EXPECT_NE(watch.out.find("\"event\":\"estimate\""), std::string::npos) << watch.out;
  EXPECT_EQ(LastLine(watch.out), LastLine(streamed));
  EXPECT_EQ(nlohmann::json::parse(LastLine(watch.out)).at("method"), "rls");
}

// A server restart in mid-session: the gateway resumes, the watcher re-watches the session by
// id and still ends with the gateway's final result.
TEST_F(CliWatch, FollowsTheSessionThroughAServerRestart) {
  StopServer();
  ASSERT_NO_FATAL_FAILURE(StartServer({"--checkpoint-every", "1"}));
  const std::string sim = (dir_ / "sim").string();
  ASSERT_EQ(RunCli("sim --scenario thesis --seed 9 --duration 30 --out " + sim).exit_code, 0);
  const std::string cli = accelpos::cli_testing::CliPath();
  const std::string stream_log = (dir_ / "stream.txt").string();
  const std::string watch_log = (dir_ / "watch.txt").string();
  using accelpos::cli_testing::SpawnShell;
  const pid_t gateway =
      SpawnShell(cli + " stream " + sim + "/recording.csv --sensor-set restarted --speed 3 " +
                 "--create-sensor-set --json --calibration " + sim + "/calibration.json --server " +
                 address_ + " > " + stream_log + " 2>&1");
  ASSERT_GT(gateway, 0);
  // Until the gateway has opened its session, watching the set is NOT_FOUND (4): retry.
  const pid_t watcher =
      SpawnShell("i=0; while [ $i -lt 50 ]; do " + cli +
                 " watch --sensor-set restarted --json --server " + address_ + " >> " + watch_log +
                 " 2>&1; c=$?; [ $c -ne 4 ] && exit $c; i=$((i+1)); " + "sleep 0.1; done; exit 4");
  ASSERT_GT(watcher, 0);
  // Restart once the watcher has attached (its first line is the "opened" event), which must
  // happen while the gateway still streams (30 s of data at 3× speed: 10 s). Each attempt's
  // output is appended, so a failure shows them all. This test failed under load (sessions 20
  // and 21) when the watcher's first re-watch reached the old server while it drained: that
  // call ended CANCELLED, which the watcher did not retry; it exited 4 and the shell loop's
  // fresh watches found no live session. The gateway meanwhile took 9 s to resume (the channel
  // stuck on its last connect error). Both are fixed in client/ (net_watch.cc, WaitToRetry).
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(8);
  while (accelpos::cli_testing::ReadFileBytes(watch_log).find("opened") == std::string::npos &&
         std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_NE(accelpos::cli_testing::ReadFileBytes(watch_log).find("opened"), std::string::npos)
      << "the watcher did not attach within 8 s";
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  // The restart must fall inside the stream: a gateway already done leaves nothing to resume.
  int early_status = 0;
  ASSERT_EQ(waitpid(gateway, &early_status, WNOHANG), 0)
      << "the gateway finished before the restart:\n"
      << accelpos::cli_testing::ReadFileBytes(stream_log);
  const std::string address = address_;
  StopServer();
  ASSERT_NO_FATAL_FAILURE(StartServer({"--checkpoint-every", "1"}, address));
  int status = 0;
  waitpid(gateway, &status, 0);
  const std::string streamed = accelpos::cli_testing::ReadFileBytes(stream_log);
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << streamed;
  waitpid(watcher, &status, 0);
  const std::string watched = accelpos::cli_testing::ReadFileBytes(watch_log);
  ASSERT_TRUE(WIFEXITED(status)) << watched;
  ASSERT_EQ(WEXITSTATUS(status), 0) << watched << "\nthe gateway's output:\n" << streamed;
  EXPECT_NE(watched.find("again"), std::string::npos) << watched;  // it did lose the server
  EXPECT_EQ(LastLine(watched), LastLine(streamed));
}

TEST_F(CliWatch, UnknownSessionExitsWithFourAndNoTargetIsAUsageError) {
  const CliRun unknown = RunCli("watch s-0000000000000000 --server " + address_);
  EXPECT_EQ(unknown.exit_code, 4) << unknown.out;
  EXPECT_NE(unknown.out.find("s-0000000000000000"), std::string::npos) << unknown.out;
  EXPECT_EQ(RunCli("watch --server " + address_).exit_code, 2);
  EXPECT_EQ(RunCli("watch s-1 --sensor-set x --server " + address_).exit_code, 2);
}

TEST(CliWatchNoServer, UnreachableServerExitsWithThree) {
  // Port 1 on loopback: nothing listens there.
  const CliRun run = RunCli("watch --sensor-set x --server 127.0.0.1:1 --timeout 2");
  EXPECT_EQ(run.exit_code, 3) << run.out;
}

}  // namespace
