#pragma once
// Joint refinement of the calibration AND the geometry (positioning-math.md §11, residual 3).
//
// Why: the holds alone determine the gyro scale only through the angle steps between them
// (±0.3 % on the simulator's sessions, §10: a 1 % scale error costs ≈ 1.5 % on every
// distance), and the accelerometers' differential gain and delta only through gravity at a
// few angles. The dynamic phase constrains them much better: omega² scales with 1/s² and
// alpha with 1/s, so no geometry absorbs a scale error; a differential gain or delta error
// leaves gravity in the difference signal, correlated with psi. Refining the calibration from
// the holds and then solving the geometry (refined_solve.h) leaves those errors in; this solves
// both at once, with the stored calibration as the weak prior, so the posterior covariance
// covers calibration and geometry together (honest distance sigmas).
//
// Unknowns: RefineSession's (calibration.h units; per hold psi_j), plus per accelerometer a1,
// a2 its position p_k from the joint in a1's axes (m). Residuals, each divided by its sigma:
//   holds, gyro steps and priors exactly as RefineSession (session_refinement.h);
//   dynamic samples (every `stride`-th sample with sqrt(omega⁴ + alpha²) ≥ the threshold on a
//   twice-smoothed alpha, as batch-ls selects), per accelerometer k (2 rows, raw units):
//     SG(V_k) − O_k − S_k M^m R(−delta_k) (K p_k / g + SG(sin psi, cos psi)),
//     K = alpha J − omega² I,  omega² = (SG(w²) − 2 o_t SG(w) + o_t² − var_w) / s²,
//     alpha = D(SG(w)) / s,  o_t = o + o' (t − t_ref),  w the raw gyro, SG the smoother,
//     D the central difference (the same linear filter on every term, batch_ls.h);
//     psi(t) = psi_j + (∫ w dt − o T − o' ∫ (t − t_ref) dt) / s from the end of the hold j
//     before t (before the first hold: back from its start), so every dynamic stretch is
//     anchored to the accelerometers' own angle of the hold next to it, not to an integral
//     over the whole session;
//     sigma per accelerometer and axis: the robust rms of these residuals times
//     sqrt(tau_int / stride) (tau_int the integrated autocorrelation time of the full-rate
//     residual series: the smoother makes neighbours dependent), re-estimated once;
//     each row further weighted by Huber's w = min(1, k / u), u its residual in robust sigmas
//     (IRLS: the weights fixed within a pass, re-estimated with the sigmas).
// Errors in variables (§10): alpha's noise (variance var_a, raw, pooled over the holds)
// enters the residual as eps·v(θ), v = −S A J p / (s g sigma). The corrected cost
//   Σ |r|² − var_a Σ |v(θ)|²
// has the unbiased score (the linear EIV correction of batch_ls.h, generalised to every
// parameter alpha multiplies: S, delta, p and s); GN uses J'J − var_a Σ v_θ' v_θ.
//
// Memory (batch engine), per sample of the recording: 11 doubles kept (t, the smoothed gyro,
// its square and derivative, the four smoothed accelerometer axes, and the gyro integral, time
// and time moment from the psi anchor) plus the anchor, and 5 per evaluation (psi, its sine and
// cosine, and their smoothed values); a few per hold.

#include <memory>
#include <optional>
#include <string>

#include <Eigen/Core>

#include "core/calibration/session_refinement.h"
#include "core/common/calibration.h"
#include "core/common/positioning_result.h"
#include "core/common/recording.h"
#include "core/common/status.h"

