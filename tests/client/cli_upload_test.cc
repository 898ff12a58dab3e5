// `accelpos upload` as a subprocess against the real `accelpos-server` binary (a subprocess on
// an ephemeral loopback port with a real SQLite file): its --json contract (the last line is
// what `accelpos solve --json` prints for the same file and calibration) and its exit codes.
#include <gtest/gtest.h>

#include <array>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>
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

class CliUpload : public accelpos::cli_testing::CliServerTest {
 protected:
  CliUpload() : CliServerTest("accelpos_cli_upload") {}
  void SetUp() override {
    CliServerTest::SetUp();
    ASSERT_NO_FATAL_FAILURE(StartServer());
    sim_ = (dir_ / "sim").string();
    ASSERT_EQ(RunCli("sim --scenario thesis --seed 5 --duration 30 --out " + sim_).exit_code, 0);
  }
  std::string sim_;
};

TEST_F(CliUpload, JsonLastLineEqualsSolveOnTheSameFile) {
  const std::string files =
      sim_ + "/recording.csv --calibration " + sim_ + "/calibration_perturbed.json --json";
  const CliRun solve = RunCli("solve " + files);
  ASSERT_EQ(solve.exit_code, 0) << solve.out;
  const CliRun upload =
      RunCli("upload " + files + " --sensor-set cli-up --create-sensor-set --server " + address_);
  ASSERT_EQ(upload.exit_code, 0) << upload.out;
  EXPECT_EQ(LastLine(upload.out), LastLine(solve.out));
  EXPECT_EQ(nlohmann::json::parse(LastLine(upload.out)).at("method"), "batch-ls");
  // The refinement report came first, as solve prints it.
  EXPECT_NE(upload.out.find("\"accepted\""), std::string::npos) << upload.out;
}

TEST_F(CliUpload, FirstMethodIsPrintedLast) {
  const CliRun upload = RunCli("upload " + sim_ + "/recording.csv --calibration " + sim_ +
                               "/calibration.json --method rls --method norm --json "
                               "--sensor-set cli-m --create-sensor-set --server " +
                               address_);
  ASSERT_EQ(upload.exit_code, 0) << upload.out;
  EXPECT_EQ(nlohmann::json::parse(LastLine(upload.out)).at("method"), "rls");
  EXPECT_NE(upload.out.find("\"method\":\"norm\""), std::string::npos) << upload.out;
}

// The convergence history comes before the results: the streaming engine's estimates (one per
// --history-every s of data, plus state changes and its last) and its convergence changes, as
// `accelpos stream --json` event lines; the last estimate is the final result.
TEST_F(CliUpload, JsonPrintsTheConvergenceHistoryBeforeTheResult) {
  constexpr double kEveryS = 2.0;
  const CliRun upload = RunCli("upload " + sim_ + "/recording.csv --calibration " + sim_ +
                               "/calibration.json --method rls --method batch-ls --json "
                               "--history-every 2 --sensor-set cli-h --create-sensor-set "
                               "--server " +
                               address_);
  ASSERT_EQ(upload.exit_code, 0) << upload.out;
  std::vector<nlohmann::json> estimates;
  int changes = 0, results_seen = 0;
  std::istringstream lines(upload.out);
  for (std::string line; std::getline(lines, line);) {
    // stderr is interleaved: the proposed calibration versions' line.
    if (line.rfind("accelpos upload: ", 0) == 0) continue;
    const auto j = nlohmann::json::parse(line, nullptr, false);
    ASSERT_FALSE(j.is_discarded()) << line;
    if (j.contains("method")) ++results_seen;
    if (j.value("event", "") == "estimate") {
      EXPECT_EQ(results_seen, 0) << "history after a result: " << line;
      EXPECT_EQ(j.at("engine"), "rls");
      estimates.push_back(j);
    }
    if (j.value("event", "") == "convergence") ++changes;
  }
  EXPECT_EQ(results_seen, 2);
  EXPECT_GT(changes, 0) << upload.out;
  // 30 s of data: about 15 estimates at 2 s, at most one more per state change and the last.
  ASSERT_GE(estimates.size(), 10u) << upload.out;
  EXPECT_LE(estimates.size(), static_cast<std::size_t>(30 / kEveryS) + changes + 2);
  for (std::size_t i = 1; i < estimates.size(); ++i) {
    EXPECT_GT(estimates[i]["t_s"].get<double>(), estimates[i - 1]["t_s"].get<double>());
  }
  // The rls result line (not last: batch-ls is second and so printed first, rls last).
  const auto rls = nlohmann::json::parse(LastLine(upload.out));
  ASSERT_EQ(rls.at("method"), "rls");
  constexpr double kSameNumber = 1e-12;  // the same double through two JSON writers
  EXPECT_NEAR(estimates.back()["distance_a1_a2_m"].get<double>(),
              rls.at("distance_a1_a2_m").get<double>(), kSameNumber);

  const CliRun none = RunCli("upload " + sim_ + "/recording.csv --calibration " + sim_ +
                             "/calibration.json --method rls --json --no-history "
                             "--sensor-set cli-h --server " +
                             address_);
  ASSERT_EQ(none.exit_code, 0) << none.out;
  EXPECT_EQ(none.out.find("\"event\""), std::string::npos) << none.out;
  // Text view: a heading and far fewer lines than the JSON (one per 10 s per engine).
  const CliRun text =
      RunCli("upload " + sim_ + "/recording.csv --calibration " + sim_ +
             "/calibration.json --method rls --sensor-set cli-h --server " + address_);
  ASSERT_EQ(text.exit_code, 0) << text.out;
  EXPECT_NE(text.out.find("convergence history:"), std::string::npos) << text.out;
}

