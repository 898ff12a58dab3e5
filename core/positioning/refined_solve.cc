#include "core/positioning/refined_solve.h"

namespace accelpos::positioning {

Status RefinedSolveOptions::Validate() const {
  ACCELPOS_RETURN_IF_ERROR(refinement.Validate());
  ACCELPOS_RETURN_IF_ERROR(joint_options.Validate());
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
  // The joint solve also runs when the holds alone were too weak to be accepted (it starts
  // from the stored calibration then): the dynamic phase sees gravity at every swept angle.
  if (options.joint && out.refinement && out.refinement->refinement.summary.converged) {
    auto joint = RefineCalibrationAndGeometry(recording, calibration, *out.refinement,
                                              out.solve.result, options.joint_options);
    if (joint.ok() && joint->summary.converged && joint->refinement.summary.accepted) {
      out.solve.result = joint->result;
      out.solve.summary.message += "; " + joint->summary.message;
      out.calibration_used = joint->refinement.calibration;
      out.refinement->refinement = std::move(joint->refinement);
      out.joint = joint->summary;
    } else if (!joint.ok()) {
      out.joint_status = joint.status();
    } else {
      out.joint_status = FailedPrecondition("joint refinement: " + joint->summary.message);
    }
  }
  return out;
}

}  // namespace accelpos::positioning
