#include "core/session/estimate_history.h"

#include <cmath>
#include <utility>

namespace accelpos::session {

using positioning::ConvergenceState;

Status EstimateHistoryOptions::Validate() const {
  if (!(every_s > 0.0) || !std::isfinite(every_s)) {
    return InvalidArgument("history every_s must be a positive number of seconds");
  }
  return Status::Ok();
}

void EstimateHistory::OnEstimate(const EstimateEvent& e) {
  const auto k = static_cast<std::size_t>(e.engine);
  if (k >= engines_.size()) return;
  PerEngine& p = engines_[k];
  const bool due =
      !p.any_kept || !(e.t_s < p.last_kept_t_s + options_.every_s) || e.state != p.last_kept_state;
  if (due) {
    estimates_.push_back(e);
    p.any_kept = true;
    p.last_kept_t_s = e.t_s;
    p.last_kept_state = e.state;
    p.latest_pending = false;
  } else {
    p.latest = e;
    p.latest_pending = true;
  }
}

void EstimateHistory::OnConvergence(const ConvergenceEvent& e) { changes_.push_back(e); }

void EstimateHistory::OnCalibrationUpdate(const CalibrationUpdateEvent& e) {
  CalibrationUpdateRecord r;
  r.sample_count = e.sample_count;
  r.t_s = e.t_s;
  r.update = e.update;
  if (e.refinement != nullptr) {
    r.holds = e.refinement->summary.holds;
    r.hold_angle_spread_rad = e.refinement->summary.hold_angle_spread_rad;
    r.parameters = e.refinement->parameters;
    r.message = e.refinement->summary.message;
  }
  updates_.push_back(std::move(r));
}

void EstimateHistory::Finish() {
  for (PerEngine& p : engines_) {
    if (!p.latest_pending) continue;
    estimates_.push_back(p.latest);
    p.any_kept = true;
    p.last_kept_t_s = p.latest.t_s;
    p.last_kept_state = p.latest.state;
    p.latest_pending = false;
  }
}

PositioningResult ResultOfEstimate(const EstimateEvent& e) {
  PositioningResult r;
  r.method = positioning::EngineKindName(e.engine);
  r.converged = e.state == ConvergenceState::kConverged;
  r.l_in_a1 = e.estimate.l_in_a1;
  r.r_in_a1 = e.estimate.r_in_a1;
  r.DeriveFromLR();
  r.sigma.distance_a1_a2_m = e.distances.sigma_a1_a2;
  r.sigma.distance_joint_a1_m = e.distances.sigma_joint_a1;
  r.sigma.distance_joint_a2_m = e.distances.sigma_joint_a2;
  r.extra["t_s"] = e.t_s;
  r.extra["state"] = positioning::ConvergenceStateName(e.state);
  r.extra["omega_rad_s"] = e.omega_rad_s;
  r.extra["alpha_rad_s2"] = e.alpha_rad_s2;
  return r;
}

}  // namespace accelpos::session
