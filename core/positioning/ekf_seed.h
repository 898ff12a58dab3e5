#pragma once
// The seed's EKF (positioning-math.md §5). State X = [omega, alpha, rx, ry, lx, ly], constant
// alpha between samples; measurements Y = [dx, dy, sx − gx, sy − gy, omega_gyro] with h(X)
// from §3 (gx = g sin psi, gy = g cos psi, psi from the driver's integrated filtered gyro) and
// h5 = omega.
//
// Q (per step dt): the [omega, alpha] block is the continuous white-jerk model
//   q_jerk · [[dt³/3, dt²/2], [dt²/2, dt]]  ((rad/s³)²/Hz),
// q_jerk from the options until the warm start, then adapted to the motion (JerkTracker),
// and each distance gets a random walk q_distance · dt (m²/s): tiny, so that a slipped
// sensor can still be tracked once the innovation test (convergence.h) re-opens P.
// R: the covariance of the five measurement channels over a static period with the means
// removed (EkfSeed::StaticMeasurementCovariance), floored at r_floor on the diagonal.
// Static samples (EngineSample::is_static) update every state but the distances
// (SequentialJosephUpdate's hold_distances).
// Update: Joseph form, one whitened measurement at a time (sequential_update.h).
// Fixed-size Eigen only, no allocation in Push().

#include <algorithm>
#include <cmath>

#include "core/common/archive.h"
#include "core/common/eigen_types.h"
#include "core/common/status.h"
#include "core/positioning/engine_sample.h"
#include "core/positioning/sequential_update.h"

namespace accelpos::positioning {

// Warm start of the distance states (both EKFs). Started at zero distances, the EKF
// linearises d = (alpha J − omega² I) l at l = 0, where the accelerometers carry no
// information on alpha, so alpha comes from the gyro alone (sd ≈ 2.6 rad/s² with the default
// Q on the thesis gyro) and the distances shrink by the errors-in-variables ratio
// var(alpha error) / mean(omega⁴ + alpha²); the shrunken l in turn leaves alpha gyro-only:
// measured on the thesis, both EKFs settled 7–74 % short and stayed there. Initialised near
// the truth (sd 1 cm) the same filters stay within 1.2 %. So the distances are first
// solved by the linear least squares of §3 over the first dynamic samples, with the
// driver's smoothed omega and alpha (EngineSample, alpha noise sd ≈ 0.03 rad/s², corrected
// for errors in variables by alpha_noise_variance from the static period): K = alpha J −
// omega² I is a scaled rotation, so the normal matrix is Σ (omega⁴ + alpha²) I and the
// sums are O(1). When their excitation Σ (omega⁴ + alpha²)·dt reaches `excitation`, or when
// `min_motion_s` of motion have gone by with at least `min_motion_excitation` (slow or
// crane-like swings: long_arm and slow gather ≈ 0.2 (rad/s²)²·s per second, so `excitation`
// alone came after 100+ s or never, and the filters ran from zero distances and settled
// 20–85 % short), the filter's distances are set to that solution with sd `sigma_m` (at least
// `sigma_fraction` of its length: a slow swing's LS carries the e·g/q errors of §10) and no
// correlations, and the filter runs on alone (its final estimate is its own: 60+ s of data
// move it).
struct EkfWarmStartOptions {
  bool enabled = true;
  double excitation = 20.0;    // (rad/s²)²·s: ≈ 2 s of thesis motion; LS noise sd then < 1 mm
  double min_motion_s = 10.0;  // s of dynamic samples: about a swing of the slowest scenarios
  double min_motion_excitation = 1.0;  // (rad/s²)²·s, convergence.h's "insufficient" bound
  double sigma_m = 0.01;               // sd given to the warm-started distances (LS bias ≲ 1 %)
  double sigma_fraction = 0.02;        // ... or this fraction of each distance state, if larger
  double alpha_noise_variance = 0.0;   // (rad/s²)², set by the driver from the static period
  // Until the warm start is applied the distance states are held (SequentialJosephUpdate's
  // hold_distances) and the filter reports no estimate: linearised at the prior's l = 0 they
  // shrank by the errors-in-variables ratio above with a sd that fell to ~0.1 % within a
  // second, and a link that moved only in short bursts kept that. Measured on static_heavy
  // seed 9 (a 2 s burst, the warm start in the next one at 16.7 s): the seed EKF −27 % and
  // ekf-aug −96 % on |A1A2| (ekf-aug +50 % on |O A1| with the perturbed calibration: its psi,
  // free once the collapsed sd passed its warm-up bound, absorbed the mismatch and kept it past
  // the warm start) with sds of 0.03–0.2 %, until 40 s. A re-opened filter (ReopenDistances)
  // linearises at its old distances and is not held. rts sets it false: its later passes
  // relinearise at the smoothed trajectory, and the forward pass only seeds them.
  bool hold_distances_until_ready = true;
  Status Validate() const;
};

class EkfWarmStart {
 public:
  explicit EkfWarmStart(const EkfWarmStartOptions& o = {}) : options_(o) {}
  // Accumulates a dynamic sample (gravity removed with sample.psi_rad); false while not ready.
  void Push(const EngineSample& s, double dt_s, double gravity_mps2);
  bool ready() const {
    return options_.enabled &&
           (excitation_ >= options_.excitation ||
            (motion_s_ >= options_.min_motion_s && excitation_ >= options_.min_motion_excitation));
  }
  // [rx, ry, lx, ly] of the least squares (valid when ready()).
  Vec4 Solution() const;
  double excitation() const { return excitation_; }
  double motion_s() const { return motion_s_; }
  const EkfWarmStartOptions& options() const { return options_; }
  void Save(ArchiveWriter* w) const;
  Status Load(ArchiveReader* r);

