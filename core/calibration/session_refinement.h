#pragma once
// In-session calibration refinement (positioning-math.md §11, motivated by §10): the stored
// calibration is never good enough, so the session's own static holds refine it.
//
// Input: per-hold summaries (Hold: mean raw reading per accelerometer, per-axis variance,
// effective samples, time span, the gyro's mean and variance) and, between consecutive holds,
// the gyro's raw integral (GyroStep: ∫ raw w dt from the mean angle of one hold to that of the
// next, built from per-stretch moments). Both are O(1) per hold, so a streaming session can
// accumulate them as holds end (GyroMomentAccumulator, MakeGyroStep) and re-solve; memory grows
// with the number of holds only.
//
// Unknowns (raw units of the calibration):
//   per accelerometer k: bias O_k (2), symmetric S_k (Sxx, Sxy, Syy), and delta_k for k ≥ 2
//     (mirrored_k is taken from the prior, never estimated);
//   gyro: offset o at the reference time t_ref (the mean hold time), optional drift o', scale s;
//   per hold j: the gravity angle psi_j (nuisance): gravity in a1's axes is g (sin psi, cos psi).
// Residuals (each divided by its standard deviation):
//   1. hold j, accelerometer k (2 rows):  V_kj − O_k − S_k M^m R(−delta_k) (sin psi_j, cos psi_j),
//      sigma² = var / N_eff + LSB²/12 per axis (§10: the ADC step does not average out);
//   2. step j (1 row):  psi_{j+1} − psi_j − (I_j − o T_j − o' D_j) / s,
//      I_j = ∫ raw w dt, T_j = ∫ w dt, D_j = ∫ (t − t_ref) w dt with GyroStep's weights w;
//      sigma² = q_arw ∫ w² dt + step_sigma_floor², q_arw (rad²/s) the gyro's angle random walk
//      measured in the holds themselves (var_gyro / N_eff,gyro × hold length / s²);
//   3. hold j, gyro (1 row, optional, OFF by default):  mean_gyro_j − o − o' (t_j − t_ref):
//      the link is still, so the gyro reads its offset (§6, "a fresh offset"). Off because a
//      hold's gyro mean is biased by any motion left in it (the end of a slow minimum-jerk
//      move, rate ∝ t², passes every stillness test and still moves the mean by mV), while
//      the steps, weighted over the holds (GyroStep), account for such motion; the steps
//      alone pin o to ≈ 0.1 mV on the simulator's sessions;
//   4. priors: (p − p_stored) / sigma_prior for every calibration parameter.
// Gauge: a1's axes define the link frame, so a1 has no delta (fixed at 0); without that, a1's
// delta and every psi_j would trade exactly. With a symmetric S_1 a common rotation of all
// psi_j is not a gauge (S_1 R(φ) is not symmetric), so the absolute gravity angles are
// observable; the sign ambiguity (psi + π with S → −S) is removed by starting at the stored
// calibration. Observability (§11): O_k and S_k need ≥ 5 holds spread over > 90°; s needs
// angle steps > ~30°; with less the prior dominates, which the report flags per parameter.
// Solved by Levenberg–Marquardt on parameters scaled by their prior widths (z = (x − x0) / σ).
//
// Policy for weak data (documented decision): fewer than 2 holds → FailedPrecondition. With
// fewer than min_holds (3) holds or a spread of hold angles below min_spread_rad (30°), the
// problem is solved and reported, but the returned calibration is the prior, unchanged, with
// a warning (accepted == false), unless Options::accept_weak is set: there bias and
// sensitivity cannot be told apart and the gyro scale has no step of §11's ~30°, so the
// estimate would move along directions that only model errors determine. Between that and
// §11's "≥ 5 holds over > 90°" the posterior is used (the prior keeps it stable, §10) and
// every parameter whose posterior σ stays close to its prior σ is flagged "prior dominates".

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/calibration/holds.h"
#include "core/common/calibration.h"
#include "core/common/recording.h"
#include "core/common/status.h"

