#include "core/sim/simulator.h"

#include <cmath>
#include <numbers>
#include <utility>

#include "core/common/sensor_model.h"

namespace accelpos::sim {

namespace {

constexpr double kEncoderStepRad = 2.0 * std::numbers::pi / 1024.0;  // 10-bit MA3
// Nominal sensitivities used to express the perturbation ranges (given in volts) in SI.
constexpr double kNominalAccelVPerG = 0.145;
constexpr double kNominalGyroVPerRadS = 1.4324;

nlohmann::json Vec2Json(const Vec2& v) { return nlohmann::json::array({v.x(), v.y()}); }

}  // namespace

Result<Simulator> Simulator::Create(const ScenarioOptions& options) {
  ACCELPOS_ASSIGN_OR_RETURN(ScenarioSpec spec, BuildScenario(options));
  return FromSpec(std::move(spec));
}

Result<Simulator> Simulator::FromSpec(ScenarioSpec spec) {
  ACCELPOS_RETURN_IF_ERROR(spec.options.Validate());
  if (spec.placements.empty() || spec.placements.size() != spec.accel.size() ||
      static_cast<int>(spec.placements.size()) > kMaxAccelerometers) {
    return InvalidArgument("spec: placements and accelerometer parameters must match (1..8)");
  }
  if (spec.options.slip && spec.kinematics != Kinematics::kLink) {
    return InvalidArgument("slip: only the link scenarios move a sensor on the link");
  }
  if (!(spec.rate_hz > 0.0) || !(spec.duration_s > 0.0)) {
    return InvalidArgument("spec: rate_hz and duration_s must be positive");
  }
  Simulator sim;
  sim.spec_ = std::move(spec);
  sim.Prepare();
  sim.Restart();
  return sim;
}

void Simulator::Prepare() {
  const ScenarioSpec& s = spec_;
  const ScenarioOptions& o = s.options;
  accel_count_ = static_cast<int>(s.placements.size());
  sample_count_ = std::llround(s.duration_s * s.rate_hz);
  gravity_mps2_ = kStandardGravityMps2;
  si_ = o.units == RawUnits::kSi;
  encoder_step_rad_ = s.imperfections.encoder_quantisation ? kEncoderStepRad : 0.0;
  const double dt = 1.0 / s.rate_hz;

  // Channels.
  header_ = RecordingHeader{};
  header_.units = o.units;
  header_.sensor_set = o.sensor_set;
  header_.channels.gyro = true;
  header_.channels.encoder = s.encoder_column;
  header_.channels.temp_c = s.temp_column;
  for (int k = 0; k < accel_count_; ++k) header_.channels.accel[k] = true;
  header_.metadata = {{"units", RawUnitsName(o.units)},
                      {"sensor_set", o.sensor_set},
                      {"scenario", o.name},
                      {"seed", std::to_string(o.seed)}};

  // True calibration (volts), the data's generator.
  Calibration volts;
  volts.sensor_set = o.sensor_set;
  volts.raw_units = RawUnits::kVolts;
  volts.gravity_mps2 = gravity_mps2_;
  GyroCalibration gyro_cal;
  const bool drift = s.imperfections.drift;
  gyro_cal.offset =
      s.gyro.offset_v +
      (drift ? s.gyro.temp_coeff_v_per_c * (s.temperature.At(0.0) - s.temperature.mean_c) : 0.0);
  gyro_cal.offset_drift_per_s = drift ? s.gyro.drift_v_per_s : 0.0;
  gyro_cal.sensitivity_per_rad_s = s.gyro.sensitivity_v_per_rad_s;
  volts.gyro = gyro_cal;
  for (int k = 0; k < accel_count_; ++k) {
    AccelCalibration a;
    a.bias = s.accel[k].bias_v;
    a.sensitivity_per_g = s.accel[k].sensitivity_v_per_g;
    a.delta_rad = k == 0 ? 0.0 : s.placements[k].delta_rad;
    a.mirrored = k == 0 ? false : s.placements[k].mirrored;
    volts.accelerometers[k] = a;
  }
  gyro_offset0_v_ = gyro_cal.offset;
  inv_gyro_sensitivity_ = 1.0 / gyro_cal.sensitivity_per_rad_s;
  if (si_) {
    Calibration si = Calibration::IdentitySi(accel_count_, gravity_mps2_);
    si.sensor_set = o.sensor_set;
    si.gyro->offset_drift_per_s = gyro_cal.offset_drift_per_s * inv_gyro_sensitivity_;
    for (int k = 1; k < accel_count_; ++k) {
      si.accelerometers[k]->delta_rad = volts.accelerometers[k]->delta_rad;
      si.accelerometers[k]->mirrored = volts.accelerometers[k]->mirrored;
    }
    true_calibration_ = si;
  } else {
    true_calibration_ = volts;
  }
  perturbed_calibration_ = PerturbCalibration(true_calibration_, o.seed);

  // Per-sample precomputation.
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    p_[k].setZero();
    a1_to_sensor_[k].setIdentity();
    g_inv_s_[k].setIdentity();
    z_sign_[k] = 1.0;
  }
  for (int k = 0; k < accel_count_; ++k) {
    p_[k] = s.placements[k].p_from_joint_in_a1;
    const AccelCalibration& a = *volts.accelerometers[k];
    a1_to_sensor_[k] = SensorToA1Matrix(a.delta_rad, a.mirrored).inverse();
    // A mirrored sensor is turned over about its x axis: its z axis is reversed too.
    z_sign_[k] = a.mirrored ? -1.0 : 1.0;
    g_inv_s_[k] = gravity_mps2_ * a.sensitivity_per_g.inverse();
    accel_[k].Configure(s.accel[k], s.imperfections, dt, gravity_mps2_);
  }
  if (o.slip) {
    slip_index_ = o.slip->accel_index;
    slip_at_s_ = o.slip->at_s;
    slip_p_ = o.slip->p_from_joint_in_a1;
    slip_p_before_ = p_[slip_index_];
  }
  gyro_.Configure(s.gyro, s.temperature, s.imperfections, dt);
  adc_ = AdcQuantiser(s.adc);