// The JSON lines of `upload --json` (refinement report, convergence history with its state
// changes and calibration updates in the pipeline's order, results) are those of `solve --json`
// on the same file: the two share the core pipeline and the event printers. The refined
// calibration is proposed on the sensor set (on stderr, so the last line stays the result).
TEST_F(CliUpload, JsonLinesEqualSolveWithCalibrationUpdatesInOrder) {
  // 60 s: the 30 s recording has too few holds for a streaming refinement update.
  const std::string sim = (dir_ / "sim60").string();
  ASSERT_EQ(RunCli("sim --scenario thesis --seed 7 --duration 60 --out " + sim).exit_code, 0);
  const std::string files = sim + "/recording.csv --calibration " + sim +
                            "/calibration_perturbed.json --method rls --json";
  const CliRun solve = RunCli("solve " + files);
  ASSERT_EQ(solve.exit_code, 0) << solve.out;
  const CliRun upload =
      RunCli("upload " + files + " --sensor-set cli-u --create-sensor-set --server " + address_);
  ASSERT_EQ(upload.exit_code, 0) << upload.out;
  auto json_lines = [](const std::string& out) {
    std::vector<std::string> lines;
    std::istringstream in(out);
    for (std::string line; std::getline(in, line);) {
      if (!line.empty() && line[0] == '{') lines.push_back(line);
    }
    return lines;
  };
  const std::vector<std::string> expected = json_lines(solve.out);
  int updates = 0;
  for (const std::string& line : expected) {
    updates += nlohmann::json::parse(line).value("event", "") == "calibration_update";
  }
  // The perturbed calibration makes the refinement put updates in force: the ordering is tested.
  EXPECT_GT(updates, 0) << solve.out;
  EXPECT_EQ(json_lines(upload.out), expected);
  EXPECT_NE(upload.out.find("refined calibration was proposed as"), std::string::npos)
      << upload.out;
}

TEST_F(CliUpload, UnknownSensorSetIsRefusedWithExitCodeFour) {
  const CliRun run = RunCli("upload " + sim_ + "/recording.csv --sensor-set nobody --server " +
                            address_ + " --calibration " + sim_ + "/calibration.json");
  EXPECT_EQ(run.exit_code, 4) << run.out;
  EXPECT_NE(run.out.find("nobody"), std::string::npos) << run.out;
}

TEST_F(CliUpload, MalformedCsvExitsWithOneAndSendsNothing) {
  const std::string csv = accelpos::cli_testing::ReadFileBytes(sim_ + "/recording.csv");
  // The first data row after the comments and the column header.
  std::size_t at = 0;
  int line = 1;
  while (csv[at] == '#') {
    at = csv.find('\n', at) + 1;
    ++line;
  }
  at = csv.find('\n', at) + 1;
  ++line;
  const std::string bad = (dir_ / "bad.csv").string();
  {
    std::FILE* f = std::fopen(bad.c_str(), "w");
    ASSERT_NE(f, nullptr);
    const std::string text = csv.substr(0, at) + "zz" + csv.substr(csv.find(',', at));
    std::fwrite(text.data(), 1, text.size(), f);
    std::fclose(f);
  }
  const CliRun run = RunCli("upload " + bad + " --sensor-set fresh --create-sensor-set --server " +
                            address_ + " --calibration " + sim_ + "/calibration.json");
  EXPECT_EQ(run.exit_code, 1) << run.out;
  EXPECT_NE(run.out.find("line " + std::to_string(line)), std::string::npos) << run.out;
  // Nothing reached the server: the sensor set it would have created does not exist.
  EXPECT_EQ(RunCli("sensor-set get fresh --server " + address_).exit_code, 4);
}

TEST_F(CliUpload, UnknownMethodIsAUsageError) {
  const CliRun run = RunCli("upload " + sim_ + "/recording.csv --sensor-set x --method magic " +
                            "--server " + address_);
  EXPECT_EQ(run.exit_code, 2) << run.out;
}