namespace accelpos::calibration {

// Gyro moments over one stretch of samples (a hold, or the motion between two holds), by the
// trapezoid rule on the actual time steps: m0 = ∫ raw dt, m1 = ∫ raw (t − t_begin) dt.
struct GyroMoments {
  double t_begin_s = 0.0, t_end_s = 0.0;
  double m0 = 0.0, m1 = 0.0;
  bool usable = true;  // false across a gap in the time base (formats.md)
  double duration_s() const { return t_end_s - t_begin_s; }
};

// Streaming form: Add() every sample of the stretch (first to last), Take() at its end.
// O(1) memory, no allocation. Consecutive stretches share their boundary sample.
class GyroMomentAccumulator {
 public:
  // max_dt_s: a larger time step is a gap; the stretch becomes unusable.
  void Add(double t_s, double raw, double max_dt_s = 1e300);
  GyroMoments Take() const { return moments_; }
  bool started() const { return started_; }

 private:
  GyroMoments moments_;
  double last_t_s_ = 0.0, last_raw_ = 0.0;
  bool started_ = false;
};

// The gyro's angle step between the *mean* angles of two consecutive holds, which is what
// their mean readings see: ∫ raw w(t) dt with w ramping 0 → 1 over hold a, 1 between, 1 → 0
// over hold b (so any residual motion inside a hold is accounted for). The angle step is
// (raw_integral − o·weight_integral_s − o'·(time_moment_s2 − t_ref·weight_integral_s)) / s.
struct GyroStep {
  double t_begin_s = 0.0, t_end_s = 0.0;  // start of hold a, end of hold b
  double raw_integral = 0.0;              // ∫ raw w dt (raw units · s)
  double weight_integral_s = 0.0;         // ∫ w dt
  double time_moment_s2 = 0.0;            // ∫ t w dt
  double weight_sq_integral_s = 0.0;      // ∫ w² dt (angle random walk variance ∝ this)
  bool usable = true;
};
GyroStep MakeGyroStep(const GyroMoments& hold_a, const GyroMoments& between,
                      const GyroMoments& hold_b);

struct SessionRefinementInput {
  std::vector<Hold> holds;      // time order
  std::vector<GyroStep> steps;  // steps[j] between holds[j] and holds[j+1]; empty: no gyro steps
};

// The seed's nominal sensitivities, the unit of SessionRefinementOptions' prior widths in volts.
inline constexpr double kNominalAccelVPerG = 0.145;
inline constexpr double kNominalGyroVPerRadS = 1.4324;

struct SessionRefinementOptions {
  // Prior widths (§11). Bias and gyro offset are stated in volts at the seed's nominal
  // sensitivities (0.145 V/g, 1.4324 V/(rad/s)) and converted through the stored ones, so the
  // same options work for volts, counts and SI calibrations. Defaults: bias 3 mV (a 2–3 mV
  // bias error is what the seed's 8-orientation calibration leaves, and the simulator's
  // perturbation is ±3 mV), sensitivity 0.5 % (seed's dual-position spread ±0.11…0.47 %),
  // gyro offset 5 mV (the seed's integral correction moved it by 3.95 mV), gyro scale 1.5 %
  // (seed's sensitivity spread ±2.12 % over 34 tests, averaged), delta 1° (an alignment
  // measured with a calibration whose biases are off by 3 mV ≈ 21 mg is off by up to ≈ 1.2°;
  // a remounted sensor may move by about as much), drift 2e-5 V/s (the temperature-driven
  // offset wave of a few mV over 20–50 min has slopes up to ≈ 1.6e-5 V/s).
  double bias_prior_sigma_v = 3e-3;
  double sensitivity_prior_relative = 5e-3;  // of the mean |diagonal| (also for Sxy)
  double gyro_offset_prior_sigma_v = 5e-3;
  double gyro_drift_prior_sigma_v_per_s = 2e-5;
  double gyro_scale_prior_relative = 1.5e-2;
  double delta_prior_sigma_rad = 1.0 * 3.141592653589793 / 180.0;

