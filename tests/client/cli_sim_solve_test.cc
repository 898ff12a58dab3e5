// The real `accelpos` binary as a subprocess: sim -> solve, determinism of sim's files, and
// the usage/input errors of solve.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <sys/wait.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include "tests/client/cli_testing.h"

namespace {

namespace fs = std::filesystem;

// The true calibration and 30 s of the thesis motion: batch-ls is within ≈ 0.1 % (see
// tests/core/positioning/batch_ls_test.cc); 1 % leaves room for any seed's noise.
constexpr double kRelativeTolerance = 0.01;

using accelpos::cli_testing::CliRun;
using accelpos::cli_testing::LastLine;
using accelpos::cli_testing::RunCli;

std::string ReadFile(const fs::path& p) { return accelpos::cli_testing::ReadFileBytes(p.string()); }

class CliSimSolve : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("accelpos_cli_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(CliSimSolve, SolveRecoversTheSimulatedGeometry) {
  const fs::path out = dir_ / "thesis";
  CliRun sim = RunCli("sim --scenario thesis --seed 7 --duration 30 --out " + out.string());
  ASSERT_EQ(sim.exit_code, 0) << sim.out;
  CliRun solve = RunCli("solve " + (out / "recording.csv").string() + " --calibration " +
                        (out / "calibration.json").string() + " --json");
  ASSERT_EQ(solve.exit_code, 0) << solve.out;
  // --json: the last line is the formats.md result object.
  const auto result = nlohmann::json::parse(LastLine(solve.out));
  const auto truth = nlohmann::json::parse(ReadFile(out / "truth.json"));
  EXPECT_EQ(result["method"], "batch-ls");
  for (const char* key : {"distance_a1_a2_m", "distance_joint_a1_m", "distance_joint_a2_m"}) {
    const double t = truth[key].get<double>();
    EXPECT_NEAR(result[key].get<double>(), t, kRelativeTolerance * t) << key;
  }
}

// A streaming engine's convergence history comes before the result: state changes that chain
// (each from the previous one's to) and end in the result's state, estimates in data-time order,
// one calibration_update line per in-session update the result counts; none with
// --history-every 0. The perturbed calibration makes the refinement put updates in force.
TEST_F(CliSimSolve, SolvePrintsTheStreamingEnginesConvergenceHistory) {
  const fs::path out = dir_ / "thesis";
  ASSERT_EQ(RunCli("sim --scenario thesis --seed 7 --duration 60 --out " + out.string()).exit_code,
            0);
  const std::string args = "solve " + (out / "recording.csv").string() + " --calibration " +
                           (out / "calibration_perturbed.json").string() + " --method rls";
  CliRun solve = RunCli(args + " --json");
  ASSERT_EQ(solve.exit_code, 0) << solve.out;
  const auto result = nlohmann::json::parse(LastLine(solve.out));
  std::istringstream lines(solve.out);
  std::string line, state = "waiting_for_static";
  int estimates = 0, changes = 0, updates = 0;
  double last_estimate_t_s = -1.0;
  while (std::getline(lines, line)) {
    if (line.empty() || line[0] != '{') continue;
    const auto j = nlohmann::json::parse(line);
    if (!j.contains("event")) continue;
    if (j["event"] == "estimate") {
      EXPECT_EQ(j["engine"], "rls");
      EXPECT_GE(j["t_s"].get<double>(), last_estimate_t_s);
      last_estimate_t_s = j["t_s"].get<double>();
      EXPECT_EQ(j["state"], state) << line;  // changes come before the estimate showing them
      ++estimates;
    } else if (j["event"] == "convergence") {
      EXPECT_EQ(j["from"], state) << line;
      state = j["to"].get<std::string>();
      ++changes;
    } else if (j["event"] == "calibration_update") {
      EXPECT_EQ(j["update"].get<int>(), ++updates) << line;
      EXPECT_FALSE(j["parameters"].empty()) << line;
    }
  }
  // 60 s at one estimate per s of data (the default --history-every 1), give or take the
  // initial static period before the first.
  EXPECT_GE(estimates, 50);
  EXPECT_GE(changes, 2);  // out of waiting_for_static, and on towards convergence
  EXPECT_EQ(state, result["state"]);
  EXPECT_EQ(updates, result["calibration_updates"].get<int>());
  EXPECT_GE(updates, 1);

  CliRun text = RunCli(args);
  ASSERT_EQ(text.exit_code, 0) << text.out;
  EXPECT_NE(text.out.find("convergence history:"), std::string::npos) << text.out;
  EXPECT_NE(text.out.find("waiting_for_static -> "), std::string::npos) << text.out;
  EXPECT_NE(text.out.find("calibration update 1 ("), std::string::npos) << text.out;

  CliRun none = RunCli(args + " --json --history-every 0");
  ASSERT_EQ(none.exit_code, 0) << none.out;
  EXPECT_EQ(none.out.find("\"event\""), std::string::npos) << none.out;
}

// The slip test is on by default (ConvergenceOptions::jump_test): a 5 cm slip of a2 mid-way
// through the thesis motion raises `diverged` within seconds and the estimate ends on the
// post-slip geometry; `--no-slip-test` keeps the old behaviour: no alarm, and the distances,
// never re-opened, follow the slip only through their small random walk (on this seed they
// end within 0.6 % of it too, but not converged). The true calibration: its detection rate in
// slip_detection_test.cc is 5 of 5 seeds.
TEST_F(CliSimSolve, SolveDetectsASlippedSensorUnlessToldNotTo) {
  const fs::path out = dir_ / "slipped";
  ASSERT_EQ(RunCli("sim --scenario thesis --seed 3 --slip a2:45:0.03:-0.04 --out " + out.string())
                .exit_code,
            0);
  const auto truth = nlohmann::json::parse(ReadFile(out / "truth.json")).at("slip");
  const std::string args = "solve " + (out / "recording.csv").string() + " --calibration " +
                           (out / "calibration.json").string() + " --method ekf-aug --json";
  auto diverged_times = [](const std::string& stdout_text) {
    std::vector<double> t_s;
    std::istringstream lines(stdout_text);
    for (std::string line; std::getline(lines, line);) {
      if (line.empty() || line[0] != '{') continue;
      const auto j = nlohmann::json::parse(line);
      if (j.value("event", "") == "convergence" && j.value("to", "") == "diverged") {
        t_s.push_back(j.at("t_s").get<double>());
      }
    }
    return t_s;
  };
  auto worst_error = [&truth](const nlohmann::json& result) {
    double worst = 0.0;
    for (const char* k : {"distance_a1_a2_m", "distance_joint_a1_m", "distance_joint_a2_m"}) {
      worst = std::max(worst, std::abs(result.at(k).get<double>() / truth.at(k).get<double>() - 1));
    }
    return worst;
  };
  CliRun on = RunCli(args);
  ASSERT_EQ(on.exit_code, 0) << on.out;
  const auto detections = diverged_times(on.out);
  ASSERT_EQ(detections.size(), 1U) << on.out;
  // After the slip, within the 10 s slip_detection_test.cc allows (window 2 s, persistence 1 s).
  EXPECT_GT(detections[0], 45.0);
  EXPECT_LT(detections[0], 55.0);
  // Re-converged on the post-slip geometry: slip_detection_test.cc's 2.5 % (≈ 40 s of data
  // after the re-opening inform the distances).
  EXPECT_LT(worst_error(nlohmann::json::parse(LastLine(on.out))), 0.025) << LastLine(on.out);

  CliRun off = RunCli(args + " --no-slip-test");
  ASSERT_EQ(off.exit_code, 0) << off.out;
  EXPECT_TRUE(diverged_times(off.out).empty()) << off.out;
  EXPECT_NE(LastLine(off.out), LastLine(on.out));
  // The flag's old spelling still parses (and is the default now).
  CliRun explicit_on = RunCli(args + " --slip-test");
  ASSERT_EQ(explicit_on.exit_code, 0) << explicit_on.out;
  EXPECT_EQ(LastLine(explicit_on.out), LastLine(on.out));
}

TEST_F(CliSimSolve, SimWritesIdenticalBytesForTheSameSeed) {
  ASSERT_EQ(RunCli("sim --scenario short_arm --seed 3 --duration 12 --out " + (dir_ / "a").string())
                .exit_code,
            0);
  ASSERT_EQ(RunCli("sim --scenario short_arm --seed 3 --duration 12 --out " + (dir_ / "b").string())
                .exit_code,
            0);
  ASSERT_EQ(RunCli("sim --scenario short_arm --seed 4 --duration 12 --out " + (dir_ / "c").string())
                .exit_code,
            0);
  for (const char* f : {"recording.csv", "calibration.json", "calibration_perturbed.json"}) {
    EXPECT_EQ(ReadFile(dir_ / "a" / f), ReadFile(dir_ / "b" / f)) << f;
  }
  EXPECT_NE(ReadFile(dir_ / "a" / "recording.csv"), ReadFile(dir_ / "c" / "recording.csv"));
}

TEST_F(CliSimSolve, SimSlipMovesTheSensorRelativeToItsDrawnPlace) {
  const fs::path plain = dir_ / "plain", slipped = dir_ / "slipped";
  ASSERT_EQ(
      RunCli("sim --scenario thesis --seed 2 --duration 12 --out " + plain.string()).exit_code, 0);
  CliRun sim = RunCli("sim --scenario thesis --seed 2 --duration 12 --slip a2:8:0.03:-0.05 --out " +
                      slipped.string());
  ASSERT_EQ(sim.exit_code, 0) << sim.out;
  const auto before = nlohmann::json::parse(ReadFile(plain / "truth.json"));
  const auto truth = nlohmann::json::parse(ReadFile(slipped / "truth.json"));
  const auto& slip = truth.at("slip");
  EXPECT_EQ(slip.at("accel"), "a2");
  EXPECT_EQ(slip.at("at_s").get<double>(), 8.0);
  const auto& p0 = before.at("accelerometers")[1].at("p_from_joint_in_a1");
  const auto& p1 = slip.at("p_from_joint_in_a1");
  // Exact: the CLI adds the offset to the drawn position in double arithmetic.
  EXPECT_EQ(p1[0].get<double>(), p0[0].get<double>() + 0.03);
  EXPECT_EQ(p1[1].get<double>(), p0[1].get<double>() - 0.05);
  // The recording before the slip is the unslipped one, byte for byte (first 8 s = 8000 rows
  // after the header lines): compare the file prefixes up to the first differing byte.
  const std::string a = ReadFile(plain / "recording.csv"), b = ReadFile(slipped / "recording.csv");
  const std::size_t differ =
      std::mismatch(a.begin(), a.end(), b.begin(), b.end()).first - a.begin();
  const std::string prefix = a.substr(0, differ);
  EXPECT_GE(std::count(prefix.begin(), prefix.end(), '\n'), 8000);

  CliRun bad = RunCli("sim --scenario thesis --slip a2:8:0.03 --out " + (dir_ / "bad").string());
  EXPECT_EQ(bad.exit_code, 2) << bad.out;
  EXPECT_NE(bad.out.find("--slip: expected SENSOR:AT_S:DX_M:DY_M"), std::string::npos) << bad.out;
}

// --without switches single imperfections off and leaves the scenario's others as they are:
// without the ADC the volts are no longer whole codes (the 14-bit step over ±10 V, 1.2207 mV),
// noisy keeps its triple noise, and --ideal cannot be combined with it.
TEST_F(CliSimSolve, SimWithoutSwitchesOffOnlyTheNamedImperfections) {
  const fs::path coded = dir_ / "coded", uncoded = dir_ / "uncoded", noisy = dir_ / "noisy";
  ASSERT_EQ(
      RunCli("sim --scenario thesis --seed 2 --duration 10 --out " + coded.string()).exit_code, 0);
  CliRun sim = RunCli("sim --scenario thesis --seed 2 --duration 10 --without adc --out " +
                      uncoded.string());
  ASSERT_EQ(sim.exit_code, 0) << sim.out;
  const auto truth = nlohmann::json::parse(ReadFile(uncoded / "truth.json"));
  const auto& on = truth.at("imperfections");
  EXPECT_FALSE(on.at("adc").get<bool>());
  for (const char* kept : {"noise", "filters", "drift", "periodic", "saturation", "out_of_plane"}) {
    EXPECT_TRUE(on.at(kept).get<bool>()) << kept;
  }
  // The first sample's a1x: a whole number of codes with the ADC, not without it.
  auto first_a1x = [](const std::string& csv) {
    std::istringstream in(csv);
    std::string line;
    while (std::getline(in, line) && (line.empty() || line[0] == '#' || line[0] == 't')) {
    }
    const std::size_t comma = line.find(',');
    return std::stod(line.substr(comma + 1));
  };
  constexpr double kLsbV = 20.0 / 16384.0;
  const double with_adc = first_a1x(ReadFile(coded / "recording.csv")) / kLsbV;
  const double without_adc = first_a1x(ReadFile(uncoded / "recording.csv")) / kLsbV;
  EXPECT_EQ(with_adc, std::round(with_adc));
  EXPECT_GT(std::abs(without_adc - std::round(without_adc)), 1e-6);

  ASSERT_EQ(RunCli("sim --scenario noisy --seed 2 --duration 10 --without adc,drift --out " +
                   noisy.string())
                .exit_code,
            0);
  const auto noisy_truth = nlohmann::json::parse(ReadFile(noisy / "truth.json"));
  EXPECT_EQ(noisy_truth.at("imperfections").at("noise_scale").get<double>(), 3.0);
  EXPECT_FALSE(noisy_truth.at("imperfections").at("drift").get<bool>());

  CliRun both =
      RunCli("sim --scenario thesis --ideal --without adc --out " + (dir_ / "x").string());
  EXPECT_EQ(both.exit_code, 2) << both.out;
  CliRun unknown = RunCli("sim --scenario thesis --without gravity --out " + (dir_ / "y").string());
  EXPECT_NE(unknown.exit_code, 0) << unknown.out;
}

TEST_F(CliSimSolve, SolveReportsBadInputWithLineNumbersAndExitCodes) {
  const fs::path bad = dir_ / "bad.csv";
  std::ofstream(bad) << "# units: si\nt,a1x,a1y,a2x,a2y,gyro\n0,1,2,3,4,5\n0.001,1,2,x,4,5\n";
  CliRun run = RunCli("solve " + bad.string());
  EXPECT_EQ(run.exit_code, 1) << run.out;
  EXPECT_NE(run.out.find("line 4"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("a2x"), std::string::npos) << run.out;
  // A missing file is a usage error (exit 2), with one clear line.
  CliRun missing = RunCli("solve " + (dir_ / "nope.csv").string());
  EXPECT_EQ(missing.exit_code, 2) << missing.out;
  // Volts without a calibration cannot be converted.
  const fs::path volts = dir_ / "volts.csv";
  std::ofstream(volts) << "t,a1x,a1y,a2x,a2y,gyro\n0,1,2,3,4,5\n0.001,1,2,3,4,5\n";
  CliRun uncal = RunCli("solve " + volts.string());
  EXPECT_EQ(uncal.exit_code, 2) << uncal.out;
  EXPECT_NE(uncal.out.find("--calibration"), std::string::npos) << uncal.out;
}

}  // namespace
