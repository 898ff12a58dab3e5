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
// - sensor moved, the jump test (ConvergenceOptions::jump_test, engines that give
//   EkfStepInfo::score_l): the
//   NIS mean above dilutes a slip among five channels and every static sample (measured on
//   the thesis: a 5 cm slip of a2 moved the NIS mean from 5.9 to 6.3 against a threshold of
//   20, undetected). A jump Δ of l = A2 − A1 (whichever sensor slips) instead adds H_dl Δ to
//   each difference innovation, coherently, so the generalised likelihood ratio of a jump
//   (Willsky & Jones 1976) over the last nis_window samples, T = bᵀ F⁻¹ b with
//   b = Σ H_dlᵀ S_dd⁻¹ ν_d and F = Σ H_dlᵀ S_dd⁻¹ H_dl (ekf_seed.h), grows as Δᵀ F Δ; it is
//   χ²(2) for white innovations and no jump. The sums are kept per block of
//   jump_block_samples (a ring of blocks, no drift from subtraction); the test runs at the end
//   of each block, on T divided by its own running scale. Threshold: jump_noise_factor × the
//   χ²(2) (1 − nis_false_alarm) quantile (exactly −2 ln p); see the options for the scale and
//   the factor.
// Memory: fixed rings (core/common/fixed_ring.h) of estimate buckets (preallocated), of NIS
// values (allocated at the first innovation: nis_window doubles) and of the jump test's blocks
// and delayed statistics (nis_window / jump_block_samples each).

#include <string>
#include <vector>

#include "core/common/archive.h"
#include "core/common/fixed_ring.h"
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
  // The NIS mean must stay above its threshold for this many further moving samples: the
  // start of a large move (a step of alpha the white-jerk model lags, and the gravity the
  // calibration leaves away from the last hold, EngineRunOptions::calibration_noise) lifts it
  // for about a second, and a detection there re-opened the distances with too little motion
  // left to re-converge (long_arm seed 24, true calibration, seed EKF: 0.8 % before a detection
  // at the start of the recording's last move, 4.5 % at the end; 48 % with the calibration
  // noise; 2.4 % with this persistence). A real slip's NIS stays up: it is detected 2 s later.
  int nis_persist_samples = 2000;
  // On by default for both EKFs (`solve --no-slip-test` turns it off). It runs only while the
  // latest estimate's sds are within the §12 bound (a filter whose P is that small cannot
  // absorb a jump by itself; one still converging, or re-opened by a calibration update,
  // adapts to a slip on its own), and the engine runner arms it only once the session has
  // refined its calibration (the stored calibration's errors follow the motion as a moved
  // sensor's do). With both, and T scaled by its own level (below; 25 Dec 2026, every
  // scenario × seeds 1-10 × true and perturbed calibration, scripts/bench/slip_sweep): false
  // alarms ekf-aug 27 → 2 of 160 runs, seed EKF 6 → 2, none of them moving a worst error; a
  // (0.03, −0.04) m slip of a2 at 45 s on ten thesis seeds detected in 39 of 40 runs (21
  // before). On by default since session 20: the accuracy bench (seeds 1-15, 1671 engine runs)
  // changed in 3 runs by ≤ 0.4 points, no worst error moved; it costs the seed configuration
  // 1.5-3.1 % of its samples/s (docs/accuracy.md, last section).
  bool jump_test = true;
  int jump_block_samples = 100;  // the window is nis_window / this many whole blocks
  // Innovations are not white: the accelerometers' low-pass, the ADC step and the filter's own
  // kinematic errors correlate neighbouring samples, which inflates T's scale by the sum of
  // the autocorrelation (how much depends on the sensors: without noise, the ADC step alone
  // made it ≈ 10× the thesis's), and the calibration residue adds a slowly varying mismatch that
  // a 2 s window sees as a small jump. So T is divided by its own scale, the running mean of
  // T/2 over the last jump_scale_tests windows that ended a window or more ago (a constant
  // false-alarm-rate detector: T/2's mean is 1 for white innovations, and the scale is at least
  // that), and compared with jump_noise_factor × the χ²(2) quantile. The factor is MEASURED:
  // on the thesis seeds 17, 23, 29, 37, 41 (true and perturbed calibration, both EKFs) the
  // lowest scaled T held over 10 consecutive blocks peaked at 5–77 without a slip and at 89–1077
  // within 10 s of a (0.03, −0.04) m slip of a2; 3 × 27.6 = 83 lies between. (Unscaled, with a
  // factor of 20: no slip 50–360, a slip 570–1100, and the false alarms of
  // scripts/bench/slip_sweep, which the scale removes: 160 runs, ekf 7 → 2, docs/accuracy.md.)
  // slip_detection_test.cc keeps the rates.
  double jump_noise_factor = 3.0;
  // The scale's memory (tests, one per block: 20 s of moving samples) and the tests it needs
  // before the first decision (2 s beyond the window).
  int jump_scale_tests = 200;
  int jump_scale_min_tests = 20;
  // A slip persists (every later window holds the jump until the filter adapts), a model
  // mismatch of one stretch of motion does not: the test fires only after this many
  // consecutive block tests above the threshold (10 blocks of 100 samples = 1 s at 1 kHz,
  // half the window: the jump then fills at least half of it).
  int jump_persist_blocks = 10;
  // The stability window's history: estimates within history_bucket_s of motion time share one
  // entry (each distance's min and max), so the ring holds stability_window_s / bucket + 2
  // entries whatever the estimate rate (it held 8192 estimates, 262 kB per engine, which an
  // estimate every sample filled in 8 s, before the 10 s window). The window's start is then
  // known to within a bucket: the test may look up to one bucket further back (stricter).
  double history_bucket_s = 0.05;  // s of motion
  Status Validate() const;
};

