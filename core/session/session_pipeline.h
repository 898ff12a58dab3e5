#pragma once
// The streaming session pipeline shared by the CLI (`accelpos solve`, offline) and the server
// (one per live session): raw samples (volts, counts or SI) → calibration conversion →
// smoothing and delay alignment → static detection and frame alignment → the engines →
// estimate events and convergence events (positioning issue, "The session pipeline").
//
// Invariants:
// - A batch is validated whole before any sample of it is applied: a bad batch changes
//   nothing (the error names the sample's index in the batch and the field).
// - Estimates are emitted by sample count (every `estimate_every_samples` samples each
//   engine has consumed), never by wall clock, so the events do not depend on how samples
//   are cut into batches or on pacing.
// - Memory is bounded per session: the runner holds fixed-size rings sized at Create()
//   (smoother windows, the initial static buffer, the convergence history). The engines share
//   it: one front end (conversion, smoothing, holds, refinement) feeds them all, and each one
//   sees exactly what it sees alone.

#include <memory>
#include <string>
#include <vector>

#include "core/common/calibration.h"
#include "core/common/recording.h"
#include "core/common/status.h"
#include "core/positioning/convergence.h"
#include "core/positioning/engine_runner.h"

namespace accelpos::session {

struct SessionOptions {
  // Streaming engines to run, behind one front end. Default: the streaming least squares
  // (the most accurate streaming engine) and the augmented EKF.
  std::vector<positioning::EngineKind> engines = {positioning::EngineKind::kRls,
                                                  positioning::EngineKind::kEkfAugmented};
  int estimate_every_samples = 500;
  // A step of t below 1/f × the nominal period is refused (duplicate, wrong rate); one above
  // f × the period is a gap: bridged up to max_bridged_gap_s (the engines start a new stretch
  // and keep their state, EngineRunOptions::gap_factor; the gravity angle carried across is off
  // by gap³·|ω''|/12: 1 mrad for 0.1 s on the thesis motion). A longer gap, up to max_gap_s,
  // loses the gravity angle: the engines wait for the next static hold to re-anchor it (state
  // waiting_for_static meanwhile, EngineRunOptions::reanchor_gap_s), so a gateway that lost
  // seconds of samples goes on; a longer one is refused (a clock jump, or a different session).
  double max_period_factor = 2.0;
  double max_bridged_gap_s = 0.1;
  double max_gap_s = 3600.0;
  positioning::EngineRunOptions engine;  // estimate_every is replaced by the above
  Status Validate() const;
};

struct EstimateEvent {
  positioning::EngineKind engine = positioning::EngineKind::kRls;
  long long sample_count = 0;  // raw samples pushed into the session when it was taken
  double t_s = 0.0;            // time of the (delay-aligned) sample the estimate refers to
  double omega_rad_s = 0.0;
  double alpha_rad_s2 = 0.0;
  positioning::EngineEstimate estimate;
  positioning::DistanceTriple distances;
  positioning::ConvergenceState state = positioning::ConvergenceState::kWaitingForStatic;
};

struct ConvergenceEvent {
  positioning::EngineKind engine = positioning::EngineKind::kRls;
  long long sample_count = 0;
  double t_s = 0.0;  // time of the raw sample after which the state changed
  positioning::ConvergenceState from = positioning::ConvergenceState::kWaitingForStatic;
  positioning::ConvergenceState to = positioning::ConvergenceState::kWaitingForStatic;
};

// The in-session refinement put a new calibration in force (EngineRunOptions::
// refine_calibration): what moved and by how much. One per update per session: the engines
// share the front end that refines the calibration.
struct CalibrationUpdateEvent {
  long long sample_count = 0;
  double t_s = 0.0;  // time of the raw sample after which it is in force
  int update = 0;    // 1 for the first update of the session, then 2, 3, ...
  // Valid during the call only.
  const calibration::SessionRefinementResult* refinement = nullptr;
};

class SessionSink {
 public:
  virtual ~SessionSink() = default;
  virtual void OnEstimate(const EstimateEvent& e) = 0;
  virtual void OnConvergence(const ConvergenceEvent& e) = 0;
  virtual void OnCalibrationUpdate(const CalibrationUpdateEvent& /*e*/) {}
};

// One engine's final outcome: a result, or why there is none (e.g. no static period).
struct EngineOutcome {
  positioning::EngineKind engine = positioning::EngineKind::kRls;
  Status status;
  positioning::EngineRunResult run;  // valid when status.ok()
};

class SessionPipeline {
 public:
  static Result<std::unique_ptr<SessionPipeline>> Create(const Calibration& calibration,
                                                         RawUnits units, const ChannelSet& channels,
                                                         double nominal_rate_hz,
                                                         const SessionOptions& options = {});
  // Validates, then processes the batch in order; events go to `sink` (may be null).
  Status Push(const Sample* samples, size_t n, SessionSink* sink);
  // Every engine's current result (the session goes on; call at close for the final one).
  std::vector<EngineOutcome> Results();

  // The full state in a versioned binary form (core/common/archive.h), compressed (zstd), for
  // checkpoints.
  // Restore() needs a pipeline created with the same calibration, units, channels, rate and
  // options; continuing after it gives bit-identical events to never having stopped. A blob
  // that does not fit is refused (DataLoss) and leaves the pipeline unusable.
  std::string Checkpoint() const;
  Status Restore(const std::string& blob);

  long long samples() const { return samples_; }
  double last_t_s() const { return last_t_s_; }
  const SessionOptions& options() const { return options_; }

 private:
  SessionPipeline() = default;
  Status Validate(const Sample* samples, size_t n) const;

  SessionOptions options_;
  ChannelSet channels_;
  double nominal_period_s_ = 0.0;
  std::unique_ptr<positioning::EngineRunner> runner_;  // every engine, one front end
  std::vector<positioning::ConvergenceState> states_;  // per engine, as last reported
  long long estimates_seen_ = 0;  // the engines take their estimates at the same samples
  int calibration_updates_seen_ = 0;
  long long samples_ = 0;
  double last_t_s_ = 0.0;
};

// Offline: a whole recording through the pipeline, in one pass (the CLI's `solve` for the
// streaming engines). The nominal rate is the recording's median rate.
Result<std::vector<EngineOutcome>> RunSessionOnRecording(const Recording& recording,
                                                         const Calibration& calibration,
                                                         const SessionOptions& options,
                                                         SessionSink* sink);

}  // namespace accelpos::session