  // ADC step in raw units (accelerometers and gyro); 0: no quantisation term (SI data).
  double adc_lsb = 0.0;
  // false: the ADC step adds LSB²/12 per axis to every hold's mean (§11's rule, safe when the
  // noise is far below the step). true: the residual error of a mean under Gaussian noise,
  // (LSB/π)·exp(−2π²σ²/LSB²)/√2, with σ from the hold (at most LSB/√12): with the
  // simulator's 0.32 mV noise and 1.22 mV step it is 0.07 mV instead of 0.35 mV.
  bool dithered_quantisation = false;
  bool estimate_gyro_drift = true;
  bool use_gyro_hold_means = false;  // residual 3 (see the header comment)
  // Floor of the step sigma: hold edges that are not quite still, the gyro's periodic error.
  double step_sigma_floor_rad = 5e-4;
  // Floor of the gyro hold-mean sigma: the offset's slow wave is not linear over long sessions.
  double gyro_mean_sigma_floor_v = 5e-5;

  int min_holds = 3;
  double min_spread_rad = 30.0 * 3.141592653589793 / 180.0;
  // §11's conditions for a data-dominated accelerometer fit; below them only a warning.
  int good_holds = 5;
  double good_spread_rad = 90.0 * 3.141592653589793 / 180.0;
  bool accept_weak = false;
  // A parameter is "prior-dominated" when its posterior σ exceeds this fraction of its prior σ.
  double prior_dominated_ratio = 0.7;

