#pragma once
// The pipeline's events (core/session) as the proto messages a live stream sends and an
// upload returns in its history: one conversion for both, so they read the same.
#include <string>
#include <vector>

#include "accelpos/v1/positioning.pb.h"
#include "core/common/calibration.h"
#include "core/common/positioning_result.h"
#include "core/common/status.h"
#include "core/session/estimate_history.h"
#include "core/session/session_pipeline.h"
#include "server/metrics.h"
#include "storage/store.h"
#include "storage/types.h"

namespace accelpos::server {

void EstimateToProto(const session::EstimateEvent& e, v1::Estimate* out);
void ConvergenceToProto(const session::ConvergenceEvent& e, v1::ConvergenceChange* out);
void CalibrationUpdateToProto(const session::CalibrationUpdateEvent& e, v1::CalibrationUpdate* out);
// An update as the convergence history keeps it (an upload's): calibration_json stays empty.
void CalibrationUpdateToProto(const session::CalibrationUpdateRecord& r,
                              v1::CalibrationUpdate* out);

// The stored rows of a session's results: an estimate of its convergence history ("periodic",
// at the estimate's data time) and an engine's final result (at the session's last sample).
storage::StoredResult PeriodicResultOf(const std::string& session_id,
                                       const session::EstimateEvent& e);
storage::StoredResult FinalResultOf(const std::string& session_id, double data_t_s,
                                    const PositioningResult& result);

// The positioning issue: the in-session refinement "becomes a proposed new calibration version
// in the service" (service.md: a version computed inside a session is proposed). Files the
// components of `refined` that the refinement changed (provenance "session-refinement") as new
// proposed versions of `sensor_set`, by `session_id`, in one transaction, and appends each to
// `proposed`. A failure is logged and counted in `metrics` (when given) and leaves `proposed`
// as it was: a session's close or an upload stands without its proposal.
void ProposeRefinedCalibration(
    storage::Store* store, const std::string& sensor_set, const std::string& session_id,
    const Calibration& refined, Metrics* metrics,
    google::protobuf::RepeatedPtrField<v1::CalibrationVersionRef>* proposed);

}  // namespace accelpos::server
