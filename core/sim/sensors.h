#pragma once
// Datasheet-like sensor models for the simulator (scenarios.md "Sensors"): ADXL320-like
// dual-axis accelerometers, an ADXRS614-like gyro, a 14-bit ±10 V ADC. Each channel is a
// small state machine whose Step() does no allocation.
//
// Noise amplitudes. A white density D (unit/√Hz, one-sided) through an analogue one-pole
// low-pass at fc has the variance D²·∫|H(f)|² df = D²·(π fc / 2), i.e. rms = D·sqrt(π fc/2)
// (250 µg/√Hz at 50 Hz: 2.22 mg; 0.04 °/s/√Hz at 80 Hz: 0.448 °/s). The filtered noise is
// generated as the exact discretisation of that process (an Ornstein–Uhlenbeck process,
// n_k = φ n_{k−1} + σ·sqrt(1−φ²)·e_k with φ = exp(−2π fc dt) and σ the rms above), so its rms
// and its correlation are those of the analogue signal sampled at any rate. With the filters
// switched off the white noise is band-limited by sampling: rms = D·sqrt(fs/2).
// The signal goes through the same pole, discretised exactly for an input that is linear
// between samples (first-order hold), so its delay is the analogue 1/(2π fc) at low frequency.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <optional>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/calibration.h"
#include "core/common/eigen_types.h"
#include "core/sim/rng.h"

namespace accelpos::sim {

inline constexpr double kDegToRad = 0.017453292519943295;

// Which imperfections are on. Ideal(): all off (the 1e-9 physics tests).
struct Imperfections {
  bool noise = true;                 // white noise of every channel
  bool filters = true;               // the sensors' one-pole low-passes
  bool adc = true;                   // quantisation and ±10 V clipping
  bool drift = true;                 // gyro offset drift and temperature wave
  bool periodic = true;              // the gyro's 2.5 Hz error
  bool saturation = true;            // accelerometer ±5 g, gyro ±75 °/s
  bool out_of_plane = true;          // accelerometer z cross sensitivity
  bool encoder_quantisation = true;  // encoder rounded to 2π/1024
  double noise_scale = 1.0;          // multiplies white noise and periodic error (`noisy`: 3)

  static Imperfections Ideal();
  nlohmann::json ToJson() const;
};

struct AccelSensorParams {
  Vec2 bias_v = Vec2::Constant(1.355);
  Mat2 sensitivity_v_per_g = -0.145 * Mat2::Identity();  // symmetric
  Vec2 out_of_plane_v_per_g = Vec2::Zero();              // raw += c * (f_z / g)
  double noise_density_g_per_rt_hz = 250e-6;
  double cutoff_hz = 50.0;
  double range_g = 5.0;
  nlohmann::json ToJson() const;
};

struct TemperatureParams {
  double mean_c = 25.0;
  double amplitude_c = 1.0;
  double period_s = 1800.0;
  double phase_rad = 0.0;
  double At(double t_s) const;
  nlohmann::json ToJson() const;
};

struct GyroSensorParams {
  double offset_v = 2.5;
  double sensitivity_v_per_rad_s = 1.4324;  // 25 mV/(°/s)
  double cutoff_hz = 80.0;
  double noise_density_rad_s_per_rt_hz = 0.04 * kDegToRad;
  double periodic_hz = 2.5;
  double periodic_amplitude_rad_s = 0.05 * kDegToRad;
  double periodic_phase_rad = 0.0;
  double drift_v_per_s = 0.0;       // linear offset drift
  double temp_coeff_v_per_c = 0.0;  // offset change per °C away from the mean temperature
  double saturation_rad_s = 75.0 * kDegToRad;
  // Coloured noise (statsmodels sign convention, sigma2 in (rad/s)²); when set it replaces
  // the white noise and is added to the rate after the low-pass.
  std::optional<ArmaModel> arma;
  nlohmann::json ToJson() const;
};

struct AdcParams {
  int bits = 14;
  double min_v = -10.0;
  double max_v = 10.0;
  double lsb_v() const { return (max_v - min_v) / static_cast<double>(1LL << bits); }
  // Rounds to the nearest code (a multiple of the LSB) and clips to the code range.
  double Quantise(double v) const;
  nlohmann::json ToJson() const;
};

// AdcParams::Quantise with the constants precomputed (the per-sample form).
class AdcQuantiser {
 public:
  explicit AdcQuantiser(const AdcParams& adc = {})
      : lsb_(adc.lsb_v()),
        inv_lsb_(1.0 / lsb_),
        lo_(std::ceil(adc.min_v / lsb_)),
        hi_(std::floor(adc.max_v / lsb_) - 1.0) {}
  double operator()(double v) const {
    // Clamping to the integer code range first gives the same result as rounding first.
    // Adding and subtracting 1.5·2^52 rounds to the nearest integer (ties to even, the
    // default IEEE mode, exactly as std::nearbyint) without a libm call; |x| <= 2^13 here.
    constexpr double kRound = 0x1.8p52;
    const double x = std::clamp(v * inv_lsb_, lo_, hi_);
    return ((x + kRound) - kRound) * lsb_;
  }

