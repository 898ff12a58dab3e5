#pragma once
// rts: a Rauch–Tung–Striebel smoother over the augmented EKF (ekf_augmented.h; issue 5).
//
// Pass 1 is the augmented EKF exactly as the streaming engine runs it (EkfAugmented::
// PushWithPrior on the EngineSamples the EngineRunner front end produces: SI conversion,
// Savitzky–Golay, initial static period → R, psi integration, hold re-anchoring, warm start),
// storing per sample the prior and posterior state and covariance; then the backward pass
//   C_k = G_k P⁻_{k+1}⁻¹,  x^s_k = x_k + C_k (x^s_{k+1} − x⁻_{k+1}),
//   P^s_k = P_k + C_k (P^s_{k+1} − P⁻_{k+1}) C_kᵀ,
// with G_k = cov(x_k, x⁻_{k+1}) = P_k Fᵀ, whose columns are zero for the components the
// filter re-set instead of predicting (the warm start's r, l; the warm-up's psi input), since
// those priors are independent of x_k.
//
// What the smoother improves and what it cannot. For the constant states (r, l) of a
// linear-Gaussian model the smoothed value at every sample equals the final filtered one
// (with the tiny q_distance random walk: the final one up to the walk), so the backward pass
// alone gives r, l nothing new. Its gain is on the time-varying states (omega, alpha, psi, b),
// each estimated from the whole recording instead of the past alone. That gain reaches r, l
// through gauss_newton_iterations further passes (an iterated extended smoother, a fixed
// number of Gauss–Newton steps): the forward filter is run again from the original prior, but
// with the measurement model linearised about the previous pass's smoothed trajectory instead
// of the filter's own prediction (y ≈ h(x̄) + H(x̄)(x − x̄)); the dynamics are linear, so nothing
// else changes. With a good linearisation point the warm-up's psi-as-input and the warm start
// (both guards against linearising sin psi about a wrong psi with |r| ≈ 0, ekf_augmented.h) are
// not needed: psi is a state from the first sample and the warm-up transient is gone.
// The result is the last pass's final state (= its smoothed state at the last sample) and the
// 4×4 block of its covariance: with q_distance > 0 the smoothed covariance at the first sample
// is the final one plus the random walk's q·T, a model artefact for fixed sensors, so the
// final one is the estimate's covariance. Not handled: sensor slips (the streaming engines
// re-open the distances on an innovation test; the batch smoother assumes fixed sensors).
//
// Measured (rts_smoother_test.cc; thesis, 40 s, white noise, seed 7): RMS errors of omega,
// alpha, psi 0.032 rad/s, 3.1 rad/s², 8.5 mrad for the forward EKF; 0.011, 2.1, 7.0 mrad
// smoothed; 0.0007, 0.02, 0.13 mrad after one Gauss–Newton pass (NIS mean 71 → 3.9); r, l
// change within their noise. On the full sensor model (thesis seed 1) the pass converges in
// 2–3 iterations (r, l change 4e-4 m, then 1.5e-5 m) and the distances carry the forward
// model's ≈ +0.7 % scale bias (true calibration), which the smoother does not remove.
//
// Covariance: the final P is the EKF's, which assumes every sample's measurement error
// independent with covariance R; model errors (a calibration residue, the bilinear model's
// linearisation) break that, and P was 5–30 times too small in sd on the accuracy bench. With
// residual_max_lag the r, l block is scaled by what the last forward pass's innovations say
// (white with unit variance, normalised, when the model holds: RtsSmootherSummary::
// inflation_r); docs/accuracy.md has the measured effect.
//
// Memory: per engine sample one RtsStep (prior and posterior state, both covariances as
// their 36-double upper triangles, dt and flags: 720 bytes), the EngineSample (80 bytes) and
// the four normalised innovations of the covariance correction (16 bytes), i.e. 816 bytes per
// sample (RtsSmootherSummary::bytes_per_sample; ≈ 69 MB for an 85 s thesis recording at
// 1 kHz). Runtime: one EKF pass plus one backward pass (an 8×8 LDLT per sample) per
// iteration.

#include <cstdint>
#include <string>
#include <vector>

#include "core/common/calibration.h"
#include "core/common/positioning_result.h"
#include "core/common/recording.h"
#include "core/common/status.h"
#include "core/positioning/ekf_augmented.h"
#include "core/positioning/engine_runner.h"
#include "core/positioning/engine_sample.h"

