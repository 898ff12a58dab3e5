// `accelpos calib get|list|history|put|accept|pin`, `calib compute --store` and
// `accelpos sensor-set create|get|list` as subprocesses against the real `accelpos-server`
// binary (a subprocess on an ephemeral loopback port with a real SQLite file): their --json
// contract (one object per line, the last line the result), the history with provenance, and
// the exit codes (2 usage, 1 unreadable input, 3 unreachable, 4 refused). The local
// `calib compute` keeps working beside them.
#include <gtest/gtest.h>

#include <array>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>

#include <sys/wait.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include "tests/client/cli_testing.h"

namespace {

namespace fs = std::filesystem;
using accelpos::cli_testing::CliRun;
using accelpos::cli_testing::LastLine;
using accelpos::cli_testing::RunCli;
using nlohmann::json;

// Every non-empty line of a --json run parses as a JSON object.
bool EveryLineIsAJsonObject(const std::string& out, std::string* bad) {
  std::istringstream in(out);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    const json j = json::parse(line, nullptr, false);
    if (j.is_discarded() || !j.is_object()) {
      *bad = line;
      return false;
    }
  }
  return true;
}

class CliCalibNet : public accelpos::cli_testing::CliServerTest {
 protected:
  CliCalibNet() : CliServerTest("accelpos_cli_calib") {}
  void SetUp() override {
    CliServerTest::SetUp();
    ASSERT_NO_FATAL_FAILURE(StartServer());
  }
  // `accelpos ARGS --server ADDRESS`.
  CliRun Run(const std::string& args) { return RunCli(args + " --server " + address_); }
  // 20 s of the gyro_static calibration scenario (volts) as a recording file.
  std::string SimulateGyroStatic() {
    const std::string sim = (dir_ / "gyro_static").string();
    EXPECT_EQ(RunCli("sim --scenario gyro_static --duration 20 --seed 5 --out " + sim).exit_code,
              0);
    return sim + "/recording.csv";
  }
};

TEST_F(CliCalibNet, SensorSetCreateGetList) {
  const CliRun created =
      Run("sensor-set create rig-1 --units volts --description bench --sensor a1:ADXL203:77 "
          "--sensor gyro:ADXRS614 --json");
  ASSERT_EQ(created.exit_code, 0) << created.out;
  const json set = json::parse(LastLine(created.out));
  EXPECT_EQ(set.at("id"), "rig-1");
  EXPECT_EQ(set.at("units"), "volts");
  ASSERT_EQ(set.at("sensors").size(), 2u);
  EXPECT_EQ(set.at("sensors")[0].at("serial"), "77");
  EXPECT_EQ(set.at("sensors")[1].at("model"), "ADXRS614");

  EXPECT_EQ(Run("sensor-set create rig-1").exit_code, 4);  // ALREADY_EXISTS
  ASSERT_EQ(Run("sensor-set create rig-0 --units si").exit_code, 0);
  const CliRun got = Run("sensor-set get rig-1 --json");
  ASSERT_EQ(got.exit_code, 0) << got.out;
  EXPECT_EQ(json::parse(LastLine(got.out)).at("description"), "bench");
  const CliRun list = Run("sensor-set list --json");
  ASSERT_EQ(list.exit_code, 0) << list.out;
  std::string bad;
  EXPECT_TRUE(EveryLineIsAJsonObject(list.out, &bad)) << bad;
  const json all = json::parse(LastLine(list.out)).at("sensor_sets");
  ASSERT_EQ(all.size(), 2u);
  EXPECT_EQ(all[0].at("id"), "rig-0");
  const CliRun missing = Run("sensor-set get nobody");
  EXPECT_EQ(missing.exit_code, 4);
  EXPECT_NE(missing.out.find("nobody"), std::string::npos) << missing.out;
  EXPECT_EQ(Run("sensor-set create x --units furlongs").exit_code, 2);
}