 private:
  EkfWarmStartOptions options_;
  double normal_ = 0.0;  // Σ (omega⁴ + alpha² − var_alpha)
  Vec2 ktd_ = Vec2::Zero(), kts_ = Vec2::Zero();
  double excitation_ = 0.0;
  double motion_s_ = 0.0;  // s of dynamic samples pushed
};

// The white-jerk process noise, adapted to the motion (both EKFs). A fixed q_jerk fits one kind
// of motion: 2000 (rad/s³)²/Hz suits 1 Hz swings at 70 °/s (jerk ≈ 50 rad/s³) but leaves alpha
// free on a 0.2 Hz swing (jerk ≈ 1 rad/s³), where the accelerometers then carry alpha and the
// bilinear d = (alpha J − omega² I) l lets l shrink (slow: 8–57 % short with the true
// calibration); 20 suits the slow swing and lags the thesis's alpha (5–8 % short). In the
// white-jerk model alpha is a random walk whose increments over the motion's time scale
// T = A / J (A, J the rms of alpha and of the jerk; 1/ω for a sinusoid) should be the ≈ J·T
// alpha really changes by: q·T ≈ (J·T)², so
//   q_jerk = max(min, scale · J · A),
// J² and A² envelopes of the jerk² and alpha² of the motion: the change of the smoothed alpha
// over lag_s, and alpha itself, squared, less their noise, followed with time constant rise_s
// when they grow (a harder swing must not find alpha held back) and decay_s when they fall
// (motion s; static samples do not count). Until the filter's warm start it runs with its
// configured q_jerk. Accuracy bench (5 seeds × 8 scenarios, true calibration, worst of the
// three distances) with q = c·J² instead: c = 2 gave ekf-aug 0.2–2.9 %, c = 0.5 0.2–2.8 %,
// c = 0.15 (≈ 1/ω of the thesis's swings) 0.2–1.7 %, which is what scale = 1 reproduces there.
struct QJerkAdaptationOptions {
  bool enabled = true;
  double scale = 1.0;     // of the q·T ≈ (J·T)² argument above
  double min = 1.0;       // (rad/s³)²/Hz
  double lag_s = 0.1;     // s: a difference over it keeps ≥ 0.86 of a 3 Hz jerk
  double rise_s = 1.0;    // s of motion
  double decay_s = 10.0;  // s of motion
  Status Validate() const;
};

class JerkTracker {
 public:
  JerkTracker() = default;
  // alpha_noise_variance: the smoothed alpha's, (rad/s²)², from the initial static period.
  JerkTracker(const QJerkAdaptationOptions& o, double alpha_noise_variance)
      : options_(o), alpha_noise_variance_(alpha_noise_variance) {}
  void Push(const EngineSample& s);
  bool has_value() const { return jerk_sq_ >= 0.0; }
  double jerk_sq() const { return jerk_sq_; }    // (rad/s³)², −1 before the first difference
  double alpha_sq() const { return alpha_sq_; }  // (rad/s²)², idem
  // The q_jerk to run with: `configured` when disabled or before the first difference.
  double QJerk(double configured) const;
  void Save(ArchiveWriter* w) const;
  Status Load(ArchiveReader* r);