  // truth.json
  nlohmann::json t;
  t["format"] = "accelpos-sim-truth-v1";
  t["scenario"] = o.name;
  t["seed"] = o.seed;
  t["rate_hz"] = s.rate_hz;
  t["duration_s"] = s.duration_s;
  t["samples"] = sample_count_;
  t["units"] = RawUnitsName(o.units);
  t["ideal"] = o.ideal;
  t["gravity_mps2"] = gravity_mps2_;
  t["kinematics"] = s.kinematics == Kinematics::kLink ? "link" : "table";
  const Vec2 p1 = p_[0];
  t["joint_in_a1"] = Vec2Json(-p1);
  t["distance_joint_a1_m"] = p1.norm();
  if (accel_count_ >= 2) {
    const Vec2 l = p_[1] - p1, r = 0.5 * (p_[1] + p1);
    t["l"] = Vec2Json(l);
    t["r"] = Vec2Json(r);
    t["distance_a1_a2_m"] = l.norm();
    t["distance_joint_a2_m"] = p_[1].norm();
    t["delta_rad"] = s.placements[1].delta_rad;
    t["mirrored"] = s.placements[1].mirrored;
  }
  nlohmann::json accels = nlohmann::json::array();
  for (int k = 0; k < accel_count_; ++k) {
    accels.push_back({{"name", AccelName(k)},
                      {"p_from_joint_in_a1", Vec2Json(p_[k])},
                      {"p_in_a1", Vec2Json(p_[k] - p1)},
                      {"distance_joint_m", p_[k].norm()},
                      {"delta_rad", volts.accelerometers[k]->delta_rad},
                      {"mirrored", volts.accelerometers[k]->mirrored},
                      {"sensor", s.accel[k].ToJson()}});
  }
  t["accelerometers"] = accels;
  t["gyro"] = s.gyro.ToJson();
  t["gyro"]["offset_at_t0_v"] = gyro_cal.offset;
  t["temperature"] = s.temperature.ToJson();
  t["adc"] = s.adc.ToJson();
  t["adc"]["enabled"] = s.imperfections.adc;
  t["encoder_step_rad"] = encoder_step_rad_;
  t["imperfections"] = s.imperfections.ToJson();
  t["motion"] = {{"peak_rate_limit_rad_s", s.peak_rate_limit_rad_s},
                 {"static_time_s", s.motion.StaticTime()},
                 {"segments", s.motion.SegmentsJson()}};
  if (s.kinematics == Kinematics::kTable) {
    t["table"] = {{"tilt_rad", s.table.tilt_rad},
                  {"tilt_direction_rad", s.table.tilt_direction_rad},
                  {"holds", s.table.holds},
                  {"flip_segments", s.flip.SegmentsJson()}};
  }
  if (slip_index_ >= 0) {
    // The geometry after the slip; the top-level fields above describe the one before it.
    std::array<Vec2, kMaxAccelerometers> after = p_;
    after[slip_index_] = slip_p_;
    nlohmann::json slip = {{"accel", AccelName(slip_index_)},
                           {"at_s", slip_at_s_},
                           {"p_from_joint_in_a1_before", Vec2Json(slip_p_before_)},
                           {"p_from_joint_in_a1", Vec2Json(slip_p_)},
                           {"distance_joint_a1_m", after[0].norm()}};
    if (accel_count_ >= 2) {
      const Vec2 l = after[1] - after[0], r = 0.5 * (after[1] + after[0]);
      slip["l"] = Vec2Json(l);
      slip["r"] = Vec2Json(r);
      slip["distance_a1_a2_m"] = l.norm();
      slip["distance_joint_a2_m"] = after[1].norm();
    }
    t["slip"] = std::move(slip);
  }
  t["details"] = s.details;
  truth_ = std::move(t);
}

