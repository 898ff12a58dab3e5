#include "server/session_messages.h"

#include "core/calibration/compute.h"
#include "core/io/calibration_json.h"
#include "core/session/estimate_history.h"
#include "server/log.h"
#include "storage/calibration_components.h"

namespace accelpos::server {

void EstimateToProto(const session::EstimateEvent& e, v1::Estimate* out) {
  out->set_engine(positioning::EngineKindName(e.engine));
  out->set_t_s(e.t_s);
  out->set_sample_count(static_cast<std::uint64_t>(e.sample_count));
  out->set_omega_rad_s(e.omega_rad_s);
  out->set_alpha_rad_s2(e.alpha_rad_s2);
  auto vec = [](v1::Vec2* v, const Vec2& x) {
    v->set_x(x.x());
    v->set_y(x.y());
  };
  vec(out->mutable_l_in_a1(), e.estimate.l_in_a1);
  vec(out->mutable_r_in_a1(), e.estimate.r_in_a1);
  // positioning_result.h: joint_in_a1 = l/2 − r.
  vec(out->mutable_joint_in_a1(), 0.5 * e.estimate.l_in_a1 - e.estimate.r_in_a1);
  out->set_distance_a1_a2_m(e.distances.a1_a2);
  out->set_distance_joint_a1_m(e.distances.joint_a1);
  out->set_distance_joint_a2_m(e.distances.joint_a2);
  out->set_sigma_distance_a1_a2_m(e.distances.sigma_a1_a2);
  out->set_sigma_distance_joint_a1_m(e.distances.sigma_joint_a1);
  out->set_sigma_distance_joint_a2_m(e.distances.sigma_joint_a2);
  out->set_state(positioning::ConvergenceStateName(e.state));
}

namespace {

void RefinedParameterToProto(const calibration::RefinedParameter& p, v1::RefinedParameter* out) {
  out->set_name(p.name);
  out->set_unit(p.unit);
  out->set_prior(p.prior);
  out->set_refined(p.refined);
  out->set_prior_sigma(p.prior_sigma);
  out->set_posterior_sigma(p.posterior_sigma);
  out->set_prior_dominated(p.prior_dominated);
}

}  // namespace

void ConvergenceToProto(const session::ConvergenceEvent& e, v1::ConvergenceChange* out) {
  out->set_engine(positioning::EngineKindName(e.engine));
  out->set_t_s(e.t_s);
  out->set_sample_count(static_cast<std::uint64_t>(e.sample_count));
  out->set_from_state(positioning::ConvergenceStateName(e.from));
  out->set_to_state(positioning::ConvergenceStateName(e.to));
}

void CalibrationUpdateToProto(const session::CalibrationUpdateEvent& e,
                              v1::CalibrationUpdate* out) {
  out->set_t_s(e.t_s);
  out->set_sample_count(static_cast<std::uint64_t>(e.sample_count));
  out->set_update(e.update);
  if (!e.refinement) return;
  const calibration::SessionRefinementResult& r = *e.refinement;
  out->set_holds(r.summary.holds);
  out->set_hold_angle_spread_rad(r.summary.hold_angle_spread_rad);
  for (const calibration::RefinedParameter& p : r.parameters) {
    RefinedParameterToProto(p, out->add_parameters());
  }
  out->set_calibration_json(CalibrationToJson(r.calibration, -1));
  out->set_message(r.summary.message);
}

void CalibrationUpdateToProto(const session::CalibrationUpdateRecord& r,
                              v1::CalibrationUpdate* out) {
  out->set_t_s(r.t_s);
  out->set_sample_count(static_cast<std::uint64_t>(r.sample_count));
  out->set_update(r.update);
  out->set_holds(r.holds);
  out->set_hold_angle_spread_rad(r.hold_angle_spread_rad);
  for (const calibration::RefinedParameter& p : r.parameters) {
    RefinedParameterToProto(p, out->add_parameters());
  }
  out->set_message(r.message);
}

storage::StoredResult PeriodicResultOf(const std::string& session_id,
                                       const session::EstimateEvent& e) {
  storage::StoredResult row;
  row.session_id = session_id;
  row.data_t_s = e.t_s;
  row.kind = storage::ResultKind::kPeriodic;
  row.convergence = e.state == positioning::ConvergenceState::kConverged
                        ? storage::ConvergenceState::kConverged
                        : storage::ConvergenceState::kConverging;
  row.result = session::ResultOfEstimate(e);
  return row;
}

storage::StoredResult FinalResultOf(const std::string& session_id, double data_t_s,
                                    const PositioningResult& result) {
  storage::StoredResult row;
  row.session_id = session_id;
  row.data_t_s = data_t_s;
  row.kind = storage::ResultKind::kFinal;
  row.convergence = result.converged ? storage::ConvergenceState::kConverged
                                     : storage::ConvergenceState::kNotConverged;
  row.result = result;
  return row;
}

void ProposeRefinedCalibration(
    storage::Store* store, const std::string& sensor_set, const std::string& session_id,
    const Calibration& refined, Metrics* metrics,
    google::protobuf::RepeatedPtrField<v1::CalibrationVersionRef>* proposed) {
  const std::string now = calibration::NowIso8601Utc();
  std::vector<storage::CalibrationVersion> proposals;
  for (const storage::ComponentValue& c : storage::SplitIntoComponents(refined)) {
    if (!c.provenance || c.provenance->method != "session-refinement") continue;
    storage::CalibrationVersion v = storage::ProposedVersionOf(sensor_set, c);
    v.provenance->by = "session " + session_id;
    v.provenance->created_at = now;
    v.session_id = session_id;
    proposals.push_back(std::move(v));
  }
  if (proposals.empty()) return;
  auto stored = store->ProposeCalibrations(proposals);
  if (!stored.ok()) {
    if (metrics) metrics->DatabaseError();
    LogError("proposing the refined calibration failed",
             {{"session", session_id}, {"error", stored.status().message()}});
    return;
  }
  for (const storage::CalibrationVersion& v : *stored) {
    v1::CalibrationVersionRef* ref = proposed->Add();
    ref->set_component(v.component);
    ref->set_version(v.version);
  }
}

}  // namespace accelpos::server