 private:
  QJerkAdaptationOptions options_;
  double alpha_noise_variance_ = 0.0;
  bool have_lag_ = false;  // the current run of dynamic samples has a lag sample
  double lag_alpha_rad_s2_ = 0.0, lag_t_s_ = 0.0;
  double jerk_sq_ = -1.0;
  double alpha_sq_ = -1.0;
};

struct EkfSeedOptions {
  double q_jerk = 2000.0;        // (rad/s³)²/Hz: 1 Hz swings at 70 °/s have jerk ≈ 50 rad/s³
  double q_distance = 1e-9;      // m²/s per distance state
  double initial_sigma_m = 1.0;  // prior sd of rx, ry, lx, ly around initial_rl_m
  Vec4 initial_rl_m = Vec4::Zero();   // prior mean of [rx, ry, lx, ly] (zero: no knowledge)
  double initial_sigma_alpha = 10.0;  // rad/s²
  double gravity_mps2 = 9.80665;
  double r_floor = 1e-10;            // added to R's diagonal (ideal data have zero static noise)
  Mat5 r = Mat5::Identity() * 1e-4;  // measurement covariance; set from a static period
  // When false, the accelerometer rows of H get zero omega/alpha columns: the kinematics come
  // from the gyro alone and the filter is linear in r, l given them (see the report: with a
  // noisy gyro the full EKF locked onto ≈ −0.5× the geometry on the thesis).
  bool accel_updates_kinematics = true;
  // Fill EkfStepInfo::score_l / information_l, which only the jump test reads; the engine
  // runner turns it off without the test (their P H_dᵀ and S_dd products every sample: the seed
  // configuration ran at 0.82–0.84 M samples/s with them, 0.88–0.90 M without, 25 Dec 2026).
  bool jump_score = true;
  EkfWarmStartOptions warm_start;
  // Adapted as the augmented EKF's (the seed's fixed Q: enabled = false). The seed's q_jerk =
  // 2000 leaves alpha too free for most motions, so it absorbs the open-loop angle's and the
  // calibration's errors: thesis seed 24, true calibration, +4.1 % with it, 0.2 % adapted.
  // Adapted, it first diverged on 4 of 160 bench cases (short_arm, long_arm, slow: 70–980 %);
  // those were faults around it, not of the adaptation: the hold's innovations fed the
  // divergence test (a false alarm re-opened the distances in a recording's last hold,
  // convergence.cc), R lacked the ADC step (engine_runner.cc QuantisationVariance) and a
  // hold's update moved the distances through their correlation with alpha
  // (SequentialJosephUpdate's hold_distances). With the three fixed, seeds 6–15 of the bench
  // (worst over the three distances, true / perturbed calibration): thesis 1.17 / 2.22 →
  // 0.52 / 1.03 %, random 22 / 38 → 2.7 / 2.0 %, long_arm 97 / 11 → 1.4 / 3.7 %, slow 71 / 120
  // → 12 / 9.9 % (docs/accuracy.md).
  QJerkAdaptationOptions q_adaptation;
  Status Validate() const;
};

class EkfSeed {
 public:
  static Result<EkfSeed> Create(const EkfSeedOptions& options);

  // One predict (by t_s − previous t_s) + update. The first call initialises omega from the
  // gyro. Returns the innovation statistics of this step.
  EkfStepInfo Push(const EngineSample& sample);
  EngineEstimate Estimate() const;
  double q_jerk() const { return q_jerk_; }  // (rad/s³)²/Hz in force
  const Vec6& state() const { return x_; }
  const Mat6& covariance() const { return p_; }
  // Re-opens the distance states' covariance (a slipped sensor): P's distance block is set to
  // initial_sigma_m² and the cross terms cleared; the mean is kept, and the warm start runs
  // again (its least squares over the next samples then sets the distances).
  void ReopenDistances();
  // The same with a given sd (m) instead of initial_sigma_m.
  void ReopenDistances(double sigma_m);
  // The calibration in force changed (InflateDistanceCovariance); no effect before the warm start.
  void InflateDistances(double fraction);
  // After a gap that lost the gravity angle (EngineRunOptions::reanchor_gap_s): the kinematic
  // states restart at this sample (omega from its gyro, alpha 0 with the initial sd), uncorrelated,
  // and time goes on from it (no prediction across the gap). The distances and their covariance
  // stay.
  void Reanchor(const EngineSample& sample);
  void Reset();
  void Save(ArchiveWriter* w) const;
  Status Load(ArchiveReader* r);