 private:
  double lsb_, inv_lsb_, lo_, hi_;
};

// sin(w t_n + phase) at t_n = n dt, n = 0, 1, ..., by rotating a unit phasor (one complex
// multiply per sample instead of a sin call). Re-anchored exactly every kReanchor samples,
// so rounding cannot accumulate beyond ~kReanchor ulps (~1e-12).
class SinePhasor {
 public:
  void Configure(double w_rad_s, double phase_rad, double dt_s) {
    w_ = w_rad_s;
    phase_ = phase_rad;
    dt_ = dt_s;
    rc_ = std::cos(w_ * dt_);
    rs_ = std::sin(w_ * dt_);
    Reset();
  }
  void Reset() {
    n_ = 0;
    Anchor();
  }
  double Next() {
    const double out = s_;
    if (++n_ % kReanchor == 0) {
      Anchor();
    } else {
      const double c = c_ * rc_ - s_ * rs_;
      s_ = s_ * rc_ + c_ * rs_;
      c_ = c;
    }
    return out;
  }

 private:
  static constexpr std::int64_t kReanchor = 4096;
  void Anchor() {
    const double a = w_ * static_cast<double>(n_) * dt_ + phase_;
    c_ = std::cos(a);
    s_ = std::sin(a);
  }
  double w_ = 0.0, phase_ = 0.0, dt_ = 1.0, rc_ = 1.0, rs_ = 0.0, c_ = 1.0, s_ = 0.0;
  std::int64_t n_ = 0;
};

// Draws within scenarios.md's ranges.
AccelSensorParams DrawAccelSensor(SimRng& rng);
GyroSensorParams DrawGyroSensor(SimRng& rng);
TemperatureParams DrawTemperature(SimRng& rng);

// One-pole low-pass, exact for an input linear between samples. Disabled: pass-through.
class OnePoleFilter {
 public:
  void Configure(double cutoff_hz, double dt_s, bool enabled);
  void Reset(double x) {
    y_ = x;
    x_prev_ = x;
  }
  double Step(double x) {
    if (!enabled_) return x;
    y_ = phi_ * y_ + b0_ * x + b1_ * x_prev_;
    x_prev_ = x;
    return y_;
  }

 private:
  bool enabled_ = false;
  double phi_ = 0.0, b0_ = 1.0, b1_ = 0.0;
  double y_ = 0.0, x_prev_ = 0.0;
};

// White noise of density D through the one-pole (see the file comment), or plain sampled
// white noise when filtered is false. Reset draws the stationary state.
class OnePoleNoise {
 public:
  void Configure(double density_per_rt_hz, double cutoff_hz, double dt_s, bool filtered);
  void Reset(SimRng& rng) { n_ = rms_ * rng.Gaussian(); }
  double Step(SimRng& rng) {
    n_ = phi_ * n_ + innovation_sd_ * rng.Gaussian();
    return n_;
  }
  double rms() const { return rms_; }

