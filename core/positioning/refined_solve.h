#pragma once
// "Refine the calibration from the recording's own static holds, then solve"
// (positioning-math.md §10, §11): the batch least squares (batch_ls.h) run with the
// calibration that RefineCalibrationFromRecording (core/calibration/session_refinement.h)
// derives from the holds of the same recording. When the refinement cannot be done (too few
// holds, no gyro...) or is not accepted (weak data), the stored calibration is used and the
// reason is kept in `refinement_status` / the refinement's warnings: never silently.
//
// With `joint` (the default) the refinement (converged, accepted or not) and the batch
// solution are the starting
// point of the joint solve of calibration and geometry (joint_refinement.h), whose result
// replaces both: the geometry, the calibration used and the refinement report (posterior σ of
// the joint problem). When the joint solve cannot run, the two-step result stays and
// `joint_status` says why.

#include <optional>
#include <string>

#include "core/calibration/session_refinement.h"
#include "core/common/calibration.h"
#include "core/common/recording.h"
#include "core/common/status.h"
#include "core/positioning/batch_ls.h"
#include "core/positioning/joint_refinement.h"

namespace accelpos::positioning {

struct RefinedSolveOptions {
  bool refine = true;
  calibration::RecordingRefinementOptions refinement;
  BatchLsOptions batch;
  bool joint = true;
  JointRefinementOptions joint_options;
  Status Validate() const;
};

struct RefinedSolveResult {
  BatchLsResult solve;
  Calibration calibration_used;
  // Set when refinement was attempted and produced a result (accepted or not).
  std::optional<calibration::RecordingRefinementResult> refinement;
  Status refinement_status;                     // why no refinement result exists (Ok otherwise)
  std::optional<JointRefinementSummary> joint;  // set when the joint solve gave the result
  Status joint_status;                          // why it did not (Ok otherwise)
  bool refined() const { return refinement && refinement->refinement.summary.accepted; }
};

Result<RefinedSolveResult> SolveBatchLsRefined(const Recording& recording,
                                               const Calibration& calibration,
                                               const RefinedSolveOptions& options = {});

}  // namespace accelpos::positioning
