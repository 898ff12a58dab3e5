#pragma once
// One positioning engine, by name, on a whole recording: the dispatch `accelpos solve` and the
// server's PositioningService.Upload share, so offline and uploaded results are identical.
// batch-ls refines the calibration from the recording's holds first (positioning-math.md §10,
// §11) unless told not to; norm starts from that refined calibration when it is accepted; the
// streaming engines (rls, ekf-aug, ekf, analytic) run through the session pipeline exactly as
// in a live server session.
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/calibration/session_refinement.h"
#include "core/common/calibration.h"
#include "core/common/positioning_result.h"
#include "core/common/recording.h"
#include "core/common/status.h"
#include "core/session/estimate_history.h"
#include "core/session/session_pipeline.h"

namespace accelpos::session {

struct SolveMethodOptions {
  // batch-ls, norm, rts: refine the calibration from the recording's holds; the streaming
  // engines: refine it in-session as the holds come (EngineRunOptions::refine_calibration)
  bool refine = true;
  // ekf, ekf-aug: also run the jump test for a slipped sensor (ConvergenceOptions::jump_test,
  // on by default as there; `solve --no-slip-test` clears it).
  bool slip_test = true;
  // Streaming engines: keep the convergence history (estimate_history.h) thinned to one
  // estimate per this many seconds of data; 0: none. Batch engines have no history.
  double history_every_s = 0.0;
  Status Validate() const;
};

struct MethodOutcome {
  PositioningResult result;
  std::string message;  // one-line summary of the engine's run
  // The batch engines (batch-ls, norm, rts) with refine: a refinement from the recording's
  // holds was attempted. `refinement` holds its result (accepted or not: the engine used its
  // calibration only when accepted); when none could be made, `refinement_status` says why.
  bool refinement_attempted = false;
  std::optional<calibration::RecordingRefinementResult> refinement;
  Status refinement_status;
  // Streaming engines with refine: the in-session refinement in force at the end (none when no
  // refined calibration went into force) and how many times one did.
  std::optional<calibration::SessionRefinementResult> streaming_refinement;
  int calibration_updates = 0;
  // With SolveMethodOptions::history_every_s (streaming engines only), in event order.
  std::vector<EstimateEvent> history;
  std::vector<ConvergenceEvent> convergence;
  std::vector<CalibrationUpdateRecord> calibration_update_history;
};

// "analytic", "ekf", "ekf-aug", "rls", "norm", "batch-ls", "rts" (rts_smoother.h; like norm it
// starts from the refined calibration). InvalidArgument for another name.
Result<MethodOutcome> SolveWithMethod(const Recording& recording, const Calibration& calibration,
                                      std::string_view method,
                                      const SolveMethodOptions& options = {});

// The engine the product trusts most for the data: batch-ls when A2 is present, else norm.
std::string TrustedMethod(const Recording& recording);

}  // namespace accelpos::session