class ConvergenceMonitor {
 public:
  static Result<ConvergenceMonitor> Create(const ConvergenceOptions& options = {});

  // Per sample (after alignment): accumulates E and motion time; `nis` < 0 when the engine
  // has none. Returns true when the innovation test fires (the caller re-opens the engine).
  bool PushSample(const EngineSample& s, double dt_s, double nis);
  // The same with the innovation's projection on the distance states (EkfStepInfo, the jump
  // test); null score/information: the NIS test alone.
  bool PushSample(const EngineSample& s, double dt_s, double nis, const Vec2* score_l,
                  const Mat2* information_l);
  // Marks the phases before the engine runs.
  void SetPhase(ConvergenceState s) { state_ = s; }
  // The filter was restarted in part (a long gap's re-anchoring): forget the innovation
  // windows and hold the tests off, as after a detected slip, so the restart's transient is
  // not read as one.
  void RestartInnovations();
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
  // The jump test's threshold and its latest statistic T (0 before a full window).
  double jump_threshold() const { return jump_threshold_; }
  double last_jump_statistic() const { return last_jump_statistic_; }
  // The latest window's jump estimate |F⁻¹ b| (m): how far the window's data would move l.
  double last_jump_m() const { return last_jump_m_; }
  void Save(ArchiveWriter* w) const;
  Status Load(ArchiveReader* r);

 private:
  ConvergenceMonitor() = default;
  struct HistoryEntry {
    double motion_time_s = 0.0;  // of the bucket's first estimate
    double lo[3] = {0, 0, 0};    // per distance, over the bucket's estimates
    double hi[3] = {0, 0, 0};
  };
  ConvergenceOptions options_;
  ConvergenceState state_ = ConvergenceState::kWaitingForStatic;
  double excitation_ = 0.0;
  double motion_time_s_ = 0.0;
  FixedRing<HistoryEntry> history_;
  FixedRing<double> nis_;
  double nis_sum_ = 0.0;
  double nis_threshold_ = 0.0;
  double last_nis_mean_ = 0.0;
  // Jump test: the running block's sums, then a ring of finished blocks.
  struct JumpBlock {
    Vec2 score = Vec2::Zero();
    Mat2 information = Mat2::Zero();
  };
  JumpBlock block_;
  int block_n_ = 0;
  FixedRing<JumpBlock> blocks_;
  double jump_threshold_ = 0.0;
  double last_jump_statistic_ = 0.0;
  double last_jump_m_ = 0.0;
  int jump_run_ = 0;  // consecutive block tests above the threshold
  void ClearInnovationWindows();
  bool Fire();
  int holdoff_ = 0;
  int nis_over_ = 0;  // consecutive tested samples with the NIS mean above its threshold
  int slips_ = 0;
  bool diverged_pending_ = false;
  double converged_since_s_ = -1.0;
  // The latest estimate's sds were all within §12's bound (Update): the jump test's gate.
  bool sigmas_within_bound_ = false;
  // The jump test's scale (ConvergenceOptions::jump_scale_tests): the running mean of T/2 over
  // the windows that ended a window ago, fed through a delay line of one window of tests.
  double jump_scale_ = 0.0;
  int jump_scale_count_ = 0;
  FixedRing<double> jump_delay_;
};

// The χ²(k) value exceeded with probability p (any 0 < p < 1; core/noise/chi2.h's exact
// quantile: the Wilson–Hilferty form used before clamped its normal quantile at 0 and so
// was wrong for p > 1/2, e.g. 3.99 instead of 3.25 for χ²(200)/200's 95 % lower bound).
double ChiSquareUpperQuantile(double k, double p);

}  // namespace accelpos::positioning
