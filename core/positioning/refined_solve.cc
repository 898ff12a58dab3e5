#include "core/positioning/refined_solve.h"

namespace accelpos::positioning {

Status RefinedSolveOptions::Validate() const {
  ACCELPOS_RETURN_IF_ERROR(refinement.Validate());
  return batch.Validate();
}

Result<RefinedSolveResult> SolveBatchLsRefined(const Recording& recording,
                                               const Calibration& calibration,
                                               const RefinedSolveOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  RefinedSolveResult out;
  out.calibration_used = calibration;
  if (options.refine) {
    auto refined =
        calibration::RefineCalibrationFromRecording(recording, calibration, options.refinement);
    if (refined.ok()) {
      if (refined->refinement.summary.accepted) {
        out.calibration_used = refined->refinement.calibration;
      }
      out.refinement = std::move(*refined);
    } else if (refined.status().code() == StatusCode::kFailedPrecondition) {
      // Data that cannot refine (e.g. fewer than 2 holds): solve with the stored calibration,
      // and say why.
      out.refinement_status = refined.status();
    } else {
      return refined.status();
    }
  }
  BatchLsOptions batch = options.batch;
  if (batch.noise_ranges.empty() && out.refinement) {
    for (const auto& h : out.refinement->holds)
      batch.noise_ranges.emplace_back(h.begin_index, h.end_index);
  }
  ACCELPOS_ASSIGN_OR_RETURN(out.solve, SolveBatchLs(recording, out.calibration_used, batch));
  return out;
}

}  // namespace accelpos::positioning
