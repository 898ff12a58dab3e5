#pragma once
// Norm-constraint positioning (after Seel, Raisch, Schauer 2014, "IMU-based joint angle
// measurement for gait analysis", planar form; positioning-math.md §1, §3, §10, §12).
//
// Each accelerometer k alone satisfies, in its OWN axes,
//     | f_k − K_k r_k | = g,     K_k = −omega² I + s_k alpha J,
// with r_k the vector from the joint to sensor k in sensor k's axes (r_k = T_k⁻¹ (A_k − O),
// T_k = R(delta_k) M^mirrored_k the map into a1's axes) and s_k = −1 for a mirrored sensor
// (M J M = −J: a face-down sensor sees the rotation the other way), else +1. Only the norm of
// the gravity term enters, so neither the integrated gravity angle psi (gyro drift, offset)
// nor delta is needed to find r_k. |O A_k| = |r_k| needs no alignment at all; |A1A2| does:
// l = T_2 r_2 − r_1, r = (T_2 r_2 + r_1)/2 in a1 axes use the CALIBRATION's delta/mirrored of
// a2 (or, with use_estimated_delta, the delta the data give; see NormConstraintSummary).
//
// Geometry of the solution set (why a start matters). Per sample, |f − K r| = g is a circle
// in the r-plane: centre c = K⁻¹ f = r_true + K⁻¹ g_k, radius g / q with q = sqrt(omega⁴ +
// alpha²). Every circle passes through r_true. Two circles meet twice: the second point is
// r_true reflected across the line joining their centres. The problem is therefore exactly
// ambiguous only when all centres lie on one line L — then the reflection of r_true across L
// fits every sample equally (the "mirror solution"); there is no sign ambiguity r → −r
// (|2 K r + g| ≠ g). The centres' offsets K⁻¹ g_k = −R(θ) g_k / q, θ = atan2(s alpha,
// omega²), have direction angle(g_k) + π + θ: they spread as long as the ratio alpha/omega² and the
// gravity direction in the sensor frame vary, which every swing does (alpha dominates at the
// turning points, omega² at the bottom). Two starts are used: the algebraic (Kåsa) circle fit,
// linear in (r, |r|²):  −2 (Kᵀ f)·r + q² |r|² = g² − |f|²,  and its reflection across the weighted
// principal line of the centres. The lower robust cost wins; when both minima are distinct
// and nearly equally good, the summary says "ambiguous".
//
// Robust fit. Huber loss with the MAD scale, minimised by Levenberg–Marquardt whose
// Gauss–Newton matrix counts only the inliers (the Hessian of the Huber loss; the IRLS matrix
// Σ w JᵀJ converged only linearly).
//
// Biases (estimate_accel_bias, on by default). The norm depends on the accelerometer's bias
// directly: 3 mV (≈ 0.2 m/s²) cost 0.6–3.8 % on thesis and ~17 % on slow (measured). With x = (r,
// b) and the residual |f − b − K r| − g over the dynamic samples plus the static ones (|f − b| = g:
// holds at different angles fix b, §7's multi-position idea) and a weak prior b ~ N(0, σ_b²)
// around the calibration, the geometry no longer depends on the stored bias.
//
// Errors in variables (§10). The derived alpha carries noise e_a (variance v measured in the
// initial static hold). At the truth, E[Jᵀ e] = v P⊥ r with P⊥ = I − ûûᵀ (û the unit gravity
// residual direction) and the residual itself has mean v |P⊥ J r|²/(2g): least squares
// shrinks r (by 0.1–0.25 % on thesis, 10–17 % on slow, measured). The final Gauss–Newton
// iterations solve the corrected estimating equation Σ [s ψ(e'/s) Jᵀ − w v P⊥ r] = 0 with
// e' = e − v |P⊥ J r|²/(2g) and matrix Σ (ψ' JᵀJ − w v P⊥) (batch_ls removes v from its
// normal matrix the same way). omega² is de-biased before smoothing as batch_ls does:
// SG(omega_raw² − var(omega_raw)) (batch_channels.h); its remaining noise, (2 omega σ_w)²·Σc²
// ≈ 1e-6 (rad/s)⁴ against omega⁴ ~ 1, is ignored.
//
// Covariance: Huber's sandwich A⁻¹ (Σ (s ψ)² JᵀJ) A⁻¹ (A the corrected matrix above) inflated
// by the residuals' integrated autocorrelation time (the smoother correlates neighbours), as
// batch_ls. It covers noise only: the gyro-scale and accelerometer-sensitivity errors of a
// stored calibration (≈ 0.8 % and 0.2–0.5 % with scenarios.md's perturbations) are not in it.
// The sensors' fits share the gyro's alpha noise; their cross-covariance is ignored, and
// delta_sigma_rad of the calibration, when given, is added to |A1A2|'s sigma.
//
// Not handled: the gyro scale (it scales omega² and alpha differently, so the norm sees it
// only weakly, and it is shared by all sensors: a joint fit; §10 gets it from the angle steps
// between holds, i.e. the session refinement), accelerometer sensitivities, a moving joint.

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/common/calibration.h"
#include "core/common/eigen_types.h"
#include "core/common/positioning_result.h"
#include "core/common/recording.h"
#include "core/common/status.h"

