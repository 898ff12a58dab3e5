// `accelpos calib compute KIND RECORDING [--calibration EXISTING] --out FILE` as a subprocess
// (computed locally, no server): the output is a calibration file that merges into the
// existing one, the report is written, and bad input gives the documented exit codes.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>

#include <unistd.h>
#include <nlohmann/json.hpp>

#include "core/io/calibration_json.h"
#include "tests/client/cli_testing.h"

namespace {

namespace fs = std::filesystem;

using accelpos::cli_testing::CliRun;
using accelpos::cli_testing::LastLine;
using accelpos::cli_testing::RunCli;

class CliCalibCompute : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("accelpos_cli_calib_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    // Volts, so --calibration converts; seed 2 of the cw/ccw scenario and 90 s of the static
    // gyro (the noise model needs a static period of ≥ 60 s).
    const CliRun pairs =
        RunCli("sim --scenario cw_ccw_pairs --seed 2 --out " + (dir_ / "pairs").string());
    ASSERT_EQ(pairs.exit_code, 0) << pairs.out;
    const CliRun gs = RunCli("sim --scenario gyro_static --duration 90 --seed 4 --out " +
                             (dir_ / "static").string());
    ASSERT_EQ(gs.exit_code, 0) << gs.out;
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }
  static std::string Path(const std::string& rel) { return (dir_ / rel).string(); }
  static fs::path dir_;
};
fs::path CliCalibCompute::dir_;

nlohmann::json ReadJson(const std::string& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in);
}

TEST_F(CliCalibCompute, IntegralCorrectionMergesIntoTheExistingCalibration) {
  const std::string out = Path("pairs/computed.json"), report = Path("pairs/report.json");
  const CliRun run = RunCli("calib compute integral-correction " + Path("pairs/recording.csv") +
                            " --calibration " + Path("pairs/calibration_perturbed.json") +
                            " --out " + out + " --report " + report);
  ASSERT_EQ(run.exit_code, 0) << run.out;
  auto computed = accelpos::ReadCalibrationFile(out);
  ASSERT_TRUE(computed.ok()) << computed.status().ToString();
  auto start = accelpos::ReadCalibrationFile(Path("pairs/calibration_perturbed.json"));
  ASSERT_TRUE(start.ok());
  const nlohmann::json truth = ReadJson(Path("pairs/truth.json"));
  ASSERT_TRUE(computed->gyro.has_value());
  // issue #4's accuracy target for the integral correction (the library reaches 0.13 mV on
  // seeds 1–3); the perturbed start is 2–4 mV off, so this also shows the offset moved.
  constexpr double kOffsetTolerance_v = 0.5e-3;
  const double truth_offset = truth.at("gyro").at("offset_at_t0_v").get<double>();
  EXPECT_NEAR(computed->gyro->offset, truth_offset, kOffsetTolerance_v);
  EXPECT_GT(std::abs(start->gyro->offset - truth_offset), kOffsetTolerance_v);
  EXPECT_TRUE(computed->gyro->offset_provenance.has_value());
  // Merged: the components this KIND does not compute are the existing file's.
  EXPECT_TRUE(computed->accelerometers == start->accelerometers);
  EXPECT_DOUBLE_EQ(computed->gyro->sensitivity_per_rad_s, start->gyro->sensitivity_per_rad_s);
  EXPECT_TRUE(fs::exists(report));
  EXPECT_TRUE(ReadJson(report).is_object());
  // --json: the report, then the calibration written (the same as the file) last.
  const CliRun json = RunCli("calib compute integral-correction " + Path("pairs/recording.csv") +
                             " --calibration " + Path("pairs/calibration_perturbed.json") +
                             " --out " + Path("pairs/computed2.json") + " --json");
  ASSERT_EQ(json.exit_code, 0) << json.out;
  EXPECT_EQ(nlohmann::json::parse(LastLine(json.out)), ReadJson(Path("pairs/computed2.json")));
  EXPECT_TRUE(nlohmann::json::parse(json.out.substr(0, json.out.find('\n')))
                  .contains("integral_correction"))
      << json.out;
}

TEST_F(CliCalibCompute, NoiseModelWritesTheGyroNoiseModel) {
  const std::string out = Path("static/noise.json");
  const CliRun run = RunCli("calib compute noise-model " + Path("static/recording.csv") +
                            " --calibration " + Path("static/calibration.json") + " --out " + out);
  ASSERT_EQ(run.exit_code, 0) << run.out;
  const nlohmann::json j = ReadJson(out);
  const nlohmann::json& nm = j.at("gyro").at("noise_model");
  EXPECT_TRUE(nm.at("allan").contains("angle_random_walk_n_rad_per_sqrt_s")) << nm.dump();
  // The band limit of the simulator's one-pole (80 Hz) is fitted (library test: 300 s within
  // 5 Hz; 90 s here has ~1.7× its σ, so 10 Hz). (The 2.5 Hz error is ≈ 1 ADC step in volts
  // and the peak finder need not find it in 90 s: no notch assertion here.)
  constexpr double kCornerTolerance_hz = 10.0;
  EXPECT_NEAR(nm.at("allan").at("white_noise_corner_hz").get<double>(), 80.0, kCornerTolerance_hz)
      << nm.dump();
  EXPECT_GE(nm.at("arma").at("p").get<int>(), 1);
}

TEST_F(CliCalibCompute, BadInputGivesTheDocumentedExitCodes) {
  const std::string rec = Path("pairs/recording.csv");
  const std::string cal = " --calibration " + Path("pairs/calibration_perturbed.json");
  EXPECT_EQ(RunCli("calib compute gyro-wobble " + rec + cal + " --out " + Path("x.json")).exit_code,
            2);
  EXPECT_EQ(RunCli("calib compute gyro-offset " + rec + cal).exit_code, 2);  // no --out
  EXPECT_EQ(RunCli("calib compute gyro-offset /nonexistent.csv" + cal + " --out " + Path("x.json"))
                .exit_code,
            1);
  // The cw/ccw recording has no 60 s static period: refused with the reason.
  const CliRun nm = RunCli("calib compute noise-model " + rec + cal + " --out " + Path("nm.json"));
  EXPECT_EQ(nm.exit_code, 1);
  EXPECT_NE(nm.out.find("60 s"), std::string::npos) << nm.out;
  EXPECT_FALSE(fs::exists(Path("nm.json")));
  const CliRun help = RunCli("calib compute --help");
  EXPECT_EQ(help.exit_code, 0);
}

}  // namespace
