// `accelpos report --session ID`: what the server stores for a session (GetSession, then
// GetResults of that session), drawn with the same plot code as the offline report. The server
// keeps the session's configuration, each engine's FINAL result and the streaming engines'
// convergence history as "periodic" results (uploads: every --history-every s of data; live
// sessions: every --periodic-every s), but no samples: the report
// draws the convergence (or the final estimates alone, distances ± σ), the results table and
// the link sketch, and says in notes which plots need data the server does not keep.
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <string>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "client/net_common.h"
#include "client/report_session.h"
#include "core/io/result_json.h"
#include "core/report/recording_report.h"

namespace accelpos::cli {
namespace {

namespace v1 = accelpos::v1;
using report::ReportItem;

int FetchSessionReport(const SessionReportArgs& args, report::ReportDocument* doc) {
  const ServerFlags& flags = args.server;
  auto stub = v1::PositioningService::NewStub(MakeChannel(flags));
  v1::SessionInfo info;
  {
    grpc::ClientContext context;
    PrepareContext(flags, &context);
    v1::GetSessionRequest req;
    req.set_session_id(args.session_id);
    const grpc::Status st = stub->GetSession(&context, req, &info);
    if (!st.ok()) return ExitForStatus("report", flags, st);
  }
  v1::GetResultsResponse results;
  {
    grpc::ClientContext context;
    PrepareContext(flags, &context);
    v1::GetResultsRequest req;
    req.set_sensor_set(info.sensor_set());
    req.set_session_id(info.session_id());
    const grpc::Status st = stub->GetResults(&context, req, &results);
    if (!st.ok()) return ExitForStatus("report", flags, st);
  }

  doc->title = "accelpos report: session " + info.session_id();
  doc->header_lines.push_back(fmt::format("Sensor set '{}', state {}, created {}, updated {}.",
                                          info.sensor_set(), info.state(), info.created_at(),
                                          info.updated_at()));
  doc->header_lines.push_back("Configuration: " + info.config_json());
  std::vector<PositioningResult> finals;
  std::map<std::string, report::ConvergenceTrack> tracks;  // by method, stored time order
  int periodic = 0;
  for (const auto& r : results.results()) {
    if (r.session_id() != info.session_id()) continue;
    auto parsed = ParsePositioningResultJson(r.result_json());
    if (!parsed.ok()) {
      std::fprintf(stderr, "accelpos report: a stored result of %s does not parse: %s\n",
                   info.session_id().c_str(), parsed.status().message().c_str());
      return kExitFailed;
    }
    report::ConvergenceTrack& t = tracks[parsed->method];
    if (r.kind() == "final") {
      finals.push_back(*parsed);
    } else {
      // A live session resumed after a server restart replays the span after its last
      // checkpoint and may store a few periodic results again: a track only moves forward.
      if (!t.t_s.empty() && !(r.data_t_s() > t.t_s.back())) continue;
      ++periodic;
    }
    t.engine = parsed->method;
    t.t_s.push_back(r.data_t_s());
    const PositioningResult& p = *parsed;
    const double nan = std::numeric_limits<double>::quiet_NaN();
    const double v[report::kTrackQuantities] = {
        p.r_in_a1.x(),      p.r_in_a1.y(),         p.l_in_a1.x(),        p.l_in_a1.y(),
        p.distance_a1_a2_m, p.distance_joint_a1_m, p.distance_joint_a2_m};
    // Stored results carry the distances' σ only (formats.md), not the covariance of r, l.
    const double s[report::kTrackQuantities] = {nan,
                                                nan,
                                                nan,
                                                nan,
                                                p.sigma.distance_a1_a2_m.value_or(nan),
                                                p.sigma.distance_joint_a1_m.value_or(nan),
                                                p.sigma.distance_joint_a2_m.value_or(nan)};
    for (int q = 0; q < report::kTrackQuantities; ++q) {
      t.value[q].push_back(v[q]);
      t.sigma[q].push_back(s[q]);
    }
  }
  auto note = [&](std::string text) {
    ReportItem it;
    it.note = std::move(text);
    doc->items.push_back(std::move(it));
  };
  ReportItem heading;
  heading.heading = "Positioning (stored results)";
  doc->items.push_back(heading);
  if (finals.empty() && periodic == 0) {
    note(
        "The server stores no result for this session yet (it is stored when the session "
        "closes).");
  }
  if (!finals.empty()) {
    ReportItem table;
    table.table = report::ResultsTable(finals);
    doc->items.push_back(std::move(table));
  }
  if (periodic == 0) {
    note(
        "No convergence history is stored for this session (batch engines only, an upload "
        "made with --no-history, or a server run with --periodic-every 0): the plots below "
        "show each "
        "engine's final values with their ±1σ (distances only: the covariance of r and l is "
        "not stored). Run `accelpos report RECORDING` on the recording for the full "
        "convergence plots.");
  }
  std::vector<report::ConvergenceTrack> list;
  list.reserve(tracks.size());
  for (auto& [method, t] : tracks) list.push_back(std::move(t));
  if (!list.empty()) {
    for (auto& it : report::ConvergenceItems(
             list, fmt::format("Stored results of session {} ({} final, {} periodic).",
                               info.session_id(), finals.size(), periodic))) {
      // A single stored point per engine draws as a dot, not as an invisible line.
      for (auto& s : it.plot->series) {
        if (s.kind == report::SeriesKind::kLine && s.x.size() == 1) {
          s.kind = report::SeriesKind::kPoints;
          s.width = 4.0;
        }
        if (s.kind == report::SeriesKind::kBand && s.x.size() == 1) {
          s.kind = report::SeriesKind::kErrorBars;
          s.width = 2.0;
        }
      }
      doc->items.push_back(std::move(it));
    }
  }
  if (!finals.empty()) {
    doc->items.push_back(report::LinkSketchItem(
        finals.front(), fmt::format("The link in a1's axes (origin A1) from the stored {} result "
                                    "(the first final result of the session).",
                                    finals.front().method)));
  }
  ReportItem missing;
  missing.heading = "Not available from the server";
  doc->items.push_back(missing);
  note(
      "The server does not store a session's samples, so the Allan deviation, the gyro PSD, "
      "the raw vs filtered gyro, the analytic density and the accelerometer residuals cannot "
      "be drawn for a stored session: run `accelpos report RECORDING --calibration FILE` on "
      "the recording instead.");
  return kExitOk;
}

[[maybe_unused]] const bool kRegistered = [] {
  SessionFetcher() = &FetchSessionReport;
  return true;
}();

}  // namespace
}  // namespace accelpos::cli