namespace accelpos::positioning {

struct NormConstraintOptions {
  double sg_window_s = 0.301;         // smoother span, as batch_ls (seed: 301 samples at 1 kHz)
  int sg_order = 4;                   // seed
  bool smooth_accelerometers = true;  // the same SG on f (keeps the dynamic terms matched)
  // A sample is used when q = sqrt(omega⁴ + alpha²) >= this (rad/s², as batch_ls).
  double min_sample_excitation_rad2_s2 = 0.05;
  // E = Σ q² dt over the used samples (§12) below this is "insufficient excitation". With
  // E = 1 at 1 kHz and 2.2 mg noise, σ(r) ≈ 0.02 m/s² / sqrt(E / dt) ≈ 0.7 mm before the
  // autocorrelation inflation: a usable lower limit.
  double min_excitation_rad2_s3 = 1.0;
  double initial_static_s = 1.0;  // span for the gyro-noise variances
  double huber_k = 1.345;         // Huber threshold in robust sigmas (95 % efficiency)
  int max_iterations = 50;        // Levenberg–Marquardt iterations per start
  int max_eiv_iterations = 30;    // corrected Gauss–Newton iterations afterwards
  double step_tolerance = 1e-10;  // stop when |step| <= this · max(1 m, |r|)
  bool errors_in_variables_correction = true;
  bool try_reflected_start = true;
  // Estimate each accelerometer's bias (sensor axes, m/s²) with its lever arm: x = (r, b),
  // residual |f − b − K r| − g over the dynamic rows and every static_row_stride-th static
  // one (a static reading is |f − b| = g: holds at different angles fix b, the seed's
  // multi-position idea, §7), with a Gaussian prior b ~ N(0, σ²) around the calibration.
  // On by default: with the perturbed calibrations of scenarios.md it cut the worst error
  // on thesis seeds 1-5 from 1.5-2.7 % to 1.0-1.3 % (the rest is mostly the gyro scale,
  // ≈ 0.6-1.0 % alone, which the norm cannot separate from r); with the true calibration it
  // changes nothing measurable.
  bool estimate_accel_bias = true;
  double accel_bias_prior_sigma_mps2 = 0.5;  // ≈ 7 mV at 145 mV/g, > the ±3 mV drawn in sims
  int static_row_stride = 10;                // static neighbours are ~identical after the smoother
  // l and r with a2's delta estimated from the data instead of the calibration's.
  bool use_estimated_delta = false;
  // Only samples with window_begin_s <= t < window_end_s are fitted (the smoother still sees
  // the whole recording).
  std::optional<double> window_begin_s;
  std::optional<double> window_end_s;
  Status Validate() const;
};

// One accelerometer's fit.
struct NormSensorFit {
  std::string name;                   // "a1", "a2", ...
  Vec2 r_in_sensor = Vec2::Zero();    // joint → sensor, the sensor's own axes, m
  Mat2 covariance = Mat2::Zero();     // of r_in_sensor, m²
  Vec2 initial_guess = Vec2::Zero();  // the algebraic circle fit
  std::optional<Vec2> bias_mps2;      // with estimate_accel_bias: the bias correction found
  std::optional<Mat2> bias_covariance;
  int lm_iterations = 0;   // Levenberg–Marquardt, the chosen start
  int eiv_iterations = 0;  // corrected Gauss–Newton afterwards
  bool converged = false;
  double residual_rms_mps2 = 0.0;     // robust (Huber-weighted) rms of |f − K r| − g
  double autocorrelation_time = 1.0;  // covariance inflation factor
  bool reflected_start_won = false;
  bool ambiguous = false;              // a distinct second minimum fits almost as well
  std::optional<Vec2> second_minimum;  // where the other start ended, when distinct
};

struct NormConstraintSummary {
  int samples_used = 0;      // dynamic samples (q above the per-sample threshold)
  int static_rows_used = 0;  // with estimate_accel_bias
  double excitation = 0.0;   // E (§12), rad²/s³
  bool converged = false;    // every sensor's fit converged
  bool noise_measured = false;
  double omega_noise_variance = 0.0;   // (rad/s)²
  double alpha_noise_variance = 0.0;   // (rad/s²)²
  int stretches = 0;                   // gap-free stretches used
  std::vector<NormSensorFit> sensors;  // a1 first
  // a2's delta from the data: the rotation that best maps a2's gravity residuals f − K r
  // onto a1's over the used samples (2-D Procrustes, mirrored per the calibration).
  std::optional<double> delta_from_data_rad;
  std::string message;
  std::string BriefReport() const;
};

struct NormConstraintResult {
  PositioningResult result;  // method "norm"
  NormConstraintSummary summary;
};

// Needs gyro and a1; uses every accelerometer present. With a1 alone the result has
// joint_in_a1 and distance_joint_a1_m only (has_a2 false, formats.md); with three or more the
// others are listed in result.accelerometers. `calibration` converts raw values
// (Calibration::IdentitySi for an SI recording without one).
Result<NormConstraintResult> SolveNormConstraint(const Recording& recording,
                                                 const Calibration& calibration,
                                                 const NormConstraintOptions& options = {});

// With a bias correction b (sensor axes): |f − b − K r| − g and its derivative with respect
// to (rx, ry, bx, by): (−ûᵀ K, −ûᵀ), û = (f − b − K r)/|f − b − K r|.
double NormConstraintResidual(const Vec2& f_in_sensor_mps2, double omega_sq_rad2_s2,
                              double alpha_rad_s2, const Vec2& r_in_sensor_m, const Vec2& bias_mps2,
                              double gravity_mps2,
                              Eigen::Matrix<double, 1, 4>* d_residual_d_r_bias);

// The residual of one sample, |f − K r| − g with K = −omega² I + alpha J (pass −alpha for a
// mirrored sensor), and its derivative d_residual_d_r = −ûᵀ K, û = (f − K r)/|f − K r|.
double NormConstraintResidual(const Vec2& f_in_sensor_mps2, double omega_sq_rad2_s2,
                              double alpha_rad_s2, const Vec2& r_in_sensor_m, double gravity_mps2,
                              Eigen::RowVector2d* d_residual_d_r);

}  // namespace accelpos::positioning
