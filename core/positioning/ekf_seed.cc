#include "core/positioning/ekf_seed.h"

#include <algorithm>
#include <cmath>

#include "core/positioning/measurement_noise.h"

namespace accelpos::positioning {

Status EkfWarmStartOptions::Validate() const {
  if (!(excitation > 0.0)) return InvalidArgument("ekf warm start: excitation must be > 0");
  if (!(sigma_m > 0.0)) return InvalidArgument("ekf warm start: sigma_m must be > 0");
  if (!(min_motion_s > 0.0)) return InvalidArgument("ekf warm start: min_motion_s must be > 0");
  if (!(min_motion_excitation > 0.0)) {
    return InvalidArgument("ekf warm start: min_motion_excitation must be > 0");
  }
  if (!(sigma_fraction >= 0.0)) {
    return InvalidArgument("ekf warm start: sigma_fraction must be >= 0");
  }
  if (!(alpha_noise_variance >= 0.0)) {
    return InvalidArgument("ekf warm start: alpha_noise_variance must be >= 0");
  }
  return Status::Ok();
}

void EkfWarmStart::Push(const EngineSample& s, double dt_s, double g) {
  if (s.is_static) return;
  const double w2 = s.omega_rad_s * s.omega_rad_s, a = s.alpha_rad_s2;
  // Kᵀ = −alpha J − omega² I (Jᵀ = −J); positioning-math.md §3.
  const Vec2 d = s.f2_in_a1 - s.f1_in_a1;
  const Vec2 m =
      0.5 * (s.f1_in_a1 + s.f2_in_a1) - g * Vec2(std::sin(s.psi_rad), std::cos(s.psi_rad));
  auto kt = [&](const Vec2& b) { return Vec2(-w2 * b.x() + a * b.y(), -a * b.x() - w2 * b.y()); };
  ktd_ += kt(d);
  kts_ += kt(m);
  normal_ += w2 * w2 + a * a - options_.alpha_noise_variance;
  excitation_ += (w2 * w2 + a * a) * dt_s;
  motion_s_ += dt_s;
}

Vec4 EkfWarmStart::Solution() const {
  Vec4 x = Vec4::Zero();
  if (normal_ > 0.0) x << kts_ / normal_, ktd_ / normal_;
  return x;
}

Status QJerkAdaptationOptions::Validate() const {
  if (!(scale > 0.0) || !(min > 0.0) || !(lag_s > 0.0) || !(rise_s > 0.0) || !(decay_s > 0.0)) {
    return InvalidArgument("ekf q_adaptation: scale, min, lag_s, rise_s and decay_s must be > 0");
  }
  return Status::Ok();
}

void JerkTracker::Push(const EngineSample& s) {
  if (!options_.enabled) return;  // QJerk() gives the configured value anyway (the seed EKF)
  if (s.is_static) {
    have_lag_ = false;  // a difference spans dynamic samples only
    return;
  }
  if (!have_lag_) {
    have_lag_ = true;
    lag_alpha_rad_s2_ = s.alpha_rad_s2;
    lag_t_s_ = s.t_s;
    return;
  }
  const double span_s = s.t_s - lag_t_s_;
  if (span_s < options_.lag_s) return;
  const double jerk = (s.alpha_rad_s2 - lag_alpha_rad_s2_) / span_s;
  // Two independent alpha noises per difference: an upper bound (the smoother's output noise
  // is correlated over its window, which makes the difference's smaller).
  const double noise = 2.0 * alpha_noise_variance_ / (span_s * span_s);
  const double j2 = std::max(0.0, jerk * jerk - noise);
  const double a2 = std::max(0.0, s.alpha_rad_s2 * s.alpha_rad_s2 - alpha_noise_variance_);
  if (jerk_sq_ < 0.0) {
    jerk_sq_ = j2;
    alpha_sq_ = a2;
  } else {
    auto follow = [&](double value, double* envelope) {
      const double tau = value > *envelope ? options_.rise_s : options_.decay_s;
      *envelope += (1.0 - std::exp(-span_s / tau)) * (value - *envelope);
    };
    follow(j2, &jerk_sq_);
    follow(a2, &alpha_sq_);
  }
  lag_alpha_rad_s2_ = s.alpha_rad_s2;
  lag_t_s_ = s.t_s;
}

double JerkTracker::QJerk(double configured) const {
  if (!options_.enabled || jerk_sq_ < 0.0) return configured;
  return std::max(options_.min, options_.scale * std::sqrt(jerk_sq_ * alpha_sq_));
}

void JerkTracker::Save(ArchiveWriter* w) const {
  w->F64(alpha_noise_variance_);
  w->Bool(have_lag_);
  w->F64(lag_alpha_rad_s2_);
  w->F64(lag_t_s_);
  w->F64(jerk_sq_);
  w->F64(alpha_sq_);
}

Status JerkTracker::Load(ArchiveReader* r) {
  ACCELPOS_RETURN_IF_ERROR(r->F64(&alpha_noise_variance_, "jerk tracker"));
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&have_lag_, "jerk tracker"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&lag_alpha_rad_s2_, "jerk tracker"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&lag_t_s_, "jerk tracker"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&jerk_sq_, "jerk tracker"));
  return r->F64(&alpha_sq_, "jerk tracker");
}

