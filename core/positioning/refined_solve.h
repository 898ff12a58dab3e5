#pragma once
// "Refine the calibration from the recording's own static holds, then solve"
// (positioning-math.md §10, §11): the batch least squares (batch_ls.h) run with the
// calibration that RefineCalibrationFromRecording (core/calibration/session_refinement.h)
// derives from the holds of the same recording. When the refinement cannot be done (too few
// holds, no gyro...) or is not accepted (weak data), the stored calibration is used and the
// reason is kept in `refinement_status` / the refinement's warnings: never silently.

#include <optional>
#include <string>

#include "core/calibration/session_refinement.h"
#include "core/common/calibration.h"
#include "core/common/recording.h"
#include "core/common/status.h"
#include "core/positioning/batch_ls.h"

namespace accelpos::positioning {

struct RefinedSolveOptions {
  bool refine = true;
  calibration::RecordingRefinementOptions refinement;
  BatchLsOptions batch;
  Status Validate() const;
};

struct RefinedSolveResult {
  BatchLsResult solve;
  Calibration calibration_used;
  // Set when refinement was attempted and produced a result (accepted or not).
  std::optional<calibration::RecordingRefinementResult> refinement;
  Status refinement_status;  // why no refinement result exists (Ok otherwise)
  bool refined() const { return refinement && refinement->refinement.summary.accepted; }
};

Result<RefinedSolveResult> SolveBatchLsRefined(const Recording& recording,
                                               const Calibration& calibration,
                                               const RefinedSolveOptions& options = {});

}  // namespace accelpos::positioning
