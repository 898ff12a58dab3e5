#include "core/sim/sensors.h"

#include <cmath>
#include <numbers>

namespace accelpos::sim {

namespace {

// ARMA burn-in (samples) so the process starts near stationarity; the slowest AR pole the
// identification tests use has |z| <= 0.95, whose transient decays by 0.95^2000 ~ 1e-45.
constexpr int kArmaBurnIn = 2000;

nlohmann::json Vec2Json(const Vec2& v) { return nlohmann::json::array({v.x(), v.y()}); }
nlohmann::json Mat2Json(const Mat2& m) {
  return nlohmann::json::array({{m(0, 0), m(0, 1)}, {m(1, 0), m(1, 1)}});
}

}  // namespace

Imperfections Imperfections::Ideal() {
  Imperfections imp;
  imp.noise = imp.filters = imp.adc = imp.drift = imp.periodic = imp.saturation = imp.out_of_plane =
      imp.encoder_quantisation = false;
  return imp;
}

nlohmann::json Imperfections::ToJson() const {
  return {{"noise", noise},
          {"filters", filters},
          {"adc", adc},
          {"drift", drift},
          {"periodic", periodic},
          {"saturation", saturation},
          {"out_of_plane", out_of_plane},
          {"encoder_quantisation", encoder_quantisation},
          {"noise_scale", noise_scale}};
}

nlohmann::json AccelSensorParams::ToJson() const {
  return {{"bias_v", Vec2Json(bias_v)},
          {"sensitivity_v_per_g", Mat2Json(sensitivity_v_per_g)},
          {"out_of_plane_v_per_g", Vec2Json(out_of_plane_v_per_g)},
          {"noise_density_g_per_rt_hz", noise_density_g_per_rt_hz},
          {"cutoff_hz", cutoff_hz},
          {"range_g", range_g}};
}

double TemperatureParams::At(double t_s) const {
  return mean_c + amplitude_c * std::sin(2.0 * std::numbers::pi * t_s / period_s + phase_rad);
}

nlohmann::json TemperatureParams::ToJson() const {
  return {{"mean_c", mean_c},
          {"amplitude_c", amplitude_c},
          {"period_s", period_s},
          {"phase_rad", phase_rad}};
}

nlohmann::json GyroSensorParams::ToJson() const {
  nlohmann::json j = {{"offset_v", offset_v},
                      {"sensitivity_v_per_rad_s", sensitivity_v_per_rad_s},
                      {"cutoff_hz", cutoff_hz},
                      {"noise_density_rad_s_per_rt_hz", noise_density_rad_s_per_rt_hz},
                      {"periodic_hz", periodic_hz},
                      {"periodic_amplitude_rad_s", periodic_amplitude_rad_s},
                      {"periodic_phase_rad", periodic_phase_rad},
                      {"drift_v_per_s", drift_v_per_s},
                      {"temp_coeff_v_per_c", temp_coeff_v_per_c},
                      {"saturation_rad_s", saturation_rad_s}};
  if (arma) {
    j["arma"] = {{"p", arma->p},
                 {"q", arma->q},
                 {"ar", arma->ar},
                 {"ma", arma->ma},
                 {"sigma2", arma->sigma2}};
  }
  return j;
}

double AdcParams::Quantise(double v) const { return AdcQuantiser(*this)(v); }

nlohmann::json AdcParams::ToJson() const {
  return {{"bits", bits}, {"min_v", min_v}, {"max_v", max_v}, {"lsb_v", lsb_v()}};
}

AccelSensorParams DrawAccelSensor(SimRng& rng) {
  // scenarios.md: bias 1.355 ± 0.02 V; S diagonal −0.145 V/g ± 1.5 %, off-diagonal
  // ± 0.0004 V/g; out-of-plane ≈ 1 % of S (drawn 0.5–1.5 % with a random sign).
  AccelSensorParams p;
  p.bias_v = Vec2(rng.Uniform(1.335, 1.375), rng.Uniform(1.335, 1.375));
  const double sxx = -0.145 * (1.0 + rng.Uniform(-0.015, 0.015));
  const double syy = -0.145 * (1.0 + rng.Uniform(-0.015, 0.015));
  const double sxy = rng.Uniform(-0.0004, 0.0004);
  p.sensitivity_v_per_g << sxx, sxy, sxy, syy;
  p.out_of_plane_v_per_g = Vec2(rng.Sign() * rng.Uniform(0.005, 0.015) * std::abs(sxx),
                                rng.Sign() * rng.Uniform(0.005, 0.015) * std::abs(syy));
  return p;
}

GyroSensorParams DrawGyroSensor(SimRng& rng) {
  // scenarios.md: s = 1.4324 V/(rad/s) ± 2 %, offset 2.5 ± 0.15 V, periodic 2.5 ± 0.05 Hz of
  // ≈ 0.05 °/s (drawn 0.04–0.06), drift 3–6 mV/h of either sign, and a temperature
  // coefficient of 1–2 mV/°C (the "slow wave").
  GyroSensorParams p;
  p.sensitivity_v_per_rad_s = 1.4324 * (1.0 + rng.Uniform(-0.02, 0.02));
  p.offset_v = rng.Uniform(2.35, 2.65);
  p.periodic_hz = rng.Uniform(2.45, 2.55);
  p.periodic_amplitude_rad_s = rng.Uniform(0.04, 0.06) * kDegToRad;
  p.periodic_phase_rad = rng.Uniform(0.0, 2.0 * std::numbers::pi);
  p.drift_v_per_s = rng.Sign() * rng.Uniform(3e-3, 6e-3) / 3600.0;
  p.temp_coeff_v_per_c = rng.Sign() * rng.Uniform(1e-3, 2e-3);
  return p;
}

TemperatureParams DrawTemperature(SimRng& rng) {
  TemperatureParams t;
  t.mean_c = rng.Uniform(22.0, 28.0);
  t.amplitude_c = rng.Uniform(0.5, 1.5);
  t.period_s = rng.Uniform(1200.0, 3000.0);
  t.phase_rad = rng.Uniform(0.0, 2.0 * std::numbers::pi);
  return t;
}

void OnePoleFilter::Configure(double cutoff_hz, double dt_s, bool enabled) {
  enabled_ = enabled;
  const double tau = 1.0 / (2.0 * std::numbers::pi * cutoff_hz);
  phi_ = std::exp(-dt_s / tau);
  // tau y' = x − y with x linear over the step:
  // y_n = φ y_{n−1} + (1−φ) x_{n−1} + (x_n − x_{n−1}) (1 − (tau/dt)(1 − φ)).
  b0_ = 1.0 - (tau / dt_s) * (1.0 - phi_);
  b1_ = 1.0 - phi_ - b0_;
}

void OnePoleNoise::Configure(double density_per_rt_hz, double cutoff_hz, double dt_s,
                             bool filtered) {
  if (filtered) {
    phi_ = std::exp(-2.0 * std::numbers::pi * cutoff_hz * dt_s);
    rms_ = density_per_rt_hz * std::sqrt(std::numbers::pi * cutoff_hz / 2.0);
    innovation_sd_ = rms_ * std::sqrt(1.0 - phi_ * phi_);
  } else {
    phi_ = 0.0;
    rms_ = density_per_rt_hz * std::sqrt(0.5 / dt_s);
    innovation_sd_ = rms_;
  }
  n_ = 0.0;
}

void ArmaNoise::Configure(const ArmaModel& model) {
  ar_ = model.ar;
  ma_ = model.ma;
  x_hist_.assign(ar_.size(), 0.0);
  e_hist_.assign(ma_.size(), 0.0);
  sd_ = std::sqrt(std::max(model.sigma2, 0.0));
}

void ArmaNoise::Reset(SimRng& rng) {
  std::fill(x_hist_.begin(), x_hist_.end(), 0.0);
  std::fill(e_hist_.begin(), e_hist_.end(), 0.0);
  for (int i = 0; i < kArmaBurnIn; ++i) Step(rng);
}

double ArmaNoise::Step(SimRng& rng) {
  const double e = sd_ * rng.Gaussian();
  double x = e;
  for (std::size_t i = 0; i < ar_.size(); ++i) x += ar_[i] * x_hist_[i];
  for (std::size_t j = 0; j < ma_.size(); ++j) x += ma_[j] * e_hist_[j];
  // Shift the short histories (p, q <= a handful): newest first.
  for (std::size_t i = x_hist_.size(); i-- > 1;) x_hist_[i] = x_hist_[i - 1];
  if (!x_hist_.empty()) x_hist_[0] = x;
  for (std::size_t j = e_hist_.size(); j-- > 1;) e_hist_[j] = e_hist_[j - 1];
  if (!e_hist_.empty()) e_hist_[0] = e;
  return x;
}

void AccelChannel::Configure(const AccelSensorParams& params, const Imperfections& imp, double dt_s,
                             double gravity_mps2) {
  bias_ = params.bias_v;
  sensitivity_ = params.sensitivity_v_per_g;
  c_ = params.out_of_plane_v_per_g;
  inv_g_ = 1.0 / gravity_mps2;
  range_g_ = params.range_g;
  noise_ = imp.noise && params.noise_density_g_per_rt_hz > 0.0;
  saturation_ = imp.saturation;
  out_of_plane_ = imp.out_of_plane;
  for (auto& f : filter_) f.Configure(params.cutoff_hz, dt_s, imp.filters);
  for (auto& n : noise_gen_) {
    n.Configure(params.noise_density_g_per_rt_hz * imp.noise_scale, params.cutoff_hz, dt_s,
                imp.filters);
  }
}

void AccelChannel::Reset(const Vec2& f_mps2, double fz_mps2, SimRng& rng) {
  const Vec2 a = Clip(f_mps2 * inv_g_);
  filter_[0].Reset(a.x());
  filter_[1].Reset(a.y());
  filter_[2].Reset(fz_mps2 * inv_g_);
  if (noise_) {
    for (auto& n : noise_gen_) n.Reset(rng);
  }
}

void GyroChannel::Configure(const GyroSensorParams& params, const TemperatureParams& temperature,
                            const Imperfections& imp, double dt_s) {
  offset_ = params.offset_v;
  sensitivity_ = params.sensitivity_v_per_rad_s;
  drift_ = imp.drift;
  drift_v_per_s_ = params.drift_v_per_s;
  temp_coeff_ = params.temp_coeff_v_per_c;
  temperature_ = temperature;
  periodic_ = imp.periodic && params.periodic_amplitude_rad_s > 0.0;
  periodic_amplitude_ = params.periodic_amplitude_rad_s * imp.noise_scale;
  periodic_wave_.Configure(2.0 * std::numbers::pi * params.periodic_hz, params.periodic_phase_rad,
                           dt_s);
  // temp_coeff (T(t) − mean) with T = mean + amplitude sin(2 pi t / period + phase).
  temp_offset_amplitude_ = params.temp_coeff_v_per_c * temperature.amplitude_c;
  temperature_wave_.Configure(2.0 * std::numbers::pi / temperature.period_s, temperature.phase_rad,
                              dt_s);
  saturation_ = imp.saturation;
  saturation_rad_s_ = params.saturation_rad_s;
  noise_ = imp.noise && params.noise_density_rad_s_per_rt_hz > 0.0;
  arma_ = params.arma.has_value();
  filter_.Configure(params.cutoff_hz, dt_s, imp.filters);
  noise_gen_.Configure(params.noise_density_rad_s_per_rt_hz * imp.noise_scale, params.cutoff_hz,
                       dt_s, imp.filters);
  if (arma_) arma_gen_.Configure(*params.arma);
}

void GyroChannel::Reset(double omega_rad_s, SimRng& rng) {
  filter_.Reset(omega_rad_s);
  periodic_wave_.Reset();
  temperature_wave_.Reset();
  if (arma_) {
    arma_gen_.Reset(rng);
  } else if (noise_) {
    noise_gen_.Reset(rng);
  }
}

}  // namespace accelpos::sim
