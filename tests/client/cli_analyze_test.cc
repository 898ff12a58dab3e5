// `accelpos analyze` and `accelpos filter` as subprocesses on a small simulated static
// recording (gyro_static, 120 s at 500 Hz, SI units).
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include <sys/wait.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include "core/io/recording_csv.h"
#include "tests/client/cli_testing.h"

namespace {

namespace fs = std::filesystem;

using accelpos::cli_testing::CliRun;
using accelpos::cli_testing::LastLine;
using accelpos::cli_testing::RunCli;

class CliAnalyze : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("accelpos_cli_analyze_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    const CliRun sim = RunCli(
        "sim --scenario gyro_static --duration 120 --seed 3 --units si --out " + dir_.string());
    ASSERT_EQ(sim.exit_code, 0) << sim.out;
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }
  static std::string Recording() { return (dir_ / "recording.csv").string(); }
  static fs::path dir_;
};
fs::path CliAnalyze::dir_;

TEST_F(CliAnalyze, JsonLastLineHasTheNoiseAnalysis) {
  const CliRun run = RunCli("analyze " + Recording() + " --json --max-arma-samples 20000");
  ASSERT_EQ(run.exit_code, 0) << run.out;
  const nlohmann::json j = nlohmann::json::parse(LastLine(run.out));
  ASSERT_TRUE(j.at("allan").is_array());
  ASSERT_GE(j.at("allan").size(), 10u);  // octave τ grid over 60000 samples
  for (const auto& p : j.at("allan")) {
    EXPECT_GT(p.at("tau_s").get<double>(), 0.0);
    EXPECT_GT(p.at("adev").get<double>(), 0.0);
    EXPECT_GE(p.at("error").get<double>(), 0.0);
  }
  // The gyro's white noise 0.04 °/s/√Hz: ADEV(τ) = density/sqrt(2τ)... at τ = 1 s roughly
  // 5e-4 rad/s; the ARW coefficient must be of that order (a unit or scale slip would be
  // orders of magnitude off). Factor 2 covers the 80 Hz pole and the estimator.
  const double n_arw = j.at("coefficients").at("angle_random_walk_n_rad_per_sqrt_s");
  constexpr double kNominalArw = 0.04 * M_PI / 180.0 / std::sqrt(2.0);
  EXPECT_GT(n_arw, kNominalArw / 2);
  EXPECT_LT(n_arw, kNominalArw * 2);
  const auto& arma = j.at("arma");
  EXPECT_EQ(arma.at("ar").size(), arma.at("p").get<std::size_t>());
  EXPECT_EQ(arma.at("ma").size(), arma.at("q").get<std::size_t>());
  EXPECT_GT(arma.at("sigma2").get<double>(), 0.0);
  EXPECT_TRUE(arma.contains("aic"));
  // The simulator's 2.5 ± 0.05 Hz periodic error is found (Welch resolution 0.06 Hz).
  bool found = false;
  for (const auto& p : j.at("periodic")) {
    if (std::abs(p.at("hz").get<double>() - 2.5) < 0.1) found = true;
  }
  EXPECT_TRUE(found) << j.at("periodic").dump();
  EXPECT_TRUE(j.at("runs_test").contains("stationary"));
  EXPECT_TRUE(j.at("normality").contains("jarque_bera"));
}

TEST_F(CliAnalyze, TextOutputAndErrors) {
  const CliRun run = RunCli("analyze " + Recording() + " --max-arma-samples 5000");
  ASSERT_EQ(run.exit_code, 0) << run.out;
  EXPECT_NE(run.out.find("Allan deviation"), std::string::npos);
  EXPECT_NE(run.out.find("selected"), std::string::npos);
  EXPECT_EQ(RunCli("analyze " + Recording() + " --channel zz").exit_code, 2);
  EXPECT_EQ(RunCli("analyze /nonexistent/recording.csv").exit_code, 1);
  const CliRun help = RunCli("analyze --help");
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.out.find("Example"), std::string::npos);
}

TEST_F(CliAnalyze, FilterAddsColumnsAndReducesNoise) {
  const std::string out = (dir_ / "filtered.csv").string();
  const CliRun run = RunCli("filter " + Recording() + " --out " + out);
  ASSERT_EQ(run.exit_code, 0) << run.out;
  auto in = accelpos::ReadRecordingCsv(Recording());
  auto filtered = accelpos::ReadRecordingCsv(out);  // the core reader ignores extra columns
  ASSERT_TRUE(in.ok() && filtered.ok()) << filtered.status().ToString();
  std::string why;
  EXPECT_TRUE(accelpos::RecordingsEquivalent(*in, *filtered, &why)) << why;
  // Parse the extra columns by hand.
  FILE* f = std::fopen(out.c_str(), "r");
  ASSERT_NE(f, nullptr);
  char line[4096];
  std::string header;
  double sum_raw = 0, sum_raw2 = 0, sum_f = 0, sum_f2 = 0;
  long rows = 0;
  int omega_col = -1, gyro_col = -1;
  while (std::fgets(line, sizeof line, f)) {
    if (line[0] == '#') continue;
    std::string s(line);
    std::vector<std::string> cells;
    std::size_t a = 0;
    while (true) {
      const std::size_t b = s.find_first_of(",\n", a);
      cells.push_back(s.substr(a, b == std::string::npos ? std::string::npos : b - a));
      if (b == std::string::npos || s[b] == '\n') break;
      a = b + 1;
    }
    if (omega_col < 0) {
      for (int i = 0; i < static_cast<int>(cells.size()); ++i) {
        if (cells[i] == "omega_filtered_rad_s") omega_col = i;
        if (cells[i] == "gyro") gyro_col = i;
      }
      ASSERT_GE(omega_col, 0);
      ASSERT_EQ(cells.back(), "alpha_filtered_rad_s2");
      continue;
    }
    const double g = std::stod(cells[gyro_col]), w = std::stod(cells[omega_col]);
    sum_raw += g;
    sum_raw2 += g * g;
    sum_f += w;
    sum_f2 += w * w;
    ++rows;
  }
  std::fclose(f);
  EXPECT_EQ(rows, static_cast<long>(in->samples.size()));
  const double var_raw = sum_raw2 / rows - (sum_raw / rows) * (sum_raw / rows);
  const double var_f = sum_f2 / rows - (sum_f / rows) * (sum_f / rows);
  // The filter keeps < ~5 Hz of a 250 Hz-wide white noise: its variance drops by > 10×.
  EXPECT_LT(var_f, 0.1 * var_raw);
  const CliRun help = RunCli("filter --help");
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.out.find("Example"), std::string::npos);
  EXPECT_EQ(RunCli("filter " + Recording()).exit_code, 2);  // --out missing: CLI11 usage
}

}  // namespace
