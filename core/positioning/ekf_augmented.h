#pragma once
// Augmented EKF (positioning-math.md §5, "natural extensions"): the seed EKF's state plus the
// gravity angle psi and the gyro bias b, X = [omega, alpha, rx, ry, lx, ly, psi, b]:
//   omega' = alpha, psi' = omega (so psi is no longer the open-loop integral of the gyro),
//   b a random walk, and the gyro measures omega + b.
// Measurements Y = [dx, dy, sx, sy, omega_gyro] with
//   d = (alpha J − omega² I) l,  s = (alpha J − omega² I) r + g (sin psi, cos psi),
//   omega_gyro = omega + b.
// In a static period s reads gravity alone, which corrects psi, and the gyro reads b, which
// corrects the bias: static holds re-anchor the integral instead of being discarded.
// Q: the [psi, omega, alpha] block is the white-jerk model q_jerk·[[dt⁵/20, dt⁴/8, dt³/6],
// [dt⁴/8, dt³/3, dt²/2], [dt³/6, dt²/2, dt]], q_jerk adapted to the motion after the warm
// start (ekf_seed.h JerkTracker); distances q_distance·dt; bias q_bias·dt. Joseph-form update one
// whitened measurement at a time (ekf_seed.h SequentialJosephUpdate), fixed-size 8×8 matrices, no
// allocation.
//
// Warm-up: while any distance state's sd exceeds warmup_sigma_m, psi is an input as in the
// seed EKF: the driver's integrated gyro angle (EngineSample::psi_rad), uncorrelated, with sd
// warmup_psi_sigma_rad (which it keeps when the warm-up ends), its column of H zeroed. Without it
// the filter starts with |r| = 0 and explains the mean signal's r-term (≈ |r|·q ≈ 3 m/s² on the
// thesis) by a psi change of ≈ 0.3 rad, far outside the linearisation of sin psi: measured on exact
// inputs, it never recovered (96 % error). After the warm-up psi is free and static holds correct
// it (and the bias).
//
// Consistency (§12 NEES; tests/core/positioning/ekf_augmented_nees_test.cc, disabled because
// it fails): the covariance of the distance states is far too small. Over 50 thesis runs of
// 30 s with the true calibration the average NEES of [rx, ry, lx, ly] was ≈ 6.6e3 at 29 s with
// white sensor noise only and ≈ 1.2e6 with the full sensor model (95 % interval [3.25, 4.82];
// 1.8e3 and 1.3e6 with the fixed q_jerk of 2000, whose freer alpha also inflated P).
// The errors are biases of 1–4 cm (geometry too short) with a reported sd < 1 mm, decaying
// slowly over the recording: the errors-in-variables / linearisation bias of the bilinear
// d = (alpha J − omega² I) l, not coloured noise. So the sd this filter reports is a lower
// bound, and the §12 sigma test alone does not mean the estimate is within 1 %.

#include "core/common/eigen_types.h"
#include "core/common/status.h"
#include "core/positioning/ekf_seed.h"
#include "core/positioning/engine_sample.h"

namespace accelpos::positioning {

struct EkfAugmentedOptions {
  double q_jerk = 2000.0;    // (rad/s³)²/Hz, as the seed EKF, until the warm start adapts it
  double q_distance = 1e-9;  // m²/s
  double q_bias = 1e-10;     // (rad/s)²/s: drift of a few mV/h is ≈ 1e-6 rad/s per s
  double initial_sigma_m = 1.0;
  Vec4 initial_rl_m = Vec4::Zero();  // prior mean of [rx, ry, lx, ly], as EkfSeedOptions
  double initial_sigma_alpha = 10.0;
  double initial_sigma_psi_rad = 0.02;
  double initial_sigma_bias_rad_s = 0.01;  // a few mV of gyro offset ≈ 0.003 rad/s
  double warmup_sigma_m = 0.02;            // see the header comment
  double warmup_psi_sigma_rad = 1e-3;      // the integrated gyro's angle error over a minute
  double gravity_mps2 = 9.80665;
  double r_floor = 1e-10;
  Mat5 r = Mat5::Identity() * 1e-4;     // as EkfSeedOptions::r (channels dx, dy, sx, sy, gyro)
  bool jump_score = true;               // as EkfSeedOptions::jump_score
  EkfWarmStartOptions warm_start;       // ekf_seed.h
  QJerkAdaptationOptions q_adaptation;  // ekf_seed.h
  Status Validate() const;
};

// What one update started from (for smoothers, rts_smoother.h): the prior after the prediction,
// the warm start and the warm-up's psi input, i.e. exactly the (x, P) the update corrected.
struct EkfAugmentedPrior {
  Vec8 x = Vec8::Zero();
  Mat8 p = Mat8::Zero();
  double dt_s = 0.0;                // 0 on the first sample (no prediction)
  double q_jerk = 0.0;              // (rad/s³)²/Hz of this step's prediction (0 on the first)
  bool first = false;               // the first sample: x, P are the initial prior
  bool warm_start_applied = false;  // ApplyWarmStart replaced r, l and their rows/columns of P
  bool psi_input = false;           // warm-up: psi set from the input, uncorrelated (header)
};

class EkfAugmented {
 public:
  static Result<EkfAugmented> Create(const EkfAugmentedOptions& options);