  int max_iterations = 100;
  double tolerance = 1e-10;  // on the scaled step norm
  Status Validate() const;
};

struct RefinedParameter {
  std::string name;  // "a1.bias_x", "a2.sensitivity_xy", "a2.delta_rad", "gyro.offset", ...
  std::string unit;  // the calibration's raw unit, "raw/g", "rad", "raw/(rad/s)", "raw/s"
  double prior = 0.0, refined = 0.0, prior_sigma = 0.0, posterior_sigma = 0.0;
  double change() const { return refined - prior; }
  bool prior_dominated = false;
};

struct SessionRefinementSummary {
  bool converged = false;
  bool accepted = false;  // false: the returned calibration is the prior (see warnings)
  int iterations = 0;
  int holds = 0, steps_used = 0;
  double hold_angle_spread_rad = 0.0;  // max − min of the refined psi_j
  double max_step_rad = 0.0;           // largest |psi_{j+1} − psi_j|
  double chi2 = 0.0;
  int dof = 0;
  double residual_rms = 0.0;  // of the normalised data residuals (priors excluded)
  // The same per kind (1 when the noise model fits): holds' readings, steps, gyro hold means.
  double residual_rms_accel = 0.0, residual_rms_steps = 0.0, residual_rms_gyro_means = 0.0;
  std::string message;
  std::vector<std::string> warnings;
};

struct SessionRefinementResult {
  Calibration calibration;  // refined (or the prior when !summary.accepted)
  std::vector<RefinedParameter> parameters;
  std::vector<double> psi_rad;  // per hold, refined gravity angles
  double t_ref_s = 0.0;         // the drift's reference time (the calibration stores o at t = 0)
  SessionRefinementSummary summary;
  nlohmann::json ReportJson() const;
  std::string ReportText() const;  // one line per parameter
};

// Refines `prior` from the holds. Every accelerometer with finite hold means and a
// calibration entry takes part (a1 required); the gyro when prior.gyro is set and `steps`
// match the holds.
Result<SessionRefinementResult> RefineSession(const SessionRefinementInput& input,
                                              const Calibration& prior,
                                              const SessionRefinementOptions& options);

// Residual vector and Jacobian in raw (unscaled) parameters, for the central-difference test.
// x is laid out as RefinementLayout describes; priors are not included.
struct RefinementLayout {
  std::vector<int> accels;  // accelerometer indices taking part, a1 first
  bool gyro = false, drift = false;
  int holds = 0;
  int AccelBlock(int i) const { return accels_offset[static_cast<std::size_t>(i)]; }
  int gyro_offset = -1, gyro_drift = -1, gyro_scale = -1, psi0 = 0, size = 0;
  std::vector<int> accels_offset;  // [Ox, Oy, Sxx, Sxy, Syy, (delta)] per accelerometer
};
void RefinementResiduals(const SessionRefinementInput& input, const Calibration& prior,
                         const SessionRefinementOptions& options, const RefinementLayout& layout,
                         double t_ref_s, const Eigen::VectorXd& x, Eigen::VectorXd* r,
                         Eigen::MatrixXd* j);

// The problem RefineSession solves, for solvers that extend it with more residuals
// (core/positioning/joint_refinement.h): the layout, the drift's reference time, the prior
// (the stored calibration; for the psi_j, which carry no prior row, the starting angles from
// a1 with the prior) and the parameter scales (the prior widths; ≈ 0.01 rad for the psi_j).
struct RefinementProblem {
  RefinementLayout layout;
  double t_ref_s = 0.0;
  Eigen::VectorXd x_prior;  // layout order
  Eigen::VectorXd scale;    // layout order
  int prior_rows = 0;       // parameters [0, prior_rows) have the prior row (x − x_prior) / scale
};
Result<RefinementProblem> MakeRefinementProblem(const SessionRefinementInput& input,
                                                const Calibration& prior,
                                                const SessionRefinementOptions& options);

// From a solution x (layout order) and its covariance (raw units): the refined angles, the
// per-parameter report and warnings, the acceptance decision (needs result->summary.converged
// and the residual statistics set) and the calibration. Appends to summary.warnings.
void FillRefinementResult(const SessionRefinementInput& input, const Calibration& prior,
                          const SessionRefinementOptions& options, const RefinementProblem& problem,
                          const Eigen::VectorXd& x, const Eigen::MatrixXd& covariance,
                          SessionRefinementResult* result);

// Drops detected "holds" in which the link was not still: the static detector also fires at
// the turning points of slow swings, where the gyro sweeps through zero. In a true hold the
// gyro shows only its noise, the same in every hold, so a hold whose gyro variance exceeds
// max_gyro_variance_ratio times the smallest one is rejected (the variance of a ≥ 1 s hold is
// known to ≈ 5 %, so 2× leaves no true hold out). Returns the indices kept; `reasons` gets
// one line per rejected hold. Without a gyro every hold is kept.
std::vector<int> ScreenHolds(const std::vector<Hold>& holds, double max_gyro_variance_ratio,
                             std::vector<std::string>* reasons);

// With the samples at hand, contaminated holds are trimmed instead of dropped: 10 % of the
// hold is cut from whichever end lowers its gyro variance more, until the variance is within
// max_gyro_variance_ratio of the quietest hold's and a1's reading shows no trend (the means of
// its first and last thirds agree within 5 σ of the quietest hold's noise, floored at the
// ADC's step²/4: a slow move at a nearly constant rate has a quiet gyro but a turning
// reading); a hold that shrinks below min_duration_s is dropped. (The detector's edges run into the
// slow start and end of smooth moves, where the tangential acceleration α·r of a few mg would bias
// the hold's mean reading.)
Result<std::vector<Hold>> TrimHolds(const std::vector<Sample>& samples, const ChannelSet& channels,
                                    const std::vector<Hold>& holds, double max_gyro_variance_ratio,
                                    double min_duration_s, double adc_lsb,
                                    std::vector<std::string>* reasons);

// The ADC step assumed when none is given: 14 bits over ±10 V for volts (the seed's NI
// USB-6009 and the simulator), 1 count for counts, 0 for SI.
double DefaultAdcLsb(RawUnits units);

struct RecordingRefinementOptions {
  HoldOptions holds;
  double max_gyro_variance_ratio = 1.5;  // TrimHolds (≈ 5 σ of a 1 s hold's variance)
  SessionRefinementOptions refinement;
  // ADC step; unset: 14-bit over ±10 V for volts (the seed's NI USB-6009 and the simulator),
  // 1 count for counts, 0 for SI.
  std::optional<double> adc_lsb;
  Status Validate() const;
};

struct RecordingRefinementResult {
  SessionRefinementResult refinement;
  std::vector<Hold> holds;  // the holds used (after TrimHolds)
  std::vector<std::string> rejected_holds;
  std::vector<GyroStep> steps;
  SessionRefinementOptions options_used;  // with the ADC step filled in
};

// FindHolds on the recording, the gyro integrated between consecutive holds, RefineSession.
Result<RecordingRefinementResult> RefineCalibrationFromRecording(
    const Recording& recording, const Calibration& calibration,
    const RecordingRefinementOptions& options = {});

}  // namespace accelpos::calibration
