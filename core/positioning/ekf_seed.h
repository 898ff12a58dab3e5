#pragma once
// The seed's EKF (positioning-math.md §5). State X = [omega, alpha, rx, ry, lx, ly], constant
// alpha between samples; measurements Y = [dx, dy, sx − gx, sy − gy, omega_gyro] with h(X)
// from §3 (gx = g sin psi, gy = g cos psi, psi from the driver's integrated filtered gyro) and
// h5 = omega.
//
// Q (per step dt): the [omega, alpha] block is the continuous white-jerk model
//   q_jerk · [[dt³/3, dt²/2], [dt²/2, dt]]  ((rad/s³)²/Hz),
// and each distance gets a random walk q_distance · dt (m²/s): tiny, so that a slipped
// sensor can still be tracked once the innovation test (convergence.h) re-opens P.
// R: the covariance of the five measurement channels over a static period with the means
// removed (EkfSeed::StaticMeasurementCovariance), floored at r_floor on the diagonal.
// Update: Joseph form, covariance symmetrised after every step. Fixed-size Eigen only, no
// allocation in Push().

#include "core/common/archive.h"
#include "core/common/eigen_types.h"
#include "core/common/status.h"
#include "core/positioning/engine_sample.h"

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
// sums are O(1). When their excitation Σ (omega⁴ + alpha²)·dt reaches `excitation`, the
// filter's distances are set to that solution with sd `sigma_m` and no correlations, and
// the filter runs on alone (its final estimate is its own: 60+ s of data move it).
struct EkfWarmStartOptions {
  bool enabled = true;
  double excitation = 20.0;  // (rad/s²)²·s: ≈ 2 s of thesis motion; LS noise sd then < 1 mm
  double sigma_m = 0.01;     // sd given to the warm-started distances (LS bias ≲ 1 %)
  double alpha_noise_variance = 0.0;  // (rad/s²)², set by the driver from the static period
  Status Validate() const;
};

class EkfWarmStart {
 public:
  explicit EkfWarmStart(const EkfWarmStartOptions& o = {}) : options_(o) {}
  // Accumulates a dynamic sample (gravity removed with sample.psi_rad); false while not ready.
  void Push(const EngineSample& s, double dt_s, double gravity_mps2);
  bool ready() const { return options_.enabled && excitation_ >= options_.excitation; }
  // [rx, ry, lx, ly] of the least squares (valid when ready()).
  Vec4 Solution() const;
  double excitation() const { return excitation_; }
  void Save(ArchiveWriter* w) const;
  Status Load(ArchiveReader* r);

 private:
  EkfWarmStartOptions options_;
  double normal_ = 0.0;  // Σ (omega⁴ + alpha² − var_alpha)
  Vec2 ktd_ = Vec2::Zero(), kts_ = Vec2::Zero();
  double excitation_ = 0.0;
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
  EkfWarmStartOptions warm_start;
  Status Validate() const;
};

struct EkfStepInfo {
  Vec5 innovation = Vec5::Zero();
  double nis = 0.0;  // innovationᵀ S⁻¹ innovation, χ²(5) when the filter is consistent
  // The difference channels' innovation ν_d = ν[0:2] projected on l: score_l = H_dlᵀ S_dd⁻¹ ν_d
  // and information_l = H_dlᵀ S_dd⁻¹ H_dl, with H_dl = ∂d/∂l = alpha J − omega² I and S_dd
  // the d block of S. Summed over a window they give the generalised likelihood ratio test
  // of a jump of l (any one sensor that slips moves l = A2 − A1; convergence.h): a jump Δ adds
  // H_dl Δ to every ν_d, coherently over the window. Only d: it holds no gravity, so the
  // gravity angle's errors (the seed EKF's integrated psi between holds) do not enter.
  Vec2 score_l = Vec2::Zero();
  Mat2 information_l = Mat2::Zero();
};

class EkfSeed {
 public:
  static Result<EkfSeed> Create(const EkfSeedOptions& options);

  // One predict (by t_s − previous t_s) + update. The first call initialises omega from the
  // gyro. Returns the innovation statistics of this step.
  EkfStepInfo Push(const EngineSample& sample);
  EngineEstimate Estimate() const;
  const Vec6& state() const { return x_; }
  const Mat6& covariance() const { return p_; }
  // Re-opens the distance states' covariance (a slipped sensor): P's distance block is set to
  // initial_sigma_m² and the cross terms cleared; the mean is kept, and the warm start runs
  // again (its least squares over the next samples then sets the distances).
  void ReopenDistances();
  // The same with a given sd (m) instead of initial_sigma_m.
  void ReopenDistances(double sigma_m);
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
  double last_t_s_ = 0.0;
  long long samples_ = 0;
  EkfWarmStart warm_;
  bool warm_done_ = false;
};

// Applies a ready warm start to a filter's distance states (indices 2..5 of x and P).
template <int N>
void ApplyWarmStart(const EkfWarmStart& w, double sigma_m, Eigen::Matrix<double, N, 1>* x,
                    Eigen::Matrix<double, N, N>* p) {
  x->template segment<4>(2) = w.Solution();
  for (int i = 2; i < 6; ++i) {
    p->row(i).setZero();
    p->col(i).setZero();
    (*p)(i, i) = sigma_m * sigma_m;
  }
}

}  // namespace accelpos::positioning
