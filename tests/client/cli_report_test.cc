// `accelpos report` as a subprocess: sim → report, the summary's point counts against what the
// data implies, and the HTML opened in headless Chromium (scripts/check_report_render.py):
// every plot drawn with its points, its tick labels and non-blank pixels.
// GCC 12 with -fsanitize=address,undefined -O2 reports a false -Wmaybe-uninitialized inside
// libstdc++'s <regex> (the std::function of its automaton states); the ASan tier builds with
// -Werror. The warning is about the library's code, not ours.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <string>

#include <sys/wait.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include "tests/client/cli_testing.h"

namespace {

namespace fs = std::filesystem;
using accelpos::cli_testing::CliRun;
using accelpos::cli_testing::LastLine;
using accelpos::cli_testing::ReadFileBytes;
using accelpos::cli_testing::RunCli;

// The report's fixed layout choices (core/report/recording_report.cc): the raw/filtered gyro
// window is 4 s at the simulator's 1 kHz, decimated to at most 3000 points per series (every
// 2nd sample: 2000); the analytic density is drawn on a 200-point grid.
constexpr int kFilterWindowPoints = 2000;
constexpr int kDensityGridPoints = 200;
// The thesis scenario runs 80-100 s (scenarios.md); an estimate every 500 samples gives at
// least this many points per engine once the initial static period and alignment are over.
constexpr int kMinConvergencePoints = 100;
// Allan deviation at 10 points per decade from τ0 = 1 ms to half of a ≥ 2 s hold: > 25 points.
constexpr int kMinAllanPoints = 25;

class CliReport : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(fs::temp_directory_path() /
                        ("accelpos_cli_report_" + std::to_string(::getpid())));
    fs::remove_all(*dir_);
    fs::create_directories(*dir_);
    sim_ = RunCli("sim --scenario thesis --seed 5 --out " + (*dir_ / "thesis").string());
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete dir_;
  }
  static fs::path* dir_;
  static CliRun sim_;
};
fs::path* CliReport::dir_ = nullptr;
CliRun CliReport::sim_;

std::map<std::string, nlohmann::json> PlotsById(const nlohmann::json& summary) {
  std::map<std::string, nlohmann::json> m;
  for (const auto& p : summary["plots"]) m[p["id"].get<std::string>()] = p;
  return m;
}

