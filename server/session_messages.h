#pragma once
// The pipeline's events (core/session) as the proto messages a live stream sends and an
// upload returns in its history: one conversion for both, so they read the same.
#include "accelpos/v1/positioning.pb.h"
#include "core/session/session_pipeline.h"

namespace accelpos::server {

void EstimateToProto(const session::EstimateEvent& e, v1::Estimate* out);
void ConvergenceToProto(const session::ConvergenceEvent& e, v1::ConvergenceChange* out);

}  // namespace accelpos::server
