#pragma once
// The live view of a session's ServerMessages shared by `accelpos stream` and `accelpos
// watch`: one line per update (estimates, convergence changes, calibration updates; with --json
// one JSON object per line), rejections on stderr, and the final results of the closed message.
#include <cmath>
#include <cstdio>
#include <mutex>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "accelpos/v1/positioning.pb.h"
#include "client/event_lines.h"

namespace accelpos::cli {

// What the reader thread saw; guarded by mu.
struct StreamState {
  std::mutex mu;
  std::string session_id;
  accelpos::v1::SessionClosed closed;
  bool have_closed = false;
  int rejected = 0;
  int opened = 0;  // SessionOpened messages seen (one per successful connection)
};

// `command` names the subcommand in the stderr lines ("stream", "watch").
inline void PrintMessage(const accelpos::v1::ServerMessage& m, bool json, StreamState* state,
                         const char* command = "stream") {
  if (m.has_opened()) {
    std::lock_guard<std::mutex> lock(state->mu);
    state->session_id = m.opened().session_id();
    ++state->opened;
    if (json) {
      std::printf("%s\n",
                  nlohmann::json{{"event", "opened"}, {"session_id", m.opened().session_id()}}
                      .dump()
                      .c_str());
    } else {
      std::printf("session %s opened\n", m.opened().session_id().c_str());
    }
  } else if (m.has_estimate()) {
    const accelpos::v1::Estimate& e = m.estimate();
    PrintEstimateLine(
        e.engine(), e.t_s(), e.state(),
        {e.distance_a1_a2_m(), e.distance_joint_a1_m(), e.distance_joint_a2_m(),
         e.sigma_distance_a1_a2_m(), e.sigma_distance_joint_a1_m(), e.sigma_distance_joint_a2_m()},
        json);
  } else if (m.has_convergence()) {
    const accelpos::v1::ConvergenceChange& c = m.convergence();
    PrintConvergenceLine(c.engine(), c.t_s(), c.from_state(), c.to_state(), json);
  } else if (m.has_calibration_update()) {
    const accelpos::v1::CalibrationUpdate& c = m.calibration_update();
    std::vector<EventParameter> params;
    for (const auto& p : c.parameters()) {
      params.push_back({p.name(), p.unit(), p.prior(), p.refined(), p.posterior_sigma()});
    }
    PrintCalibrationUpdateLine(c.t_s(), c.update(), c.holds(), c.hold_angle_spread_rad(), params,
                               json);
  } else if (m.has_rejected()) {
    std::lock_guard<std::mutex> lock(state->mu);
    ++state->rejected;
    std::fprintf(stderr, "accelpos %s: batch %llu rejected (%s): %s\n", command,
                 static_cast<unsigned long long>(m.rejected().seq()), m.rejected().code().c_str(),
                 m.rejected().message().c_str());
  } else if (m.has_closed()) {
    std::lock_guard<std::mutex> lock(state->mu);
    state->closed = m.closed();
    state->have_closed = true;
  }
  std::fflush(stdout);
}

// The versions a session's (or an upload's) refined calibration was filed as, on stderr:
// stdout's last line stays the chosen result. Nothing when there are none.
inline void PrintProposedVersions(
    const google::protobuf::RepeatedPtrField<accelpos::v1::CalibrationVersionRef>& proposed,
    const char* command) {
  if (proposed.empty()) return;
  std::string list;
  for (const auto& v : proposed) {
    list += (list.empty() ? "" : ", ") + v.component() + " v" + std::to_string(v.version());
  }
  std::fprintf(stderr,
               "accelpos %s: the session's refined calibration was proposed as %s (accelpos "
               "calib accept to put it in force)\n",
               command, list.c_str());
}

// Each engine's final result (formats.md JSON, one per line), the product's preferred engine
// (the first one listed) last; engine errors on stderr. False when no engine has a result.
inline bool PrintFinalResults(const accelpos::v1::SessionClosed& closed, const char* command) {
  PrintProposedVersions(closed.proposed_calibration_versions(), command);
  std::string chosen;
  for (const auto& r : closed.results()) {
    if (!r.error().empty()) {
      std::fprintf(stderr, "accelpos %s: %s: %s\n", command, r.engine().c_str(), r.error().c_str());
      continue;
    }
    if (chosen.empty()) {
      chosen = r.result_json();
      continue;
    }
    std::printf("%s\n", r.result_json().c_str());
  }
  if (!chosen.empty()) std::printf("%s\n", chosen.c_str());
  std::fflush(stdout);
  return !chosen.empty();
}

}  // namespace accelpos::cli