namespace accelpos::positioning {

struct JointRefinementOptions {
  double sg_window_s = 0.301;            // as batch-ls
  int sg_order = 4;                      // as batch-ls
  double min_excitation_rad2_s2 = 0.05;  // as batch-ls
  // Every stride-th selected sample becomes a row. The smoothed channels are correlated over
  // ≈ a tenth of the 301-sample window, so 10 loses little; the weights account for it.
  int stride = 10;
  bool errors_in_variables_correction = true;
  int weight_passes = 2;  // residual sigmas and Huber weights re-estimated before each pass
  // Huber threshold on a dynamic row's residual in robust sigmas; infinity turns the
  // down-weighting off. 3, not batch-ls's 1.345: it is meant for gross errors (knocks, spikes:
  // tens of sigmas) only. Under Gaussian residuals u > 3 has probability e^-9 ≈ 1e-4, so the
  // fit keeps its efficiency; 1.345 (16 % of the rows down-weighted on clean data) moved the
  // worst of 5 seeds by 0.1–0.2 points on `noisy` and `long_arm` (measured: 0.90 → 1.01 %,
  // 0.70 → 0.91 %), 3 by nothing.
  double huber_k = 3.0;
  int max_iterations = 50;
  double tolerance = 1e-10;  // on the scaled step norm
  Status Validate() const;
};

struct JointRefinementSummary {
  bool converged = false;
  int iterations = 0;
  int dynamic_rows = 0;                   // per accelerometer
  int downweighted_rows = 0;              // Huber weight < 1, both accelerometers (last pass)
  double tau_int_samples = 0.0;           // of the dynamic residuals (last pass)
  double alpha_noise_variance_raw = 0.0;  // (raw/s)², pooled over the holds
  // Range of psi over the holds and the dynamic rows: with at least the refinement's
  // good_spread_rad (90°) the result is accepted even when the holds alone are weak.
  double angle_spread_rad = 0.0;
  Vec2 dynamic_sigma_raw[2] = {Vec2::Zero(), Vec2::Zero()};  // per row, before the tau factor
  std::string message;
};

struct JointRefinementResult {
  // The calibration and its per-parameter report (posterior sigma from the joint problem).
  calibration::SessionRefinementResult refinement;
  PositioningResult result;  // method "batch-ls"; sigma from the joint posterior
  JointRefinementSummary summary;
};

// `holds` is what RefineCalibrationFromRecording found (holds, steps, the options it used and
// its solution, the starting point when accepted; otherwise the start is the stored
// calibration); `start` a geometry to start from (batch-ls with that calibration). The stored
// calibration is the prior. Needs a1, a2 and the gyro, one gap-free stretch, ≥ 2 holds.
Result<JointRefinementResult> RefineCalibrationAndGeometry(
    const Recording& recording, const Calibration& stored,
    const calibration::RecordingRefinementResult& holds, const PositioningResult& start,
    const JointRefinementOptions& options = {});

// The joint problem's cost as RefineCalibrationAndGeometry minimises it, opened for the test
// of its derivatives against central differences (joint_refinement_test.cc). Unit weights on
// the dynamic rows (the solver's first pass); parameters in the solver's order (RefineSession's
// layout, then p_1, p_2).
class JointRefinementCost {
 public:
  static Result<JointRefinementCost> Create(const Recording& recording, const Calibration& stored,
                                            const calibration::RecordingRefinementResult& holds,
                                            const PositioningResult& start,
                                            const JointRefinementOptions& options = {});
  JointRefinementCost(JointRefinementCost&&) noexcept;
  JointRefinementCost& operator=(JointRefinementCost&&) noexcept;
  ~JointRefinementCost();

  const Eigen::VectorXd& start() const;  // the solver's starting point
  const Eigen::VectorXd& scale() const;  // its per-parameter scales (prior sigmas, 1 mm)
  // The EIV-corrected cost at `x`; `half_gradient` (optional) gets what the Gauss–Newton step
  // uses, J'r − var_a Σ v_θ' v, which is ½ ∇cost when the Jacobian is exact.
  Result<double> Evaluate(const Eigen::VectorXd& x, Eigen::VectorXd* half_gradient = nullptr);

 private:
  struct Impl;
  explicit JointRefinementCost(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace accelpos::positioning