TEST_F(CliReport, ReportDrawsEveryPlotWithTheExpectedPoints) {
  ASSERT_EQ(sim_.exit_code, 0) << sim_.out;
  const fs::path out = *dir_ / "report.html";
  const fs::path thesis = *dir_ / "thesis";
  CliRun report =
      RunCli("report " + (thesis / "recording.csv").string() + " --calibration " +
             (thesis / "calibration.json").string() + " --out " + out.string() + " --json");
  ASSERT_EQ(report.exit_code, 0) << report.out;
  const auto summary = nlohmann::json::parse(LastLine(report.out));
  const auto plots = PlotsById(summary);
  for (const char* id :
       {"allan", "psd", "gyro-filter", "convergence-rx", "convergence-ry", "convergence-lx",
        "convergence-ly", "convergence-a1-a2", "convergence-joint-a1", "convergence-joint-a2",
        "density-rx", "density-ry", "density-lx", "density-ly", "accel-residuals",
        "accel-static-residuals", "link-sketch"}) {
    ASSERT_TRUE(plots.count(id)) << "missing plot " << id << "\n" << report.out;
  }
  EXPECT_EQ(summary["plots_drawn"].get<int>(), static_cast<int>(plots.size()));
  // Every series of the raw/filtered plot is the 4 s window.
  for (const auto& s : plots.at("gyro-filter")["series"]) {
    EXPECT_EQ(s["points"].get<int>(), kFilterWindowPoints) << s;
  }
  for (const char* id : {"density-rx", "density-ry", "density-lx", "density-ly"}) {
    EXPECT_EQ(plots.at(id)["series"][0]["points"].get<int>(), kDensityGridPoints) << id;
    EXPECT_EQ(plots.at(id)["series"][1]["points"].get<int>(), 1) << id;  // the chosen peak
  }
  // Two engines (rls, ekf-aug): band + line each, with the same number of estimates.
  const auto& conv = plots.at("convergence-a1-a2")["series"];
  ASSERT_EQ(conv.size(), 4u) << conv;
  for (const auto& s : conv) EXPECT_GE(s["points"].get<int>(), kMinConvergencePoints) << s;
  // Allan: the points and their error bars pair up.
  const auto& allan = plots.at("allan")["series"];
  EXPECT_GE(allan[1]["points"].get<int>(), kMinAllanPoints);
  EXPECT_EQ(allan[0]["points"], allan[1]["points"]);
  // The sketch: joint, A1, A2 as one point each; the link as two segments (4 points).
  const auto& sketch = plots.at("link-sketch")["series"];
  EXPECT_EQ(sketch[0]["points"].get<int>(), 4);
  for (std::size_t i = 2; i < sketch.size(); ++i) EXPECT_EQ(sketch[i]["points"].get<int>(), 1);

  const std::string html = ReadFileBytes(out.string());
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_EQ(html.find("http://"), html.find("http://www.w3.org/2000/svg"));  // SVG ns only
  EXPECT_EQ(html.find("https://"), std::string::npos);
  EXPECT_NE(html.find("longest static period"), std::string::npos);

  // The browser check.
  const fs::path summary_path = *dir_ / "summary.json";
  std::ofstream(summary_path) << LastLine(report.out);
  const std::string script = std::string(ACCELPOS_SOURCE_DIR) + "/scripts/check_report_render.py";
  const std::string cmd = "/usr/bin/python3 " + script + " " + out.string() + " " +
                          summary_path.string() + " " + dir_->string() + " 2>&1";
  std::FILE* pipe = ::popen(cmd.c_str(), "r");
  ASSERT_NE(pipe, nullptr);
  std::string checked;
  char buf[4096];
  while (std::fgets(buf, sizeof buf, pipe)) checked += buf;
  const int status = ::pclose(pipe);
  const int rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  if (rc == 77) GTEST_SKIP() << "browser check skipped: " << checked;
  ASSERT_EQ(rc, 0) << checked;
  const auto result = nlohmann::json::parse(LastLine(checked));
  EXPECT_TRUE(result["ok"].get<bool>()) << checked;
  EXPECT_EQ(result["plots"].size(), plots.size()) << checked;
}

TEST_F(CliReport, WithoutAStaticPeriodTheReportSaysSo) {
  ASSERT_EQ(sim_.exit_code, 0) << sim_.out;
  // The thesis recording from t = 3 s on: its first hold is gone and the others are short
  // motion-free stretches; cut it further to 15 s of oscillation, which has no hold at all.
  const std::string csv = ReadFileBytes((*dir_ / "thesis" / "recording.csv").string());
  std::string cut;
  std::size_t pos = 0;
  while (pos < csv.size()) {
    const std::size_t end = csv.find('\n', pos);
    const std::string line = csv.substr(pos, end - pos);
    pos = end == std::string::npos ? csv.size() : end + 1;
    if (line.empty() || line[0] == '#' || line[0] == 't') {
      cut += line + "\n";
      continue;
    }
    const double t = std::stod(line.substr(0, line.find(',')));
    if (t >= 3.0 && t < 17.0) cut += line + "\n";
  }
  const fs::path rec = *dir_ / "no_static.csv";
  std::ofstream(rec) << cut;
  const fs::path out = *dir_ / "no_static.html";
  CliRun report = RunCli("report " + rec.string() + " --calibration " +
                         (*dir_ / "thesis" / "calibration.json").string() + " --out " +
                         out.string() + " --json");
  ASSERT_EQ(report.exit_code, 0) << report.out;
  const auto summary = nlohmann::json::parse(LastLine(report.out));
  const auto plots = PlotsById(summary);
  EXPECT_FALSE(plots.count("allan"));
  EXPECT_FALSE(plots.count("psd"));
  bool said = false;
  for (const auto& n : summary["notes"]) {
    said = said || n.get<std::string>().find("No static period") != std::string::npos;
  }
  EXPECT_TRUE(said) << summary.dump();
  EXPECT_NE(ReadFileBytes(out.string()).find("No static period"), std::string::npos);
}