TEST_F(CliCalibNet, ComputeStoreAcceptPutHistoryPinAndGet) {
  const std::string recording = SimulateGyroStatic();
  ASSERT_EQ(Run("sensor-set create g --units volts").exit_code, 0);

  const CliRun computed =
      Run("calib compute gyro-offset " + recording + " --store --sensor-set g --json");
  ASSERT_EQ(computed.exit_code, 0) << computed.out;
  std::string bad;
  EXPECT_TRUE(EveryLineIsAJsonObject(computed.out, &bad)) << bad;
  const json result = json::parse(LastLine(computed.out));
  ASSERT_EQ(result.at("proposed").size(), 1u);
  const json proposed = result.at("proposed")[0];
  EXPECT_EQ(proposed.at("component"), "gyro.offset");
  EXPECT_EQ(proposed.at("version"), 1);
  EXPECT_EQ(proposed.at("status"), "proposed");
  EXPECT_EQ(proposed.at("recording_file"), "recording.csv");
  EXPECT_EQ(proposed.at("provenance").at("recording_sha256").get<std::string>().size(), 64u);
  EXPECT_GT(result.at("samples").get<int>(), 0);
  const double computed_offset = proposed.at("value").at("offset").get<double>();

  const CliRun listed = Run("calib list --sensor-set g --proposed --json");
  ASSERT_EQ(listed.exit_code, 0) << listed.out;
  const json list = json::parse(LastLine(listed.out));
  EXPECT_TRUE(list.at("in_force").empty());
  ASSERT_EQ(list.at("proposed").size(), 1u);

  const CliRun accepted = Run("calib accept gyro.offset 1 --sensor-set g --json");
  ASSERT_EQ(accepted.exit_code, 0) << accepted.out;
  EXPECT_EQ(json::parse(LastLine(accepted.out)).at("status"), "accepted");

  const CliRun put =
      Run("calib put --sensor-set g --component gyro.offset --value '{\"offset\": 2.5}' --json");
  ASSERT_EQ(put.exit_code, 0) << put.out;
  EXPECT_EQ(json::parse(LastLine(put.out)).at("versions")[0].at("version"), 2);

  // History: each version with its provenance and what changed since the previous one.
  const CliRun history = Run("calib history --sensor-set g --component gyro.offset --json");
  ASSERT_EQ(history.exit_code, 0) << history.out;
  EXPECT_TRUE(EveryLineIsAJsonObject(history.out, &bad)) << bad;
  const json versions = json::parse(LastLine(history.out)).at("history");
  ASSERT_EQ(versions.size(), 2u);
  EXPECT_FALSE(versions[0].at("provenance").at("method").get<std::string>().empty());
  EXPECT_TRUE(versions[0].at("changes").empty());
  EXPECT_EQ(versions[1].at("changes").at("offset").at("from").get<double>(), computed_offset);
  EXPECT_EQ(versions[1].at("changes").at("offset").at("to").get<double>(), 2.5);
  const CliRun human = Run("calib history --sensor-set g");
  ASSERT_EQ(human.exit_code, 0) << human.out;
  EXPECT_NE(human.out.find("gyro.offset"), std::string::npos) << human.out;
  EXPECT_NE(human.out.find("offset: "), std::string::npos) << human.out;
  EXPECT_NE(human.out.find("by CalibrationService.Compute"), std::string::npos) << human.out;

  // Pinned at the computed version, the file that `get --out` writes holds that value.
  const CliRun pinned = Run("calib pin gyro.offset 1 --sensor-set g --json");
  ASSERT_EQ(pinned.exit_code, 0) << pinned.out;
  EXPECT_EQ(json::parse(LastLine(pinned.out)).at("in_force").at("version"), 1);
  const std::string file = (dir_ / "cal.json").string();
  const CliRun got = Run("calib get --sensor-set g --out " + file);
  ASSERT_EQ(got.exit_code, 0) << got.out;
  const json cal = json::parse(accelpos::cli_testing::ReadFileBytes(file));
  EXPECT_EQ(cal.at("gyro").at("offset").get<double>(), computed_offset);
  const CliRun unpinned = Run("calib pin gyro.offset --unpin --sensor-set g --json");
  ASSERT_EQ(unpinned.exit_code, 0) << unpinned.out;
  EXPECT_EQ(json::parse(LastLine(unpinned.out)).at("in_force").at("version"), 2);
  const CliRun component = Run("calib get --sensor-set g --component gyro.offset --json");
  ASSERT_EQ(component.exit_code, 0) << component.out;
  EXPECT_EQ(json::parse(LastLine(component.out)).at("value").at("offset"), 2.5);
}

