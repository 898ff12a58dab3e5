#include "core/session/solve_methods.h"

#include <cmath>
#include <optional>
#include <utility>

#include "core/positioning/engine_runner.h"
#include "core/positioning/norm_constraint.h"
#include "core/positioning/refined_solve.h"
#include "core/positioning/rts_smoother.h"
#include "core/session/estimate_history.h"
#include "core/session/session_pipeline.h"

namespace accelpos::session {

using positioning::EngineKind;
using positioning::ParseEngineKind;
using positioning::RefinedSolveOptions;
using positioning::RefinedSolveResult;
using positioning::SolveBatchLsRefined;
using positioning::SolveNormConstraint;

namespace {

// The in-session refined calibration when `refine` and the recording's holds allow one (the
// note says so), else the given one: the batch engines that do not refine by themselves. The
// attempt goes into `out` as batch-ls's does, so that what was refined is reported.
Calibration RefinedOrGiven(const Recording& recording, const Calibration& calibration, bool refine,
                           std::string* note, MethodOutcome* out) {
  if (!refine) return calibration;
  out->refinement_attempted = true;
  auto refined = calibration::RefineCalibrationFromRecording(recording, calibration);
  if (!refined.ok()) {
    out->refinement_status = refined.status();
    return calibration;
  }
  out->refinement = std::move(refined).value();
  if (!out->refinement->refinement.summary.accepted) return calibration;
  *note = " (calibration refined in-session)";
  return out->refinement->refinement.calibration;
}

}  // namespace

Status SolveMethodOptions::Validate() const {
  if (!(history_every_s >= 0.0) || !std::isfinite(history_every_s)) {
    return InvalidArgument("history_every_s must be >= 0 s");
  }
  return Status::Ok();
}

Result<MethodOutcome> SolveWithMethod(const Recording& recording, const Calibration& calibration,
                                      std::string_view method, const SolveMethodOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  MethodOutcome out;
  if (method == "batch-ls") {
    RefinedSolveOptions ro;
    ro.refine = options.refine;
    ACCELPOS_ASSIGN_OR_RETURN(RefinedSolveResult solved,
                              SolveBatchLsRefined(recording, calibration, ro));
    out.refinement_attempted = ro.refine;
    out.message = solved.solve.summary.message +
                  (solved.refined() ? " (calibration refined in-session)" : "") +
                  (solved.joint_status.ok() ? "" : "; " + solved.joint_status.message());
    out.result = std::move(solved.solve.result);
    out.refinement = std::move(solved.refinement);
    out.refinement_status = solved.refinement_status;
    return out;
  }
  if (method == "norm") {
    // The norm constraint estimates biases but not the gyro scale (its largest error), so it
    // also starts from the in-session refined calibration when the holds allow one.
    std::string note;
    const Calibration used = RefinedOrGiven(recording, calibration, options.refine, &note, &out);
    ACCELPOS_ASSIGN_OR_RETURN(auto solved, SolveNormConstraint(recording, used));
    out.result = std::move(solved.result);
    out.message = solved.summary.BriefReport() + note;
    return out;
  }
  if (method == "rts") {
    // A batch engine has the whole recording, and the stored calibration is never good enough
    // (positioning-math.md §10, §11): start from the in-session refined one, as norm does.
    std::string note;
    const Calibration used = RefinedOrGiven(recording, calibration, options.refine, &note, &out);
    ACCELPOS_ASSIGN_OR_RETURN(auto solved, positioning::SolveRts(recording, used));
    out.result = std::move(solved.result);
    out.message = solved.message + note;
    return out;
  }
  ACCELPOS_ASSIGN_OR_RETURN(const EngineKind kind, ParseEngineKind(std::string(method)));
  SessionOptions so;
  so.engines = {kind};
  so.engine.convergence.jump_test = options.slip_test;
  so.engine.refine_calibration = options.refine;
  std::optional<EstimateHistory> history;
  if (options.history_every_s > 0.0) {
    history.emplace(EstimateHistoryOptions{options.history_every_s});
  }
  ACCELPOS_ASSIGN_OR_RETURN(auto outcomes, RunSessionOnRecording(recording, calibration, so,
                                                                 history ? &*history : nullptr));
  if (history) {
    history->Finish();
    out.history = history->estimates();
    out.convergence = history->changes();
    out.calibration_update_history = history->calibration_updates();
  }
  if (outcomes.empty()) return Internal("the session pipeline returned no engine outcome");
  EngineOutcome& o = outcomes.front();
  if (!o.status.ok()) return o.status;
  out.result = std::move(o.run.result);
  out.message = o.run.summary.message;
  out.streaming_refinement = std::move(o.run.summary.refinement);
  out.calibration_updates = o.run.summary.calibration_updates;
  return out;
}

std::string TrustedMethod(const Recording& recording) {
  return recording.header.channels.accel[1] ? "batch-ls" : "norm";
}

}  // namespace accelpos::session
