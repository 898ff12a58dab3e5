#pragma once
// The pipeline's events (core/session) as the proto messages a live stream sends and an
// upload returns in its history: one conversion for both, so they read the same.
#include <string>

#include "accelpos/v1/positioning.pb.h"
#include "core/common/positioning_result.h"
#include "core/session/session_pipeline.h"
#include "storage/types.h"

namespace accelpos::server {

void EstimateToProto(const session::EstimateEvent& e, v1::Estimate* out);
void ConvergenceToProto(const session::ConvergenceEvent& e, v1::ConvergenceChange* out);
void CalibrationUpdateToProto(const session::CalibrationUpdateEvent& e, v1::CalibrationUpdate* out);

// The stored rows of a session's results: an estimate of its convergence history ("periodic",
// at the estimate's data time) and an engine's final result (at the session's last sample).
storage::StoredResult PeriodicResultOf(const std::string& session_id,
                                       const session::EstimateEvent& e);
storage::StoredResult FinalResultOf(const std::string& session_id, double data_t_s,
                                    const PositioningResult& result);

}  // namespace accelpos::server
