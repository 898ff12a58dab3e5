#pragma once
// The live view of a session's ServerMessages shared by `accelpos stream` and `accelpos
// watch`: one line per update (estimates, convergence changes, calibration updates; with --json
// one JSON object per line), rejections on stderr, and the final results of the closed message.
#include <cmath>
#include <cstdio>
#include <mutex>
#include <string>

#include <nlohmann/json.hpp>

#include "accelpos/v1/positioning.pb.h"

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
    if (json) {
      nlohmann::ordered_json j = {{"event", "estimate"},
                                  {"engine", e.engine()},
                                  {"t_s", e.t_s()},
                                  {"state", e.state()},
                                  {"distance_a1_a2_m", e.distance_a1_a2_m()},
                                  {"distance_joint_a1_m", e.distance_joint_a1_m()},
                                  {"distance_joint_a2_m", e.distance_joint_a2_m()},
                                  {"sigma",
                                   {{"distance_a1_a2_m", e.sigma_distance_a1_a2_m()},
                                    {"distance_joint_a1_m", e.sigma_distance_joint_a1_m()},
                                    {"distance_joint_a2_m", e.sigma_distance_joint_a2_m()}}}};
      std::printf("%s\n", j.dump().c_str());
    } else {
      std::printf("t=%7.2f s %-8s %-24s |A1A2| %.4f±%.4f  |OA1| %.4f±%.4f  |OA2| %.4f±%.4f m\n",
                  e.t_s(), e.engine().c_str(), e.state().c_str(), e.distance_a1_a2_m(),
                  e.sigma_distance_a1_a2_m(), e.distance_joint_a1_m(),
                  e.sigma_distance_joint_a1_m(), e.distance_joint_a2_m(),
                  e.sigma_distance_joint_a2_m());
    }
  } else if (m.has_convergence()) {
    const accelpos::v1::ConvergenceChange& c = m.convergence();
    if (json) {
      std::printf("%s\n", nlohmann::json{{"event", "convergence"},
                                         {"engine", c.engine()},
                                         {"t_s", c.t_s()},
                                         {"from", c.from_state()},
                                         {"to", c.to_state()}}
                              .dump()
                              .c_str());
    } else {
      std::printf("t=%7.2f s %-8s %s -> %s\n", c.t_s(), c.engine().c_str(), c.from_state().c_str(),
                  c.to_state().c_str());
    }
  } else if (m.has_calibration_update()) {
    const accelpos::v1::CalibrationUpdate& c = m.calibration_update();
    if (json) {
      nlohmann::ordered_json params = nlohmann::ordered_json::array();
      for (const auto& p : c.parameters()) {
        params.push_back({{"name", p.name()},
                          {"unit", p.unit()},
                          {"prior", p.prior()},
                          {"refined", p.refined()},
                          {"posterior_sigma", p.posterior_sigma()}});
      }
      std::printf("%s\n", nlohmann::ordered_json{{"event", "calibration_update"},
                                                 {"t_s", c.t_s()},
                                                 {"update", c.update()},
                                                 {"holds", c.holds()},
                                                 {"parameters", params}}
                              .dump()
                              .c_str());
    } else {
      // The parameters that moved by more than their posterior sd, from the stored value.
      std::string moved;
      for (const auto& p : c.parameters()) {
        const double change = p.refined() - p.prior();
        if (!(std::abs(change) > p.posterior_sigma())) continue;
        char buf[128];
        std::snprintf(buf, sizeof buf, " %s %+.3g %s;", p.name().c_str(), change, p.unit().c_str());
        moved += buf;
      }
      std::printf("t=%7.2f s calibration update %d (%d holds over %.0f deg):%s\n", c.t_s(),
                  c.update(), c.holds(), c.hold_angle_spread_rad() * 180.0 / 3.141592653589793,
                  moved.empty() ? " nothing beyond its sd" : moved.c_str());
    }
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

// Each engine's final result (formats.md JSON, one per line), the product's preferred engine
// (the first one listed) last; engine errors on stderr. False when no engine has a result.
inline bool PrintFinalResults(const accelpos::v1::SessionClosed& closed, const char* command) {
  if (closed.proposed_calibration_versions_size() > 0) {
    // On stderr and first: stdout's last line stays the chosen result.
    std::string list;
    for (const auto& v : closed.proposed_calibration_versions()) {
      list += (list.empty() ? "" : ", ") + v.component() + " v" + std::to_string(v.version());
    }
    std::fprintf(stderr,
                 "accelpos %s: the session's refined calibration was proposed as %s (accelpos "
                 "calib accept to put it in force)\n",
                 command, list.c_str());
  }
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
