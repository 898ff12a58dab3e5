#include "core/positioning/ekf_augmented.h"

#include <cmath>

#include "core/positioning/measurement_noise.h"

namespace accelpos::positioning {

Status EkfAugmentedOptions::Validate() const {
  if (!(q_jerk > 0.0)) return InvalidArgument("ekf-aug: q_jerk must be > 0");
  if (!(q_distance >= 0.0)) return InvalidArgument("ekf-aug: q_distance must be >= 0");
  if (!(q_bias >= 0.0)) return InvalidArgument("ekf-aug: q_bias must be >= 0");
  if (!(initial_sigma_m > 0.0) || !(initial_sigma_alpha > 0.0) || !(initial_sigma_psi_rad > 0.0) ||
      !(initial_sigma_bias_rad_s > 0.0)) {
    return InvalidArgument("ekf-aug: initial sigmas must be > 0");
  }
  if (!(warmup_sigma_m >= 0.0) || !(warmup_psi_sigma_rad > 0.0)) {
    return InvalidArgument("ekf-aug: warmup_sigma_m >= 0 and warmup_psi_sigma_rad > 0");
  }
  if (!(gravity_mps2 > 0.0)) return InvalidArgument("ekf-aug: gravity_mps2 must be > 0");
  ACCELPOS_RETURN_IF_ERROR(warm_start.Validate());
  ACCELPOS_RETURN_IF_ERROR(q_adaptation.Validate());
  return ValidateMeasurementNoise(r, r_floor, "ekf-aug");
}

Result<EkfAugmented> EkfAugmented::Create(const EkfAugmentedOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  EkfAugmented e;
  e.options_ = options;
  e.r_ = RegularisedMeasurementNoise(options.r, options.r_floor);
  e.whitening_ = WhiteningOf(e.r_);
  e.Reset();
  return e;
}

Mat8 EkfAugmented::InitialCovariance(const EkfAugmentedOptions& o, double gyro_variance) {
  Mat8 p = Mat8::Zero();
  p(0, 0) = gyro_variance;
  p(1, 1) = o.initial_sigma_alpha * o.initial_sigma_alpha;
  for (int i = 2; i < 6; ++i) p(i, i) = o.initial_sigma_m * o.initial_sigma_m;
  p(6, 6) = o.initial_sigma_psi_rad * o.initial_sigma_psi_rad;
  p(7, 7) = o.initial_sigma_bias_rad_s * o.initial_sigma_bias_rad_s;
  return p;
}

void EkfAugmented::Reset() {
  warm_ = EkfWarmStart(options_.warm_start);
  warm_done_ = !options_.warm_start.enabled;
  distances_started_ = warm_done_ || !options_.warm_start.hold_distances_until_ready;
  q_jerk_ = options_.q_jerk;
  jerk_ = JerkTracker(options_.q_adaptation, options_.warm_start.alpha_noise_variance);
  x_.setZero();
  x_.segment<4>(2) = options_.initial_rl_m;
  p_ = InitialCovariance(options_, r_(4, 4));
  samples_ = 0;
  last_t_s_ = 0.0;
}

void EkfAugmented::ReopenDistances() { ReopenDistances(options_.initial_sigma_m); }

void EkfAugmented::ReopenDistances(double sigma_m) {
  warm_ = EkfWarmStart(options_.warm_start);  // as EkfSeed::ReopenDistances
  warm_done_ = !options_.warm_start.enabled;
  for (int i = 2; i < 6; ++i) ResetStateCovariance<8>(i, sigma_m * sigma_m, &p_);
}

void EkfAugmented::Reanchor(const EngineSample& s) {
  if (samples_ == 0) return;           // the first Push() initialises them anyway
  x_[0] = s.omega_gyro_rad_s - x_[7];  // the gyro reads omega + b
  x_[1] = 0.0;
  x_[6] = s.psi_rad;
  // omega's and alpha's as InitialCovariance(): the gyro channel's variance, the initial sd.
  ResetStateCovariance<8>(0, r_(4, 4), &p_);
  ResetStateCovariance<8>(1, options_.initial_sigma_alpha * options_.initial_sigma_alpha, &p_);
  ResetStateCovariance<8>(6, options_.warmup_psi_sigma_rad * options_.warmup_psi_sigma_rad, &p_);
  last_t_s_ = s.t_s;
}

Vec5 EkfAugmented::Measurement(const Vec8& x, double g) {
  return Measurement(x, g, std::sin(x[6]), std::cos(x[6]));
}

Vec5 EkfAugmented::Measurement(const Vec8& x, double g, double sin_psi, double cos_psi) {
  const double w2 = x[0] * x[0], a = x[1];
  Vec5 h;
  h << -a * x[5] - w2 * x[4], a * x[4] - w2 * x[5], -a * x[3] - w2 * x[2] + g * sin_psi,
      a * x[2] - w2 * x[3] + g * cos_psi, x[0] + x[7];
  return h;
}

Mat58 EkfAugmented::MeasurementJacobian(const Vec8& x, double g) {
  return MeasurementJacobian(x, g, std::sin(x[6]), std::cos(x[6]));
}

Mat58 EkfAugmented::MeasurementJacobian(const Vec8& x, double g, double sin_psi, double cos_psi) {
  const double w = x[0], w2 = w * w, a = x[1];
  const double rx = x[2], ry = x[3], lx = x[4], ly = x[5];
  Mat58 h;
  //     omega      alpha  rx   ry   lx   ly   psi           b
  h << -2 * w * lx, -ly, 0, 0, -w2, -a, 0, 0,           //
      -2 * w * ly, lx, 0, 0, a, -w2, 0, 0,              //
      -2 * w * rx, -ry, -w2, -a, 0, 0, g * cos_psi, 0,  //
      -2 * w * ry, rx, a, -w2, 0, 0, -g * sin_psi, 0,   //
      1, 0, 0, 0, 0, 0, 0, 1;
  return h;
}

Vec5 EkfAugmented::Observe(const EngineSample& s) {
  const Vec2 d = s.f2_in_a1 - s.f1_in_a1;
  const Vec2 m = 0.5 * (s.f1_in_a1 + s.f2_in_a1);
  Vec5 y;
  y << d.x(), d.y(), m.x(), m.y(), s.omega_gyro_rad_s;
  return y;
}

EkfStepInfo EkfAugmented::Push(const EngineSample& s) { return PushImpl(s, nullptr); }

EkfStepInfo EkfAugmented::PushWithPrior(const EngineSample& s, EkfAugmentedPrior* prior) {
  return PushImpl(s, prior);
}

Mat8 EkfAugmented::Transition(double dt) {
  Mat8 f = Mat8::Identity();
  f(0, 1) = dt;
  f(6, 0) = dt;
  f(6, 1) = 0.5 * dt * dt;
  return f;
}

Mat8 EkfAugmented::ProcessNoise(double dt, double q_jerk, const EkfAugmentedOptions& o) {
  // The same terms Push() adds (white jerk on (psi, omega, alpha) = states (6, 0, 1)).
  const double q = q_jerk;
  const double dt2 = dt * dt, dt3 = dt2 * dt, dt4 = dt3 * dt, dt5 = dt4 * dt;
  Mat8 m = Mat8::Zero();
  m(6, 6) = q * dt5 / 20.0;
  m(6, 0) = m(0, 6) = q * dt4 / 8.0;
  m(6, 1) = m(1, 6) = q * dt3 / 6.0;
  m(0, 0) = q * dt3 / 3.0;
  m(0, 1) = m(1, 0) = q * dt2 / 2.0;
  m(1, 1) = q * dt;
  for (int i = 2; i < 6; ++i) m(i, i) = o.q_distance * dt;
  m(7, 7) = o.q_bias * dt;
  return m;
}

EkfStepInfo EkfAugmented::PushImpl(const EngineSample& s, EkfAugmentedPrior* prior) {
  if (prior) *prior = EkfAugmentedPrior{};
  if (samples_ == 0) {
    x_[0] = s.omega_gyro_rad_s;
    x_[6] = s.psi_rad;
    if (prior) prior->first = true;
  } else {
    const double dt = s.t_s - last_t_s_;
    if (prior) {
      prior->dt_s = dt;
      prior->q_jerk = q_jerk_;
    }
    x_[6] += x_[0] * dt + 0.5 * x_[1] * dt * dt;
    x_[0] += x_[1] * dt;
    // F P Fᵀ, F = Transition(dt) = I + dt (e0 e1ᵀ + e6 e0ᵀ) + dt²/2 e6 e1ᵀ: rows, then columns
    // (three rank-one corrections; the dense 8×8 products went through Eigen's GEMM kernel).
    {
      const Eigen::Matrix<double, 1, 8> r0 = p_.row(0), r1 = p_.row(1);
      p_.row(0) += dt * r1;
      p_.row(6) += dt * r0 + (0.5 * dt * dt) * r1;
      const Vec8 c0 = p_.col(0), c1 = p_.col(1);
      p_.col(0) += dt * c1;
      p_.col(6) += dt * c0 + (0.5 * dt * dt) * c1;
    }
    const double q = q_jerk_;
    const double dt2 = dt * dt, dt3 = dt2 * dt, dt4 = dt3 * dt, dt5 = dt4 * dt;
    // White jerk on (psi, omega, alpha) = states (6, 0, 1).
    p_(6, 6) += q * dt5 / 20.0;
    p_(6, 0) += q * dt4 / 8.0;
    p_(0, 6) += q * dt4 / 8.0;
    p_(6, 1) += q * dt3 / 6.0;
    p_(1, 6) += q * dt3 / 6.0;
    p_(0, 0) += q * dt3 / 3.0;
    p_(0, 1) += q * dt2 / 2.0;
    p_(1, 0) += q * dt2 / 2.0;
    p_(1, 1) += q * dt;
    for (int i = 2; i < 6; ++i) p_(i, i) += options_.q_distance * dt;
    p_(7, 7) += options_.q_bias * dt;
    if (!warm_done_) {
      warm_.Push(s, dt, options_.gravity_mps2);
      if (warm_.ready()) {
        ApplyWarmStart<8>(warm_, &x_, &p_);
        warm_done_ = true;
        distances_started_ = true;
        if (prior) prior->warm_start_applied = true;
      }
    }
    jerk_.Push(s);
    if (warm_done_) q_jerk_ = jerk_.QJerk(options_.q_jerk);  // for the next prediction
  }
  last_t_s_ = s.t_s;
  ++samples_;

  const double g = options_.gravity_mps2;
  const Vec5 y = Observe(s);
  const bool warm = warming_up();
  if (warm) {
    // psi as an input (the seed EKF's way): the driver's angle, psi's row/column of P held at
    // the warm-up sd with no correlations, and its column of H zeroed below.
    x_[6] = s.psi_rad;
    p_.row(6).setZero();
    p_.col(6).setZero();
    p_(6, 6) = options_.warmup_psi_sigma_rad * options_.warmup_psi_sigma_rad;
  }
  if (prior) {
    prior->x = x_;
    prior->p = p_;
    prior->psi_input = warm;
  }
  const double sin_psi = std::sin(x_[6]), cos_psi = std::cos(x_[6]);
  Mat58 h = MeasurementJacobian(x_, g, sin_psi, cos_psi);
  if (warm) h.col(6).setZero();
  EkfStepInfo info;
  // Not EngineSample::calibration_variance (the seed EKF's): measured on the accuracy bench
  // (seeds 6–15, docs/accuracy.md), the difference channel's part changed nothing beyond
  // ±0.2 points, and the mean channel's let psi, a state here that the white-jerk model lets
  // follow an angle error, drift with the gyro (static_heavy seed 9, perturbed: 0.7 → 290 %).
  SequentialJosephUpdate<8>(h, y - Measurement(x_, g, sin_psi, cos_psi), r_, whitening_, &x_, &p_,
                            &info, s.is_static || !distances_started_, options_.jump_score);
  if (warm) {
    x_[6] = s.psi_rad;  // the zeroed column leaves psi uncorrected; keep the input exactly
  }
  return info;
}

bool EkfAugmented::warming_up() const {
  const double v = options_.warmup_sigma_m * options_.warmup_sigma_m;
  return p_.diagonal().segment<4>(2).maxCoeff() > v;
}

EngineEstimate EkfAugmented::Estimate() const {
  EngineEstimate e;
  e.valid = samples_ > 0 && distances_started_;
  e.samples = samples_;
  e.r_in_a1 = x_.segment<2>(2);
  e.l_in_a1 = x_.segment<2>(4);
  e.cov_rl = p_.block<4, 4>(2, 2);
  return e;
}

void EkfAugmented::Save(ArchiveWriter* w) const {
  w->Tag(0x454b4104);  // "EKA" v4: + distances started (v3: warm start motion time, q_jerk)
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
}

Status EkfAugmented::Load(ArchiveReader* r) {
  ACCELPOS_RETURN_IF_ERROR(r->Tag(0x454b4104, "EkfAugmented"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&x_, "EkfAugmented x"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&p_, "EkfAugmented P"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&r_, "EkfAugmented R"));
  whitening_ = WhiteningOf(r_);
  ACCELPOS_RETURN_IF_ERROR(r->F64(&last_t_s_, "EkfAugmented t"));
  std::int64_t n = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&n, "EkfAugmented samples"));
  samples_ = n;
  ACCELPOS_RETURN_IF_ERROR(warm_.Load(r));
  // Set by the driver after Create(), so not in the options a restoring driver passes: a
  // re-opened warm start (ReopenDistances) needs it.
  options_.warm_start.alpha_noise_variance = warm_.options().alpha_noise_variance;
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&warm_done_, "EkfAugmented warm start done"));
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&distances_started_, "EkfAugmented distances started"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&q_jerk_, "EkfAugmented q_jerk"));
  return jerk_.Load(r);
}

}  // namespace accelpos::positioning