TEST_F(CliReport, SessionReportDrawsWhatTheServerStores) {
  ASSERT_EQ(sim_.exit_code, 0) << sim_.out;
  accelpos::cli_testing::ServerProcess server;
  std::string error;
  ASSERT_TRUE(server.Start("127.0.0.1:0", (*dir_ / "server.sqlite").string(), {}, &error)) << error;
  const fs::path thesis = *dir_ / "thesis";
  CliRun upload = RunCli("upload " + (thesis / "recording.csv").string() + " --calibration " +
                         (thesis / "calibration.json").string() +
                         " --method batch-ls --method rls --sensor-set rep --create-sensor-set "
                         "--server " +
                         server.address());
  ASSERT_EQ(upload.exit_code, 0) << upload.out;
  std::smatch m;
  ASSERT_TRUE(std::regex_search(upload.out, m, std::regex("session (\\S+):"))) << upload.out;
  const std::string session = m[1];
  const fs::path out = *dir_ / "session.html";
  CliRun report = RunCli("report --session " + session + " --server " + server.address() +
                         " --out " + out.string() + " --json");
  ASSERT_EQ(report.exit_code, 0) << report.out;
  const auto summary = nlohmann::json::parse(LastLine(report.out));
  const auto plots = PlotsById(summary);
  ASSERT_TRUE(plots.count("link-sketch")) << summary.dump();
  ASSERT_TRUE(plots.count("convergence-a1-a2")) << summary.dump();
  // batch-ls stores its final result alone: a dot (and its ±1σ bar). rls, a streaming
  // engine, also stored its convergence history (one estimate per second of data by default,
  // 30 s here): a line and a band of many points.
  const auto& series = plots.at("convergence-a1-a2")["series"];
  ASSERT_EQ(series.size(), 4u) << series;
  int dots = 0, tracks = 0;
  constexpr int kHistoryPointsAtLeast = 10;  // ≥ 10 of the ~30 one-second estimates
  for (const auto& s : series) {
    const int points = s["points"].get<int>();
    dots += points == 1;
    tracks += points >= kHistoryPointsAtLeast;
  }
  EXPECT_EQ(dots, 2) << series;
  EXPECT_EQ(tracks, 2) << series;
  const std::string html = ReadFileBytes(out.string());
  EXPECT_NE(html.find(session), std::string::npos);
  EXPECT_NE(html.find("does not store a session&#39;s samples"), std::string::npos);

  CliRun unknown = RunCli("report --session s-none --server " + server.address() + " --out " +
                          (*dir_ / "none.html").string());
  EXPECT_EQ(unknown.exit_code, 4) << unknown.out;
  server.Stop();
  CliRun down = RunCli("report --session " + session + " --server " + server.address() +
                       " --timeout 2 --out " + (*dir_ / "down.html").string());
  EXPECT_EQ(down.exit_code, 3) << down.out;
}

TEST_F(CliReport, UsageAndInputErrorsExitWithOneLine) {
  const fs::path out = *dir_ / "x.html";
  CliRun none = RunCli("report --out " + out.string());
  EXPECT_EQ(none.exit_code, 2) << none.out;
  const fs::path bad = *dir_ / "bad.csv";
  std::ofstream(bad) << "# accelpos-recording v1\n# units: si\nt,gyro\n0,1\nx,2\n";
  CliRun malformed = RunCli("report " + bad.string() + " --out " + out.string());
  EXPECT_EQ(malformed.exit_code, 1) << malformed.out;
  EXPECT_NE(malformed.out.find("bad.csv"), std::string::npos) << malformed.out;
  EXPECT_FALSE(fs::exists(out));
  CliRun missing = RunCli("report " + (*dir_ / "nope.csv").string() + " --out " + out.string());
  EXPECT_EQ(missing.exit_code, 2) << missing.out;  // CLI11 ExistingFile: a usage error
}

}  // namespace