  // The first call takes psi from sample.psi_rad (the driver's initial-static value) and
  // omega from the gyro; later psi_rad inputs are ignored (psi is a state).
  EkfStepInfo Push(const EngineSample& sample);
  // Push() that also returns the prior its update used (identical arithmetic and results).
  EkfStepInfo PushWithPrior(const EngineSample& sample, EkfAugmentedPrior* prior);
  const EkfAugmentedOptions& options() const { return options_; }
  // The prediction's transition Jacobian over dt (the model is linear in the prediction:
  // psi += omega dt + alpha dt²/2, omega += alpha dt) and its process noise Q(dt), as Push uses.
  static Mat8 Transition(double dt_s);
  // q_jerk: the white-jerk density in force (q_jerk(), EkfAugmentedPrior::q_jerk).
  static Mat8 ProcessNoise(double dt_s, double q_jerk, const EkfAugmentedOptions& options);
  EngineEstimate Estimate() const;
  double q_jerk() const { return q_jerk_; }  // (rad/s³)²/Hz in force
  const Vec8& state() const { return x_; }
  const Mat8& covariance() const { return p_; }
  void ReopenDistances();
  void ReopenDistances(double sigma_m);  // with this sd (m) instead of initial_sigma_m
  // The calibration in force changed (InflateDistanceCovariance); no effect before the warm start.
  void InflateDistances(double fraction) {
    if (warm_done_) InflateDistanceCovariance<8>(fraction, x_, &p_);
  }
  // The same calibration change turned the accelerometers' angle of gravity by dpsi (rad): the
  // gravity angle state follows, so the change is not read as an innovation.
  void ShiftGravityAngle(double dpsi_rad) { x_[6] += dpsi_rad; }
  // After a gap that lost the gravity angle (EngineRunOptions::reanchor_gap_s): the kinematic
  // states restart at this sample (omega from its gyro, alpha 0 with the initial sd, psi from
  // the re-anchored sample.psi_rad with the warm-up's sd), uncorrelated, and time
  // goes on from it (no prediction across the gap). The distances and their covariance stay.
  void Reanchor(const EngineSample& sample);
  void Save(ArchiveWriter* w) const;
  Status Load(ArchiveReader* r);
  void Reset();

  // The prior covariance Reset() starts from: omega's from the gyro channel's variance
  // gyro_variance (R's last diagonal entry), the others from the options' initial sds.
  static Mat8 InitialCovariance(const EkfAugmentedOptions& options, double gyro_variance);
  static Vec5 Measurement(const Vec8& x, double gravity_mps2);
  static Mat58 MeasurementJacobian(const Vec8& x, double gravity_mps2);
  // The same two with psi's sine and cosine given (Push: one sincos for both).
  static Vec5 Measurement(const Vec8& x, double gravity_mps2, double sin_psi, double cos_psi);
  static Mat58 MeasurementJacobian(const Vec8& x, double gravity_mps2, double sin_psi,
                                   double cos_psi);
  static Vec5 Observe(const EngineSample& s);
  bool warming_up() const;

 private:
  EkfAugmented() = default;
  EkfStepInfo PushImpl(const EngineSample& sample, EkfAugmentedPrior* prior);
  EkfAugmentedOptions options_;
  Vec8 x_ = Vec8::Zero();
  Mat8 p_ = Mat8::Zero();
  Mat5 r_ = Mat5::Identity();
  Mat5 whitening_ = Mat5::Identity();  // WhiteningOf(r_): not saved, derived from r_
  double last_t_s_ = 0.0;
  long long samples_ = 0;
  EkfWarmStart warm_;
  bool warm_done_ = false;
  bool distances_started_ = false;
  JerkTracker jerk_;
  double q_jerk_ = 0.0;  // options_.q_jerk until the warm start, then jerk_'s (ekf_seed.h)
};

}  // namespace accelpos::positioning