 private:
  double phi_ = 0.0, innovation_sd_ = 0.0, rms_ = 0.0, n_ = 0.0;
};

// x_n = Σ a_i x_{n−i} + e_n + Σ b_j e_{n−j}, e ~ N(0, sigma2). Reset runs a burn-in.
class ArmaNoise {
 public:
  void Configure(const ArmaModel& model);
  void Reset(SimRng& rng);
  double Step(SimRng& rng);

 private:
  std::vector<double> ar_, ma_;
  std::vector<double> x_hist_, e_hist_;  // newest first; sized once by Configure
  double sd_ = 0.0;
};

// Accelerometer: f (m/s², sensor axes, in-plane) and f_z → volts before the ADC.
class AccelChannel {
 public:
  void Configure(const AccelSensorParams& params, const Imperfections& imp, double dt_s,
                 double gravity_mps2);
  void Reset(const Vec2& f_mps2, double fz_mps2, SimRng& rng);
  Vec2 Step(const Vec2& f_mps2, double fz_mps2, SimRng& rng) {
    Vec2 a = Clip(f_mps2 * inv_g_);
    const double ax = filter_[0].Step(a.x()), ay = filter_[1].Step(a.y());
    const double az = out_of_plane_ ? filter_[2].Step(fz_mps2 * inv_g_) : 0.0;
    a = Vec2(ax, ay);
    if (noise_) a += Vec2(noise_gen_[0].Step(rng), noise_gen_[1].Step(rng));
    return bias_ + sensitivity_ * a + c_ * az;
  }

 private:
  Vec2 Clip(const Vec2& a_g) const {
    if (!saturation_) return a_g;
    return a_g.cwiseMax(-range_g_).cwiseMin(range_g_);
  }
  Vec2 bias_ = Vec2::Zero(), c_ = Vec2::Zero();
  Mat2 sensitivity_ = Mat2::Identity();
  double inv_g_ = 1.0, range_g_ = 5.0;
  bool noise_ = false, saturation_ = false, out_of_plane_ = false;
  OnePoleFilter filter_[3];
  OnePoleNoise noise_gen_[2];
};

// Gyro: omega (rad/s) → volts before the ADC. Step() must be called at consecutive samples
// t_n = n dt after Reset() (the periodic error and the temperature wave are phasors).
class GyroChannel {
 public:
  void Configure(const GyroSensorParams& params, const TemperatureParams& temperature,
                 const Imperfections& imp, double dt_s);
  void Reset(double omega_rad_s, SimRng& rng);
  double Step(double omega_rad_s, double t_s, SimRng& rng) {
    double rate = filter_.Step(omega_rad_s);
    if (arma_) {
      rate += arma_gen_.Step(rng);
    } else if (noise_) {
      rate += noise_gen_.Step(rng);
    }
    if (periodic_) rate += periodic_amplitude_ * periodic_wave_.Next();
    if (saturation_) rate = std::clamp(rate, -saturation_rad_s_, saturation_rad_s_);
    double offset = offset_;
    if (drift_) offset += drift_v_per_s_ * t_s + temp_offset_amplitude_ * temperature_wave_.Next();
    return offset + sensitivity_ * rate;
  }
  // The actual offset (V) at t, drift and temperature included.
  double OffsetAt(double t_s) const {
    if (!drift_) return offset_;
    return offset_ + drift_v_per_s_ * t_s +
           temp_coeff_ * (temperature_.At(t_s) - temperature_.mean_c);
  }

 private:
  double offset_ = 0.0, sensitivity_ = 1.0, drift_v_per_s_ = 0.0, temp_coeff_ = 0.0;
  double periodic_amplitude_ = 0.0, temp_offset_amplitude_ = 0.0;
  SinePhasor periodic_wave_, temperature_wave_;
  double saturation_rad_s_ = 0.0;
  bool noise_ = false, periodic_ = false, saturation_ = false, drift_ = false, arma_ = false;
  TemperatureParams temperature_;
  OnePoleFilter filter_;
  OnePoleNoise noise_gen_;
  ArmaNoise arma_gen_;
};

}  // namespace accelpos::sim
