#pragma once
// One line per session event, the same whether it came over the network (`accelpos stream`,
// `watch`, `upload`: proto messages, net_print.h) or from the pipeline run offline (`accelpos
// solve`: core events): an estimate, a convergence-state change or an in-session calibration
// update, as text or as one JSON object ({"event": "estimate" | "convergence" |
// "calibration_update", ...}; an estimate names its "engine", so these lines never read as
// formats.md results, which carry "method").
#include <cmath>
#include <cstdio>
#include <numbers>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace accelpos::cli {

// A convergence history's text view (`solve`, `upload`): one estimate line per engine per this
// much data time, and every state change; --json prints every estimate the history kept.
inline constexpr double kTextHistoryEveryS = 10.0;

// The three distances of an estimate and their standard deviations, m.
struct EventDistances {
  double a1_a2_m = 0.0;
  double joint_a1_m = 0.0;
  double joint_a2_m = 0.0;
  double sigma_a1_a2_m = 0.0;
  double sigma_joint_a1_m = 0.0;
  double sigma_joint_a2_m = 0.0;
};

inline void PrintEstimateLine(const std::string& engine, double t_s, const std::string& state,
                              const EventDistances& d, bool json) {
  if (json) {
    const nlohmann::ordered_json j = {{"event", "estimate"},
                                      {"engine", engine},
                                      {"t_s", t_s},
                                      {"state", state},
                                      {"distance_a1_a2_m", d.a1_a2_m},
                                      {"distance_joint_a1_m", d.joint_a1_m},
                                      {"distance_joint_a2_m", d.joint_a2_m},
                                      {"sigma",
                                       {{"distance_a1_a2_m", d.sigma_a1_a2_m},
                                        {"distance_joint_a1_m", d.sigma_joint_a1_m},
                                        {"distance_joint_a2_m", d.sigma_joint_a2_m}}}};
    std::printf("%s\n", j.dump().c_str());
  } else {
    std::printf("t=%7.2f s %-8s %-24s |A1A2| %.4f±%.4f  |OA1| %.4f±%.4f  |OA2| %.4f±%.4f m\n", t_s,
                engine.c_str(), state.c_str(), d.a1_a2_m, d.sigma_a1_a2_m, d.joint_a1_m,
                d.sigma_joint_a1_m, d.joint_a2_m, d.sigma_joint_a2_m);
  }
}

inline void PrintConvergenceLine(const std::string& engine, double t_s, const std::string& from,
                                 const std::string& to, bool json) {
  if (json) {
    std::printf(
        "%s\n",
        nlohmann::json{
            {"event", "convergence"}, {"engine", engine}, {"t_s", t_s}, {"from", from}, {"to", to}}
            .dump()
            .c_str());
  } else {
    std::printf("t=%7.2f s %-8s %s -> %s\n", t_s, engine.c_str(), from.c_str(), to.c_str());
  }
}

// One refined calibration parameter of an in-session update; prior = the stored calibration's.
struct EventParameter {
  std::string name, unit;
  double prior = 0.0, refined = 0.0, posterior_sigma = 0.0;
};

inline void PrintCalibrationUpdateLine(double t_s, int update, int holds,
                                       double hold_angle_spread_rad,
                                       const std::vector<EventParameter>& parameters, bool json) {
  if (json) {
    nlohmann::ordered_json params = nlohmann::ordered_json::array();
    for (const EventParameter& p : parameters) {
      params.push_back({{"name", p.name},
                        {"unit", p.unit},
                        {"prior", p.prior},
                        {"refined", p.refined},
                        {"posterior_sigma", p.posterior_sigma}});
    }
    std::printf("%s\n", nlohmann::ordered_json{{"event", "calibration_update"},
                                               {"t_s", t_s},
                                               {"update", update},
                                               {"holds", holds},
                                               {"parameters", params}}
                            .dump()
                            .c_str());
    return;
  }
  // The parameters that moved by more than their posterior sd, from the stored value.
  std::string moved;
  for (const EventParameter& p : parameters) {
    const double change = p.refined - p.prior;
    if (!(std::abs(change) > p.posterior_sigma)) continue;
    char buf[128];
    std::snprintf(buf, sizeof buf, " %s %+.3g %s;", p.name.c_str(), change, p.unit.c_str());
    moved += buf;
  }
  std::printf("t=%7.2f s calibration update %d (%d holds over %.0f deg):%s\n", t_s, update, holds,
              hold_angle_spread_rad * 180.0 / std::numbers::pi,
              moved.empty() ? " nothing beyond its sd" : moved.c_str());
}

}  // namespace accelpos::cli