void Simulator::Restart() {
  next_index_ = 0;
  if (slip_index_ >= 0) p_[slip_index_] = slip_p_before_;
  cursor_ = flip_cursor_ = 0;
  noise_rng_ = SimRng::ForStream(spec_.options.seed, RngStream::kNoise);
  MotionState link;
  std::array<Vec2, kMaxAccelerometers> f{};
  std::array<double, kMaxAccelerometers> fz{};
  double omega = 0.0;
  ComputeKinematics(0.0, &link, f.data(), fz.data(), &omega);
  for (int k = 0; k < accel_count_; ++k) accel_[k].Reset(f[k], fz[k], noise_rng_);
  gyro_.Reset(omega, noise_rng_);
  cursor_ = flip_cursor_ = 0;
}

Vec2 Simulator::TrueSpecificForceInA1(int k, const MotionState& m) const {
  const Vec2& p = p_[k];
  const double w2 = m.omega_rad_s * m.omega_rad_s;
  return Vec2(-m.alpha_rad_s2 * p.y() - w2 * p.x() + gravity_mps2_ * std::sin(m.psi_rad),
              m.alpha_rad_s2 * p.x() - w2 * p.y() + gravity_mps2_ * std::cos(m.psi_rad));
}

void Simulator::ComputeKinematics(double t_s, MotionState* link, Vec2* f_sensor, double* fz_sensor,
                                  double* omega_gyro) {
  *link = spec_.motion.Evaluate(t_s, &cursor_);
  if (spec_.kinematics == Kinematics::kLink) {
    // positioning-math.md §1: f(p) = alpha J p − omega² p + g (sin psi, cos psi).
    const double w2 = link->omega_rad_s * link->omega_rad_s, a = link->alpha_rad_s2;
    const Vec2 grav = gravity_mps2_ * Vec2(std::sin(link->psi_rad), std::cos(link->psi_rad));
    for (int k = 0; k < accel_count_; ++k) {
      const Vec2& p = p_[k];
      const Vec2 f(-a * p.y() - w2 * p.x() + grav.x(), a * p.x() - w2 * p.y() + grav.y());
      f_sensor[k] = a1_to_sensor_[k] * f;
      fz_sensor[k] = 0.0;  // the joint axis is horizontal: gravity has no component along it
    }
    *omega_gyro = link->omega_rad_s;
    return;
  }
  // Table: a1's attitude is Rz(phi) Rx(theta) in table coordinates (theta: the flip about
  // a1's x axis); the sensed specific force is +g along the vertical, which the table's tilt
  // puts at (sin b cos phi0, sin b sin phi0, cos b) in table coordinates.
  const MotionState flip = spec_.flip.Evaluate(t_s, &flip_cursor_);
  const double b = spec_.table.tilt_rad, phi0 = spec_.table.tilt_direction_rad;
  const Vec3 f_table =
      gravity_mps2_ * Vec3(std::sin(b) * std::cos(phi0), std::sin(b) * std::sin(phi0), std::cos(b));
  const double cp = std::cos(link->psi_rad), sp = std::sin(link->psi_rad);
  const double ct = std::cos(flip.psi_rad), st = std::sin(flip.psi_rad);
  const Vec3 v(cp * f_table.x() + sp * f_table.y(), -sp * f_table.x() + cp * f_table.y(),
               f_table.z());
  const Vec2 f1(v.x(), ct * v.y() + st * v.z());
  const double f1z = -st * v.y() + ct * v.z();
  for (int k = 0; k < accel_count_; ++k) {
    f_sensor[k] = a1_to_sensor_[k] * f1;
    fz_sensor[k] = z_sign_[k] * f1z;
  }
  // The gyro's axis is a1's z axis: body rate z = phi' cos(theta).
  *omega_gyro = link->omega_rad_s * ct;
}