TEST_F(CliCalibNet, UsageRefusalAndUnreadableInputExitCodes) {
  const std::string recording = SimulateGyroStatic();
  ASSERT_EQ(Run("sensor-set create g --units volts").exit_code, 0);
  // Refused by the server: 4.
  EXPECT_EQ(Run("calib get --sensor-set nobody").exit_code, 4);
  EXPECT_EQ(Run("calib accept gyro.offset 9 --sensor-set g").exit_code, 4);
  EXPECT_EQ(
      Run("calib compute gyro-offset " + recording + " --store --sensor-set nobody").exit_code, 4);
  // Usage: 2 (nothing sent).
  EXPECT_EQ(Run("calib compute gyro-wobble " + recording + " --store --sensor-set g").exit_code, 2);
  EXPECT_EQ(Run("calib compute gyro-offset " + recording + " --store").exit_code, 2);
  EXPECT_EQ(
      Run("calib put --sensor-set g --component gyro.offset --value '{\"offset\":'").exit_code, 2);
  EXPECT_EQ(RunCli("calib").exit_code, 2);
  // Files that do not parse: 1, and nothing reached the server.
  const std::string broken = (dir_ / "broken.json").string();
  ASSERT_EQ(std::system(("echo '{\"gyro\": ' > " + broken).c_str()), 0);
  EXPECT_EQ(Run("calib put " + broken + " --sensor-set g").exit_code, 1);
  const std::string bad_csv = (dir_ / "bad.csv").string();
  ASSERT_EQ(std::system(("printf 't,gyro\\n0,1\\n0.1,x\\n' > " + bad_csv).c_str()), 0);
  const CliRun bad = Run("calib compute gyro-offset " + bad_csv + " --store --sensor-set g");
  EXPECT_EQ(bad.exit_code, 1) << bad.out;
  EXPECT_NE(bad.out.find("line 3"), std::string::npos) << bad.out;
  const CliRun history = Run("calib history --sensor-set g --json");
  ASSERT_EQ(history.exit_code, 0) << history.out;
  EXPECT_TRUE(json::parse(LastLine(history.out)).at("history").empty());
  // Unreachable: 3 (port 1 on loopback: nothing listens there).
  EXPECT_EQ(RunCli("calib list --sensor-set g --timeout 2 --server 127.0.0.1:1").exit_code, 3);
}

TEST_F(CliCalibNet, LocalComputeStillWritesACalibrationFile) {
  const std::string recording = SimulateGyroStatic();
  const std::string out = (dir_ / "local.json").string();
  const CliRun run = RunCli("calib compute gyro-offset " + recording + " --out " + out);
  ASSERT_EQ(run.exit_code, 0) << run.out;
  const json cal = json::parse(accelpos::cli_testing::ReadFileBytes(out));
  EXPECT_TRUE(cal.at("gyro").contains("offset"));
  EXPECT_EQ(RunCli("calib compute gyro-offset " + recording).exit_code, 2);  // no --out
  EXPECT_EQ(RunCli("calib compute gyro-offset " + recording + " --out " + out + " --sensor-set g")
                .exit_code,
            2);  // --sensor-set without --store
}

}  // namespace