  // True once the warm start has set the distances (or when it is disabled).
  bool warm_started() const { return warm_done_; }

  // h(X) and its Jacobian (§3), exposed for the finite-difference test.
  static Vec5 Measurement(const Vec6& x);
  static Mat56 MeasurementJacobian(const Vec6& x);
  // The measurement vector of a sample (gravity removed from the mean, §3).
  static Vec5 Observe(const EngineSample& s, double gravity_mps2);
  // Covariance of Observe() over samples (means removed): §5's R.
  static Mat5 StaticMeasurementCovariance(const EngineSample* samples, int n, double gravity_mps2);

 private:
  EkfSeed() = default;
  EkfSeedOptions options_;
  Vec6 x_ = Vec6::Zero();
  Mat6 p_ = Mat6::Zero();
  Mat5 r_ = Mat5::Identity();
  Mat5 whitening_ = Mat5::Identity();  // WhiteningOf(r_): not saved, derived from r_
  // EngineSample::calibration_variance in use (refreshed every kCalibrationNoiseEvery samples),
  // and R with it and its whitening (derived, not saved).
  static constexpr long long kCalibrationNoiseEvery = 20;
  Vec4 calibration_variance_ = Vec4::Zero();
  Mat5 r_sample_ = Mat5::Identity();
  Mat5 whitening_sample_ = Mat5::Identity();
  void UpdateSampleNoise();
  double last_t_s_ = 0.0;
  long long samples_ = 0;
  EkfWarmStart warm_;
  bool warm_done_ = false;
  bool distances_started_ = false;
  JerkTracker jerk_;
  double q_jerk_ = 0.0;  // options_.q_jerk until the warm start, then jerk_'s
};

// Makes state i of a filter independent of the others, with this variance: its row and column
// of P zeroed, the diagonal set (warm starts, re-opened distances, re-anchoring after a gap).
template <int N>
void ResetStateCovariance(int i, double variance, Eigen::Matrix<double, N, N>* p) {
  p->row(i).setZero();
  p->col(i).setZero();
  (*p)(i, i) = variance;
}

// A calibration that changed under a running filter (in-session refinement, engine_runner.h):
// the distance states' variances grow by (fraction · |r|)² and (fraction · |l|)², the mean and
// the correlations kept, so the filter can follow a change of that relative size.
template <int N>
void InflateDistanceCovariance(double fraction, const Eigen::Matrix<double, N, 1>& x,
                               Eigen::Matrix<double, N, N>* p) {
  const double var_r = std::pow(fraction * x.template segment<2>(2).norm(), 2);
  const double var_l = std::pow(fraction * x.template segment<2>(4).norm(), 2);
  for (int i = 2; i < 6; ++i) (*p)(i, i) += i < 4 ? var_r : var_l;
}

// Applies a ready warm start to a filter's distance states (indices 2..5 of x and P).
template <int N>
void ApplyWarmStart(const EkfWarmStart& w, Eigen::Matrix<double, N, 1>* x,
                    Eigen::Matrix<double, N, N>* p) {
  const Vec4 rl = w.Solution();
  x->template segment<4>(2) = rl;
  // The sd is per vector (r, then l): its error is an error of that distance.
  const double fraction = w.options().sigma_fraction;
  const double sd_r = std::max(w.options().sigma_m, fraction * rl.head<2>().norm());
  const double sd_l = std::max(w.options().sigma_m, fraction * rl.tail<2>().norm());
  for (int i = 2; i < 6; ++i) {
    const double sd = i < 4 ? sd_r : sd_l;
    ResetStateCovariance<N>(i, sd * sd, p);
  }
}

}  // namespace accelpos::positioning