bool Simulator::Next(Sample* out) {
  if (next_index_ >= sample_count_) return false;
  const double t = static_cast<double>(next_index_) / spec_.rate_hz;
  if (slip_index_ >= 0 && t >= slip_at_s_) p_[slip_index_] = slip_p_;
  MotionState link;
  std::array<Vec2, kMaxAccelerometers> f;
  std::array<double, kMaxAccelerometers> fz;
  double omega = 0.0;
  ComputeKinematics(t, &link, f.data(), fz.data(), &omega);
  const bool adc = spec_.imperfections.adc;
  const AdcQuantiser& q = adc_;
  for (int k = 0; k < accel_count_; ++k) {
    Vec2 v = accel_[k].Step(f[k], fz[k], noise_rng_);
    if (adc) v = Vec2(q(v.x()), q(v.y()));
    if (si_) v = g_inv_s_[k] * (v - spec_.accel[k].bias_v);
    out->accel[k] = v;
  }
  for (int k = accel_count_; k < kMaxAccelerometers; ++k)
    out->accel[k].setConstant(Sample::kAbsent);
  double g = gyro_.Step(omega, t, noise_rng_);
  if (adc) g = q(g);
  if (si_) g = (g - gyro_offset0_v_) * inv_gyro_sensitivity_;
  out->t_s = t;
  out->gyro = g;
  if (spec_.encoder_column) {
    out->encoder_rad = encoder_step_rad_ > 0.0
                           ? std::nearbyint(link.psi_rad / encoder_step_rad_) * encoder_step_rad_
                           : link.psi_rad;
  } else {
    out->encoder_rad = Sample::kAbsent;
  }
  out->temp_c = spec_.temp_column ? spec_.temperature.At(t) : Sample::kAbsent;
  ++next_index_;
  return true;
}

Result<SimulationOutput> Simulate(const ScenarioOptions& options) {
  ACCELPOS_ASSIGN_OR_RETURN(Simulator sim, Simulator::Create(options));
  SimulationOutput out;
  out.recording.header = sim.header();
  out.recording.samples.resize(static_cast<std::size_t>(sim.sample_count()));
  for (auto& s : out.recording.samples) sim.Next(&s);
  out.true_calibration = sim.true_calibration();
  out.perturbed_calibration = sim.perturbed_calibration();
  out.truth = sim.truth();
  return out;
}

Calibration PerturbCalibration(const Calibration& truth, std::uint64_t seed) {
  SimRng rng = SimRng::ForStream(seed, RngStream::kPerturbation);
  Calibration c = truth;
  const bool si = truth.raw_units == RawUnits::kSi;
  const double g = truth.gravity_mps2;
  // scenarios.md "perturbed calibration", in volts; in si through the nominal sensitivities.
  const double gyro_v = si ? 1.0 / kNominalGyroVPerRadS : 1.0;
  const double accel_v = si ? g / kNominalAccelVPerG : 1.0;
  if (c.gyro) {
    c.gyro->offset += rng.Sign() * rng.Uniform(2e-3, 4e-3) * gyro_v;
    c.gyro->sensitivity_per_rad_s *= 1.0 + rng.Sign() * rng.Uniform(0.005, 0.01);
  }
  for (auto& a : c.accelerometers) {
    if (!a) continue;
    a->bias += Vec2(rng.Uniform(-3e-3, 3e-3), rng.Uniform(-3e-3, 3e-3)) * accel_v;
    a->sensitivity_per_g(0, 0) *= 1.0 + rng.Uniform(-0.003, 0.003);
    a->sensitivity_per_g(1, 1) *= 1.0 + rng.Uniform(-0.003, 0.003);
    const double cross = rng.Uniform(-1e-4, 1e-4) * accel_v;
    a->sensitivity_per_g(0, 1) += cross;
    a->sensitivity_per_g(1, 0) += cross;
  }
  return c;
}

}  // namespace accelpos::sim