void EkfWarmStart::Save(ArchiveWriter* w) const {
  w->F64(options_.alpha_noise_variance);  // set by the driver, not by the configuration
  w->F64(normal_);
  w->Matrix(ktd_);
  w->Matrix(kts_);
  w->F64(excitation_);
  w->F64(motion_s_);
}

Status EkfWarmStart::Load(ArchiveReader* r) {
  ACCELPOS_RETURN_IF_ERROR(r->F64(&options_.alpha_noise_variance, "warm start"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&normal_, "warm start"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&ktd_, "warm start"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&kts_, "warm start"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&excitation_, "warm start"));
  return r->F64(&motion_s_, "warm start motion time");
}

Status EkfSeedOptions::Validate() const {
  ACCELPOS_RETURN_IF_ERROR(warm_start.Validate());
  ACCELPOS_RETURN_IF_ERROR(q_adaptation.Validate());
  if (!(q_jerk > 0.0)) return InvalidArgument("ekf: q_jerk must be > 0");
  if (!(q_distance >= 0.0)) return InvalidArgument("ekf: q_distance must be >= 0");
  if (!(initial_sigma_m > 0.0)) return InvalidArgument("ekf: initial_sigma_m must be > 0");
  if (!(initial_sigma_alpha > 0.0)) return InvalidArgument("ekf: initial_sigma_alpha must be > 0");
  if (!(gravity_mps2 > 0.0)) return InvalidArgument("ekf: gravity_mps2 must be > 0");
  return ValidateMeasurementNoise(r, r_floor, "ekf");
}

Result<EkfSeed> EkfSeed::Create(const EkfSeedOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  EkfSeed e;
  e.options_ = options;
  e.r_ = RegularisedMeasurementNoise(options.r, options.r_floor);
  e.whitening_ = WhiteningOf(e.r_);
  e.Reset();  // also forms the sample noise from R (UpdateSampleNoise)
  return e;
}

void EkfSeed::Reset() {
  warm_ = EkfWarmStart(options_.warm_start);
  warm_done_ = !options_.warm_start.enabled;
  distances_started_ = warm_done_ || !options_.warm_start.hold_distances_until_ready;
  q_jerk_ = options_.q_jerk;
  jerk_ = JerkTracker(options_.q_adaptation, options_.warm_start.alpha_noise_variance);
  x_.setZero();
  x_.segment<4>(2) = options_.initial_rl_m;
  p_.setZero();
  p_(0, 0) = r_(4, 4);
  p_(1, 1) = options_.initial_sigma_alpha * options_.initial_sigma_alpha;
  for (int i = 2; i < 6; ++i) p_(i, i) = options_.initial_sigma_m * options_.initial_sigma_m;
  samples_ = 0;
  last_t_s_ = 0.0;
  calibration_variance_.setZero();
  UpdateSampleNoise();
}

void EkfSeed::ReopenDistances() { ReopenDistances(options_.initial_sigma_m); }

