#pragma once
// The convergence history of a session (what `accelpos upload` prints before the result and
// what the server stores as "periodic" results): every convergence change, and each engine's
// estimates thinned to one per `every_s` of DATA time (never wall clock, so the history does
// not depend on batching or pacing), plus the estimate at which each state change shows and
// the engine's last one; and every in-session calibration update (what moved, the session's
// holds). A SessionSink, so it runs inside the pipeline's event stream.
#include <array>
#include <string>
#include <vector>

#include "core/calibration/session_refinement.h"
#include "core/common/positioning_result.h"
#include "core/common/status.h"
#include "core/session/session_pipeline.h"

namespace accelpos::session {

// A CalibrationUpdateEvent kept past its call (the event's refinement is valid during it only).
struct CalibrationUpdateRecord {
  long long sample_count = 0;
  double t_s = 0.0;  // time of the raw sample after which it is in force
  int update = 0;    // 1, 2, ... within the session
  int holds = 0;     // holds the refinement used
  double hold_angle_spread_rad = 0.0;
  std::vector<calibration::RefinedParameter> parameters;  // prior = the stored calibration's
  std::string message;  // the refinement's one-line summary (holds, steps, residuals)
};

struct EstimateHistoryOptions {
  double every_s = 1.0;  // > 0, s of data time between kept estimates of one engine
  Status Validate() const;
};

class EstimateHistory final : public SessionSink {
 public:
  // Options must be valid (Validate()); an invalid every_s keeps every estimate.
  explicit EstimateHistory(EstimateHistoryOptions options = {}) : options_(options) {}

  void OnEstimate(const EstimateEvent& e) override;
  void OnConvergence(const ConvergenceEvent& e) override;
  void OnCalibrationUpdate(const CalibrationUpdateEvent& e) override;
  // Appends each engine's latest estimate if it was thinned out (call once, at the end).
  void Finish();

  // In event order (so by t_s within one engine).
  const std::vector<EstimateEvent>& estimates() const { return estimates_; }
  const std::vector<ConvergenceEvent>& changes() const { return changes_; }
  const std::vector<CalibrationUpdateRecord>& calibration_updates() const { return updates_; }

 private:
  static constexpr int kEngines = 4;  // positioning::EngineKind's values
  struct PerEngine {
    bool any_kept = false;
    double last_kept_t_s = 0.0;
    positioning::ConvergenceState last_kept_state =
        positioning::ConvergenceState::kWaitingForStatic;
    bool latest_pending = false;  // `latest` was not kept
    EstimateEvent latest;
  };
  EstimateHistoryOptions options_;
  std::array<PerEngine, kEngines> engines_{};
  std::vector<EstimateEvent> estimates_;
  std::vector<ConvergenceEvent> changes_;
  std::vector<CalibrationUpdateRecord> updates_;
};

// An estimate in the formats.md result shape (method = the engine, converged = its state is
// "converged", the distances' σ from its covariance), as the server stores periodic results.
PositioningResult ResultOfEstimate(const EstimateEvent& e);

}  // namespace accelpos::session