TEST(CliUploadNoServer, UnreachableServerExitsWithThree) {
  const auto dir =
      fs::temp_directory_path() / ("accelpos_cli_upload_none_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string file = (dir / "r.csv").string();
  std::FILE* f = std::fopen(file.c_str(), "w");
  ASSERT_NE(f, nullptr);
  std::fputs("t,a1x,a1y,a2x,a2y,gyro\n0,0,0,0,0,0\n", f);
  std::fclose(f);
  // Port 1 on loopback: nothing listens there.
  const CliRun run = RunCli("upload " + file + " --sensor-set x --server 127.0.0.1:1 --timeout 2");
  EXPECT_EQ(run.exit_code, 3) << run.out;
  fs::remove_all(dir);
}

}  // namespace

// Two stored calibrations (v1 every component the truth, v2 the perturbed one): the upload
// starts from the versions in force (v2) by default and from the versions it names with
// --calibration-version, and says which it used; the results equal `solve` with the matching
// file (both --no-refine, so the starting calibration alone decides them). The simulator's
// calibration files name their sensor set "sim-thesis", which Put checks.
TEST_F(CliUpload, CalibrationVersionChoosesTheStoredVersions) {
  const std::string server = " --server " + address_;
  ASSERT_EQ(RunCli("sensor-set create sim-thesis --units volts" + server).exit_code, 0);
  ASSERT_EQ(
      RunCli("calib put " + sim_ + "/calibration.json --sensor-set sim-thesis" + server).exit_code,
      0);
  ASSERT_EQ(
      RunCli("calib put " + sim_ + "/calibration_perturbed.json --sensor-set sim-thesis" + server)
          .exit_code,
      0);
  const CliRun listed = RunCli("calib list --sensor-set sim-thesis --json" + server);
  ASSERT_EQ(listed.exit_code, 0) << listed.out;
  std::string all_v1;
  const nlohmann::json list = nlohmann::json::parse(LastLine(listed.out));
  for (const auto& v : list.at("in_force")) {
    EXPECT_EQ(v.at("version"), 2) << v.dump();
    all_v1 += " --calibration-version " + v.at("component").get<std::string>() + "=1";
  }
  ASSERT_FALSE(all_v1.empty()) << listed.out;

  auto distances = [](const CliRun& run) {
    const auto j = nlohmann::json::parse(LastLine(run.out));
    return std::vector<double>{j.at("distance_a1_a2_m").get<double>(),
                               j.at("distance_joint_a1_m").get<double>(),
                               j.at("distance_joint_a2_m").get<double>()};
  };
  const std::string rec = sim_ + "/recording.csv --no-refine --method batch-ls";
  const CliRun solve_true =
      RunCli("solve " + rec + " --json --calibration " + sim_ + "/calibration.json");
  const CliRun solve_perturbed =
      RunCli("solve " + rec + " --json --calibration " + sim_ + "/calibration_perturbed.json");
  ASSERT_EQ(solve_true.exit_code, 0) << solve_true.out;
  ASSERT_EQ(solve_perturbed.exit_code, 0) << solve_perturbed.out;
  ASSERT_NE(distances(solve_true), distances(solve_perturbed));  // the choice matters

  const CliRun in_force = RunCli("upload " + rec + " --sensor-set sim-thesis --json" + server);
  ASSERT_EQ(in_force.exit_code, 0) << in_force.out;
  EXPECT_EQ(distances(in_force), distances(solve_perturbed)) << in_force.out;

  const CliRun chosen = RunCli("upload " + rec + " --sensor-set sim-thesis" + all_v1 + server);
  ASSERT_EQ(chosen.exit_code, 0) << chosen.out;
  EXPECT_NE(chosen.out.find("stored calibration used: "), std::string::npos) << chosen.out;
  EXPECT_EQ(chosen.out.find(" v2"), std::string::npos) << chosen.out;
  EXPECT_EQ(distances(chosen), distances(solve_true)) << chosen.out;

  const CliRun unknown = RunCli(
      "upload " + rec + " --sensor-set sim-thesis --calibration-version gyro.offset=9" + server);
  EXPECT_EQ(unknown.exit_code, 4) << unknown.out;
  EXPECT_NE(unknown.out.find("gyro.offset"), std::string::npos) << unknown.out;
  EXPECT_EQ(RunCli("upload " + rec + " --sensor-set sim-thesis --calibration-version gyro.offset" +
                   server)
                .exit_code,
            2);
  EXPECT_EQ(
      RunCli("upload " + rec + " --sensor-set sim-thesis --calibration-version gyro.offset=1 " +
             "--calibration " + sim_ + "/calibration.json" + server)
          .exit_code,
      2);
}