void EkfSeed::ReopenDistances(double sigma_m) {
  // The warm start again (ekf_seed.h): a filter re-opened to a wide sd linearises far from
  // the new geometry and settles short by the errors-in-variables ratio, as at a cold start.
  warm_ = EkfWarmStart(options_.warm_start);
  warm_done_ = !options_.warm_start.enabled;
  for (int i = 2; i < 6; ++i) ResetStateCovariance<6>(i, sigma_m * sigma_m, &p_);
}

void EkfSeed::InflateDistances(double fraction) {
  if (warm_done_) InflateDistanceCovariance<6>(fraction, x_, &p_);
}

Vec5 EkfSeed::Measurement(const Vec6& x) {
  // positioning-math.md §3: d = (alpha J − omega² I) l, s − g = (alpha J − omega² I) r.
  const double w2 = x[0] * x[0], a = x[1];
  Vec5 h;
  h << -a * x[5] - w2 * x[4], a * x[4] - w2 * x[5], -a * x[3] - w2 * x[2], a * x[2] - w2 * x[3],
      x[0];
  return h;
}

Mat56 EkfSeed::MeasurementJacobian(const Vec6& x) {
  const double w = x[0], w2 = w * w, a = x[1];
  const double rx = x[2], ry = x[3], lx = x[4], ly = x[5];
  Mat56 h;
  //     omega      alpha  rx   ry   lx   ly
  h << -2 * w * lx, -ly, 0, 0, -w2, -a,  //
      -2 * w * ly, lx, 0, 0, a, -w2,     //
      -2 * w * rx, -ry, -w2, -a, 0, 0,   //
      -2 * w * ry, rx, a, -w2, 0, 0,     //
      1, 0, 0, 0, 0, 0;
  return h;
}

Vec5 EkfSeed::Observe(const EngineSample& s, double g) {
  const Vec2 d = s.f2_in_a1 - s.f1_in_a1;
  const Vec2 m = 0.5 * (s.f1_in_a1 + s.f2_in_a1);
  const double sin_psi = std::sin(s.psi_rad), cos_psi = std::cos(s.psi_rad);  // one sincos
  Vec5 y;
  y << d.x(), d.y(), m.x() - g * sin_psi, m.y() - g * cos_psi, s.omega_gyro_rad_s;
  return y;
}

Mat5 EkfSeed::StaticMeasurementCovariance(const EngineSample* samples, int n, double g) {
  Mat5 c = Mat5::Zero();
  if (n < 2) return c;
  Vec5 mean = Vec5::Zero();
  for (int i = 0; i < n; ++i) mean += Observe(samples[i], g);
  mean /= n;
  for (int i = 0; i < n; ++i) {
    const Vec5 e = Observe(samples[i], g) - mean;
    c.noalias() += e * e.transpose();
  }
  return c / (n - 1);
}

void EkfSeed::Reanchor(const EngineSample& s) {
  if (samples_ == 0) return;  // the first Push() initialises them anyway
  x_[0] = s.omega_gyro_rad_s;
  x_[1] = 0.0;
  ResetStateCovariance<6>(0, r_(4, 4), &p_);  // as Reset(): the gyro channel's variance
  ResetStateCovariance<6>(1, options_.initial_sigma_alpha * options_.initial_sigma_alpha, &p_);
  last_t_s_ = s.t_s;
}

