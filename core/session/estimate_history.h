#pragma once
// The convergence history of a session (what `accelpos upload` prints before the result and
// what the server stores as "periodic" results): every convergence change, and each engine's
// estimates thinned to one per `every_s` of DATA time (never wall clock, so the history does
// not depend on batching or pacing), plus the estimate at which each state change shows and
// the engine's last one. A SessionSink, so it runs inside the pipeline's event stream.
#include <array>
#include <vector>

#include "core/common/positioning_result.h"
#include "core/common/status.h"
#include "core/session/session_pipeline.h"

namespace accelpos::session {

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
  // Appends each engine's latest estimate if it was thinned out (call once, at the end).
  void Finish();

  // In event order (so by t_s within one engine).
  const std::vector<EstimateEvent>& estimates() const { return estimates_; }
  const std::vector<ConvergenceEvent>& changes() const { return changes_; }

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
};

// An estimate in the formats.md result shape (method = the engine, converged = its state is
// "converged", the distances' σ from its covariance), as the server stores periodic results.
PositioningResult ResultOfEstimate(const EstimateEvent& e);

}  // namespace accelpos::session
