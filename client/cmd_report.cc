// `accelpos report RECORDING [--calibration FILE] --out report.html` (or `--session ID`):
// a self-contained HTML report with inline SVG plots (core/report/recording_report.h for
// what is drawn). --json prints one summary line: the plots drawn and their points.
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "client/cli_common.h"
#include "client/command_registry.h"
#include "client/report_session.h"
#include "core/io/file_util.h"
#include "core/io/recording_csv.h"
#include "core/report/html_report.h"
#include "core/report/recording_report.h"

namespace accelpos::cli {

SessionReportFetcher& SessionFetcher() {
  static SessionReportFetcher fetcher = nullptr;
  return fetcher;
}

namespace {

struct ReportCliOptions {
  std::string recording;
  std::string calibration;
  std::string out;
  std::string session;
  SessionReportArgs fetch;  // --session
  int estimate_every = 500;
  bool json = false;
};

int Fail(const std::string& what, const Status& status) {
  std::fprintf(stderr, "accelpos report: %s: %s\n", what.c_str(), status.message().c_str());
  return kExitFailed;
}

std::string BaseName(const std::string& path) {
  const auto slash = path.find_last_of('/');
  return slash == std::string::npos ? path : path.substr(slash + 1);
}

int RunReport(const ReportCliOptions& cli) {
  if (cli.recording.empty() == cli.session.empty()) {
    std::fprintf(stderr, "accelpos report: give a RECORDING or --session ID (one of them)\n");
    return kExitUsage;
  }
  report::ReportDocument doc;
  if (!cli.session.empty()) {
    if (!cli.calibration.empty()) {
      std::fprintf(stderr, "accelpos report: --calibration goes with a RECORDING\n");
      return kExitUsage;
    }
    if (SessionFetcher() == nullptr) {
      std::fprintf(stderr,
                   "accelpos report: --session needs a build with the service "
                   "(ACCELPOS_BUILD_SERVICE=ON)\n");
      return kExitFailed;
    }
    SessionReportArgs args = cli.fetch;
    args.session_id = cli.session;
    if (const int rc = SessionFetcher()(args, &doc); rc != kExitOk) return rc;
  } else {
    auto rec = ReadRecordingCsv(cli.recording);
    if (!rec.ok()) return Fail(cli.recording, rec.status());
    Calibration cal;
    if (auto rc = LoadCalibrationFor("report", cli.calibration, *rec, &cal)) return *rc;
    report::RecordingReportOptions o;
    o.source_name = BaseName(cli.recording);
    o.calibration_name = cli.calibration.empty() ? "" : BaseName(cli.calibration);
    o.estimate_every_samples = cli.estimate_every;
    auto built = report::BuildRecordingReport(*rec, cal, o);
    if (!built.ok()) return Fail(cli.recording, built.status());
    doc = std::move(*built);
  }
  auto html = report::RenderHtmlReport(doc);
  if (!html.ok()) return Fail("report", html.status());
  if (const Status st = WriteFileAtomically(cli.out, html->html); !st.ok()) {
    return Fail(cli.out, st);
  }
  if (cli.json) {
    nlohmann::ordered_json j;
    j["out"] = cli.out;
    j["plots_drawn"] = html->plots.size();
    nlohmann::ordered_json plots = nlohmann::ordered_json::array();
    for (const auto& p : html->plots) {
      nlohmann::ordered_json series = nlohmann::ordered_json::array();
      for (std::size_t i = 0; i < p.series_points.size(); ++i) {
        series.push_back({{"name", p.series_names[i]}, {"points", p.series_points[i]}});
      }
      plots.push_back({{"id", p.id}, {"points", p.total_points}, {"series", series}});
    }
    j["plots"] = plots;
    j["notes"] = html->notes;
    std::printf("%s\n", j.dump().c_str());
  } else {
    for (const auto& n : html->notes) std::printf("note: %s\n", n.c_str());
    std::printf("%zu plots -> %s\n", html->plots.size(), cli.out.c_str());
  }
  return kExitOk;
}

ACCELPOS_REGISTER_COMMAND(report, [](CLI::App& app) -> std::function<int()> {
  auto options = std::make_shared<ReportCliOptions>();
  auto* cmd = app.add_subcommand(
      "report",
      "Write a self-contained HTML report with plots (noise, filter, convergence, "
      "density, residuals, link sketch)");
  cmd->footer(
      "Example: accelpos sim --scenario thesis --seed 1 --out out/thesis\n"
      "         accelpos report out/thesis/recording.csv --calibration "
      "out/thesis/calibration.json --out report.html\n"
      "         accelpos report --session s-... --server 127.0.0.1:50061 --out session.html\n"
      "The HTML needs no network and no JavaScript: open it in any browser.");
  cmd->add_option("recording", options->recording, "recording CSV (formats.md)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--calibration", options->calibration,
                  "calibration JSON (required for volts/counts recordings)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--out", options->out, "HTML file to write")->required();
  cmd->add_option("--session", options->session,
                  "a stored session of the server instead of a recording: its results over "
                  "time and the final geometry");
  AddServerFlags(cmd, &options->fetch.server);  // --session: the server and its TLS
  cmd->add_option("--estimate-every", options->estimate_every,
                  "streaming engines: an estimate every N samples (convergence plots)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  cmd->add_flag("--json", options->json,
                "print one JSON summary line: the plots drawn and the points of each");
  return [options] { return RunReport(*options); };
});

}  // namespace
}  // namespace accelpos::cli
