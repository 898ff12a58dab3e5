// `accelpos analyze` and `accelpos filter` as subprocesses on a small simulated static
// recording (gyro_static, 120 s at 500 Hz, SI units).
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <string>
#include <utility>
#include <vector>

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

// Rows of a recording CSV (comments and header kept) whose t passes `keep`.
std::string KeepRows(const std::string& path, const std::function<bool(double)>& keep) {
  std::ifstream in(path);
  std::string out, line;
  bool header = false;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#' || !header) {
      header = header || (!line.empty() && line[0] != '#');
      out += line + "\n";
      continue;
    }
    if (keep(std::stod(line.substr(0, line.find(','))))) out += line + "\n";
  }
  return out;
}

// The two filtered columns of a `filter` output, by row.
std::vector<std::pair<double, double>> FilteredColumns(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::pair<double, double>> rows;
  std::string line;
  bool header = false;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    if (!header) {
      header = true;
      continue;
    }
    const auto last = line.rfind(',');
    const auto before = line.rfind(',', last - 1);
    rows.emplace_back(std::stod(line.substr(before + 1, last - before - 1)),
                      std::stod(line.substr(last + 1)));
  }
  return rows;
}

// formats.md: the two sides of a gap are separate stretches. `filter` on a recording with a
// 0.5 s gap equals `filter` on each side as a file of its own (with the filter settings fixed
// by a calibration and no fresh offsets, nothing else depends on the data around the gap);
// `analyze` and `calib compute noise-model` use the longest gap-free part only.
TEST_F(CliAnalyze, GapsSplitTheRecordingIntoSeparateStretches) {
  const fs::path d = dir_ / "gap";
  fs::create_directories(d);
  const std::string noise = (d / "noise.json").string();
  ASSERT_EQ(RunCli("calib compute noise-model " + Recording() + " --out " + noise).exit_code, 0);
  constexpr double kGapBeginS = 70.0, kGapEndS = 70.5;
  const std::map<std::string, std::function<bool(double)>> parts = {
      {"gapped", [&](double t) { return t < kGapBeginS || t >= kGapEndS; }},
      {"before", [&](double t) { return t < kGapBeginS; }},
      {"after", [&](double t) { return t >= kGapEndS; }}};
  std::map<std::string, std::vector<std::pair<double, double>>> filtered;
  for (const auto& [name, keep] : parts) {
    const std::string in = (d / (name + ".csv")).string();
    std::ofstream(in) << KeepRows(Recording(), keep);
    const std::string out = (d / (name + "_filtered.csv")).string();
    const CliRun run =
        RunCli("filter " + in + " --calibration " + noise + " --no-offset --out " + out);
    ASSERT_EQ(run.exit_code, 0) << run.out;
    if (name == "gapped") {
      EXPECT_NE(run.out.find("2 gap-free stretch"), std::string::npos) << run.out;
    }
    filtered[name] = FilteredColumns(out);
  }
  const auto& g = filtered["gapped"];
  const auto& a = filtered["before"];
  const auto& b = filtered["after"];
  ASSERT_EQ(g.size(), a.size() + b.size());
  // The same arithmetic on the same samples; only the CSV's decimal round trip remains.
  constexpr double kSameValue = 1e-12;
  for (std::size_t i = 0; i < g.size(); ++i) {
    const auto& want = i < a.size() ? a[i] : b[i - a.size()];
    ASSERT_NEAR(g[i].first, want.first, kSameValue) << "row " << i;
    ASSERT_NEAR(g[i].second, want.second, kSameValue) << "row " << i;
  }

  const std::string gapped = (d / "gapped.csv").string();
  const CliRun an = RunCli("analyze " + gapped + " --json --max-arma-samples 5000");
  ASSERT_EQ(an.exit_code, 0) << an.out;
  const auto j = nlohmann::json::parse(LastLine(an.out));
  EXPECT_EQ(j.at("samples").get<std::size_t>(), a.size());  // the longer side, before the gap
  EXPECT_NE(j.at("static_part").get<std::string>().find("gap"), std::string::npos) << j.dump();
  const std::string model = (d / "gapped_noise.json").string();
  const std::string report = (d / "gapped_report.json").string();
  ASSERT_EQ(
      RunCli("calib compute noise-model " + gapped + " --out " + model + " --report " + report)
          .exit_code,
      0);
  std::ifstream rep(report);
  const auto r = nlohmann::json::parse(rep);
  EXPECT_LT(r.at("noise_model").at("t_end_s").get<double>(), kGapBeginS) << r.dump();
}

TEST_F(CliAnalyze, FilterAddsColumnsAndReducesNoise) {
  const std::string out = (dir_ / "filtered.csv").string();
  const CliRun run = RunCli("filter " + Recording() + " --out " + out);
  ASSERT_EQ(run.exit_code, 0) << run.out;
  // No calibration: the band-stop goes where the periodic error is (2.5 ± 0.05 Hz, read off the
  // static samples' PSD at 0.06 Hz resolution), not at a fixed guess.
  // (No std::regex: GCC 12 warns maybe-uninitialized inside <regex> in the ASan build.)
  const std::size_t at = run.out.find("notch ");
  ASSERT_NE(at, std::string::npos) << run.out;
  ASSERT_NE(run.out.find(" Hz detected", at), std::string::npos) << run.out;
  constexpr double kNotchTolHz = 0.1;  // the simulator's ±0.05 Hz plus a bin
  EXPECT_NEAR(std::stod(run.out.substr(at + 6)), 2.5, kNotchTolHz);
  const CliRun json = RunCli("filter " + Recording() + " --json --out " + out);
  ASSERT_EQ(json.exit_code, 0) << json.out;
  const auto summary = nlohmann::json::parse(LastLine(json.out));
  EXPECT_NEAR(summary.at("notch_hz").get<double>(), 2.5, kNotchTolHz);
  EXPECT_EQ(summary.at("samples").get<std::size_t>(), 60000u);  // 120 s at 500 Hz
  // SG 301/4 at 500 Hz: half the 5.6 Hz at 1 kHz (the cut-off scales with the rate);
  // Schafer's formula is an approximation of the computed point, within ~10 %.
  const double computed = summary.at("sg_cutoff_hz_computed").get<double>();
  const double schafer = summary.at("sg_cutoff_hz_schafer").get<double>();
  constexpr double kCutoffTolHz = 0.05;  // 2 digits of the 5.6 Hz, halved
  EXPECT_NEAR(computed, 5.6 / 2, kCutoffTolHz);
  constexpr double kSchaferApproximationRel = 0.1;  // the formula is an approximation
  EXPECT_NEAR(schafer / computed, 1.0, kSchaferApproximationRel);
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