EkfStepInfo EkfSeed::Push(const EngineSample& s) {
  if (samples_ == 0) {
    x_[0] = s.omega_gyro_rad_s;
  } else {
    const double dt = s.t_s - last_t_s_;
    // Predict: omega += alpha dt (constant alpha), F = I + dt e0 e1ᵀ.
    x_[0] += x_[1] * dt;
    // F P Fᵀ as a row and a column correction.
    p_.row(0) += dt * p_.row(1);
    p_.col(0) += dt * p_.col(1);
    const double q = q_jerk_;
    p_(0, 0) += q * dt * dt * dt / 3.0;
    p_(0, 1) += q * dt * dt / 2.0;
    p_(1, 0) += q * dt * dt / 2.0;
    p_(1, 1) += q * dt;
    for (int i = 2; i < 6; ++i) p_(i, i) += options_.q_distance * dt;
    if (!warm_done_) {
      warm_.Push(s, dt, options_.gravity_mps2);
      if (warm_.ready()) {
        ApplyWarmStart<6>(warm_, &x_, &p_);
        warm_done_ = true;
        distances_started_ = true;
      }
    }
    jerk_.Push(s);
    if (warm_done_) q_jerk_ = jerk_.QJerk(options_.q_jerk);  // for the next prediction
  }
  last_t_s_ = s.t_s;
  ++samples_;

  const Vec5 y = Observe(s, options_.gravity_mps2);
  Mat56 h = MeasurementJacobian(x_);
  if (!options_.accel_updates_kinematics) h.block<4, 2>(0, 0).setZero();
  EkfStepInfo info;
  // The sample's calibration variance, taken every kCalibrationNoiseEvery samples (by the
  // filter's own count, so independent of batching and restored with it): the 5×5 Cholesky of
  // R per sample cost the seed configuration 17 % of its speed, and the variance follows the
  // link's angle, which moves little in 20 ms.
  if ((samples_ - 1) % kCalibrationNoiseEvery == 0) {
    calibration_variance_ = s.calibration_variance;
    UpdateSampleNoise();
  }
  SequentialJosephUpdate<6>(h, y - Measurement(x_), r_sample_, whitening_sample_, &x_, &p_, &info,
                            s.is_static || !distances_started_, options_.jump_score);
  return info;
}

void EkfSeed::UpdateSampleNoise() {
  // The calibration variance on the d and s channels' diagonal; with none, R's own whitening.
  r_sample_ = r_;
  r_sample_.diagonal().head<4>() += calibration_variance_;
  whitening_sample_ = calibration_variance_.maxCoeff() > 0.0 ? WhiteningOf(r_sample_) : whitening_;
}

EngineEstimate EkfSeed::Estimate() const {
  EngineEstimate e;
  e.valid = samples_ > 0 && distances_started_;
  e.samples = samples_;
  e.r_in_a1 = x_.segment<2>(2);
  e.l_in_a1 = x_.segment<2>(4);
  e.cov_rl = p_.block<4, 4>(2, 2);
  return e;
}

void EkfSeed::Save(ArchiveWriter* w) const {
  w->Tag(0x454b4605);  // "EKF" v5: + distances started (v4: the calibration variance in use)
  w->Matrix(x_);
  w->Matrix(p_);
  w->Matrix(r_);
  w->F64(last_t_s_);
  w->I64(samples_);
  warm_.Save(w);
  w->Bool(warm_done_);
  w->Bool(distances_started_);
  w->F64(q_jerk_);
  jerk_.Save(w);
  w->Matrix(calibration_variance_);
}

Status EkfSeed::Load(ArchiveReader* r) {
  ACCELPOS_RETURN_IF_ERROR(r->Tag(0x454b4605, "EkfSeed"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&x_, "EkfSeed x"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&p_, "EkfSeed P"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&r_, "EkfSeed R"));
  whitening_ = WhiteningOf(r_);
  ACCELPOS_RETURN_IF_ERROR(r->F64(&last_t_s_, "EkfSeed t"));
  std::int64_t n = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&n, "EkfSeed samples"));
  samples_ = n;
  ACCELPOS_RETURN_IF_ERROR(warm_.Load(r));
  // Set by the driver after Create(), so not in the options a restoring driver passes: a
  // re-opened warm start (ReopenDistances) needs it.
  options_.warm_start.alpha_noise_variance = warm_.options().alpha_noise_variance;
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&warm_done_, "EkfSeed warm start done"));
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&distances_started_, "EkfSeed distances started"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&q_jerk_, "EkfSeed q_jerk"));
  ACCELPOS_RETURN_IF_ERROR(jerk_.Load(r));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&calibration_variance_, "EkfSeed calibration variance"));
  UpdateSampleNoise();
  return Status::Ok();
}

}  // namespace accelpos::positioning