namespace accelpos::positioning {

struct RtsSmootherOptions {
  // Relinearised passes after the plain EKF + RTS pass (see the header comment); 0 = plain.
  int gauss_newton_iterations = 1;
  // Fewer engine samples than this is an error (the filter cannot converge on less).
  long long min_samples = 1000;
  bool keep_trajectory = false;  // fill RtsSmootherResult::trajectory (tests, diagnostics)
  // > 0: the reported covariance of r, l is corrected for what the filter's white-noise model
  // misses (see RtsSmootherSummary::inflation_r), with autocorrelations summed up to this lag
  // (samples; SolveRts: two smoother windows, as batch-ls and norm do). 0: P as the filter
  // has it.
  int residual_max_lag = 0;
  Status Validate() const;
};

// One stored step (compact: symmetric matrices as upper triangles, row-major).
struct RtsStep {
  double dt_s = 0.0;
  std::uint32_t flags = 0;  // kRtsWarmStart, kRtsPsiInput
  float q_jerk = 0.0F;      // (rad/s³)²/Hz of the filter's prediction (in flags' padding)
  double x_prior[8];
  double x_post[8];  // the filtered state; the smoothed one after the backward pass
  double p_prior[36];
  double p_post[36];  // idem
};
inline constexpr std::uint32_t kRtsWarmStart = 1;  // r, l re-set at this step's prior
inline constexpr std::uint32_t kRtsPsiInput = 2;   // psi re-set at this step's prior

struct RtsSmootherSummary {
  long long samples = 0;
  int passes = 0;                    // forward + backward passes made (1 + iterations)
  std::size_t bytes_per_sample = 0;  // RtsStep + EngineSample
  double nis_mean_first = 0.0;       // mean NIS of the plain EKF pass (χ²(5): 5 when consistent)
  double nis_mean_last = 0.0;        // of the last pass
  // Largest change of r, l (m) between the last two passes' final states (Gauss–Newton
  // convergence; 0 with no iteration).
  double last_rl_change_m = 0.0;
  // The covariance correction (RtsSmootherOptions::residual_max_lag): the filter treats every
  // sample's measurement error as independent with covariance R, so its P shrinks like 1/n.
  // Its innovations say how far that holds: when the model is right they are white, and each
  // component over its predicted sd has unit variance (Mehra's test of a Kalman filter). Per
  // accelerometer component c of the last forward pass, with e_c that normalised innovation,
  // the factor max(1, mean e_c²) · tau_c (tau_c the integrated autocorrelation time of e_c,
  // batch_channels.h) is what the variance of an estimate fed by e_c is off by (more scatter
  // than predicted, and fewer independent samples: a calibration residue or a model error
  // leaves slowly varying innovations). r is fed by the sum channels (c = 2, 3), l by the
  // differences (0, 1): each block of P(r, l) is scaled by its larger factor, the cross block
  // by the geometric mean (still positive semi-definite). 1 without the correction, or with no
  // Gauss–Newton pass (the plain pass's innovations are the streaming filter's, not kept).
  // Not the smoothed residuals: the states absorb part of the noise (psi follows the sum
  // channels), which leaves those correlated even when the model is exact (a factor of 7 on
  // white noise, where the innovations give 1.00).
  double inflation_r = 1.0;
  double inflation_l = 1.0;
  std::string message;
};

// Per sample, only with keep_trajectory.
struct RtsTrajectory {
  std::vector<double> t_s;
  std::vector<Vec8> ekf_filtered;  // pass 1: the augmented EKF's filtered states
  std::vector<Vec8> filtered;      // the last pass's filtered states
  std::vector<Vec8> smoothed;      // the last pass's smoothed states
};

struct RtsSmootherResult {
  Vec8 x_final = Vec8::Zero();  // the last pass's final state (= smoothed at the last sample)
  Mat8 p_final = Mat8::Zero();
  Vec8 x_first_smoothed = Vec8::Zero();  // smoothed at the first sample
  Mat8 p_first_smoothed = Mat8::Zero();
  EngineEstimate estimate;  // r, l and cov_rl from x_final, p_final
  RtsTrajectory trajectory;
  RtsSmootherSummary summary;
};

// The smoother on an EngineSample stream. ekf: the forward filter's model (its r the
// measurement noise, as the runner fills it from the initial static period).
Result<RtsSmootherResult> SmoothEngineSamples(const std::vector<EngineSample>& samples,
                                              const EkfAugmentedOptions& ekf,
                                              const RtsSmootherOptions& options = {});

// The backward pass alone over steps whose x_post/p_post hold the filtered values: replaces
// them by the smoothed ones (exposed for tests of the recursion).
Status RtsBackwardPass(std::vector<RtsStep>* steps);

struct RtsSolveOptions {
  EngineRunOptions engine;  // the front end; its ekf_aug is the forward model
  RtsSmootherOptions smoother;
  // The residuals' covariance correction with smoother.residual_max_lag two smoother windows
  // when that is 0 (RtsSmootherSummary::inflation_r).
  bool correct_covariance = true;
  Status Validate() const;
};

struct RtsSolveResult {
  PositioningResult result;      // method "rts"
  RtsSmootherSummary summary;    // the smoother's
  EngineRunSummary front_end;    // the runner's (R, holds, excitation; its ekf-aug run)
  PositioningResult ekf_result;  // the streaming ekf-aug's result on the same stream
  std::string message;           // one line
};

// The whole recording: the EngineRunner front end (kind ekf-aug) collects the sample stream
// and fills the filter's R, then SmoothEngineSamples. The calibration is used as given (the
// session dispatch passes the in-session refined one, solve_methods.h).
Result<RtsSolveResult> SolveRts(const Recording& recording, const Calibration& calibration,
                                const RtsSolveOptions& options = {});

}  // namespace accelpos::positioning
