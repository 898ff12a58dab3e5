#pragma once
// Convergence status of a streaming positioning engine, with positioning-math.md §12's
// definitions:
// - sigma: the standard deviation of each of the three distances (from the engine's
//   covariance of [r, l], first-order propagation, engine_sample.h DistancesOf);
// - converged: every sigma ≤ max(1 % of the value, 2 mm) AND, over the last
//   `stability_window_s` of MOTION time (static samples do not advance this clock), every
//   distance moved by less than the same bound;
// - excitation E = Σ (omega⁴ + alpha²)·dt over dynamic samples; below min_excitation the
//   state is "insufficient excitation". The default 1.0 (rad/s²)²·s is ≈ 4× what white
//   accelerometer-difference noise of 0.03 m/s² (datasheet, per axis) needs for a 2 mm sigma
//   at 1 kHz (σ² ≈ σ_d² / (E·fs) → E ≥ 0.23); the factor covers the noise's correlation.
// - diverged / sensor moved: a chi-square test on the mean of the last nis_window normalised
//   innovation squares (NIS, χ²(5) each for a consistent 5-measurement EKF). Neighbouring
//   innovations are correlated (the accelerometers' 50 Hz pole, the smoothed gyro), so the
//   window counts as nis_window / nis_correlation_samples independent χ²(5) draws; the
//   threshold is its Wilson–Hilferty (1 − nis_false_alarm) quantile, times nis_model_factor,
//   which absorbs the steady model error of real data (calibration residue) that makes the
//   NIS exceed 5 even without a slip. A detection asks the engine to re-open its distance
//   covariance and restarts the stability window.
// Memory: a fixed ring of estimates (preallocated) and a ring of NIS values.

#include <string>
#include <vector>

#include "core/common/archive.h"
#include "core/common/status.h"
#include "core/positioning/engine_sample.h"

namespace accelpos::positioning {

enum class ConvergenceState {
  kWaitingForStatic,
  kAligning,
  kInsufficientExcitation,
  kConverging,
  kConverged,
  kDiverged,  // innovations inconsistent with the model: sensor moved
};
const char* ConvergenceStateName(ConvergenceState s);

struct ConvergenceOptions {
  double stability_window_s = 10.0;   // §12
  double relative_sigma = 0.01;       // §12: 1 % …
  double absolute_sigma_m = 0.002;    // … or 2 mm, whichever is larger
  double min_excitation = 1.0;        // (rad/s²)²·s, see above
  double dynamic_omega_rad_s = 0.05;  // a sample is dynamic when |omega| or |alpha|·1 s exceeds
  int nis_window = 2000;              // samples
  double nis_correlation_samples = 20.0;
  double nis_false_alarm = 1e-6;
  double nis_model_factor = 3.0;
  int nis_holdoff_samples = 5000;  // after a detection (the re-opened filter's transient)
  int history_capacity = 8192;     // estimates kept for the stability window
  Status Validate() const;
};

class ConvergenceMonitor {
 public:
  static Result<ConvergenceMonitor> Create(const ConvergenceOptions& options = {});

  // Per sample (after alignment): accumulates E and motion time; `nis` < 0 when the engine
  // has none. Returns true when the innovation test fires (the caller re-opens the engine).
  bool PushSample(const EngineSample& s, double dt_s, double nis);
  // Marks the phases before the engine runs.
  void SetPhase(ConvergenceState s) { state_ = s; }
  // At each estimate (every K samples): updates the state.
  ConvergenceState Update(double t_s, const EngineEstimate& e);

  ConvergenceState state() const { return state_; }
  double excitation() const { return excitation_; }
  double motion_time_s() const { return motion_time_s_; }
  int slips_detected() const { return slips_; }
  // Recording time from which the state has stayed kConverged (negative: not converged now).
  double converged_since_s() const { return converged_since_s_; }
  double nis_threshold() const { return nis_threshold_; }
  double last_nis_mean() const { return last_nis_mean_; }
  void Save(ArchiveWriter* w) const;
  Status Load(ArchiveReader* r);

 private:
  ConvergenceMonitor() = default;
  struct HistoryEntry {
    double motion_time_s = 0.0;
    double d[3] = {0, 0, 0};
  };
  ConvergenceOptions options_;
  ConvergenceState state_ = ConvergenceState::kWaitingForStatic;
  double excitation_ = 0.0;
  double motion_time_s_ = 0.0;
  std::vector<HistoryEntry> history_;
  int history_write_ = 0, history_count_ = 0;
  std::vector<double> nis_;
  int nis_write_ = 0, nis_count_ = 0;
  double nis_sum_ = 0.0;
  double nis_threshold_ = 0.0;
  double last_nis_mean_ = 0.0;
  int holdoff_ = 0;
  int slips_ = 0;
  bool diverged_pending_ = false;
  double converged_since_s_ = -1.0;
};

// Upper (1 − p) quantile of χ²(k) by Wilson–Hilferty (relative error < 1e-3 for k ≥ 10).
double ChiSquareUpperQuantile(double k, double p);

}  // namespace accelpos::positioning
