#pragma once
// Raw <-> physical conversion with a Calibration (formats.md sensor models) and the frame
// change from an accelerometer's axes into a1's axes (positioning-math.md §1, §2).
// Built once per calibration; per-sample calls do no allocation (S^-1 is precomputed).

#include <array>

#include "core/common/calibration.h"
#include "core/common/eigen_types.h"
#include "core/common/recording.h"
#include "core/common/status.h"

namespace accelpos {

class SensorConverter {
 public:
  // Checks that the calibration covers the channels (gyro and every accelerometer present)
  // and that its raw_units match the recording's; an SI recording without a calibration
  // uses Calibration::IdentitySi. The error names the missing component.
  static Result<SensorConverter> Create(const Calibration& calibration, RawUnits recording_units,
                                        const ChannelSet& channels);

  // Gyro raw -> omega (rad/s): (raw - offset - drift * t) / sensitivity.
  double OmegaRadPerS(double raw, double t_s) const {
    return (raw - gyro_offset_ - gyro_drift_per_s_ * t_s) * inv_gyro_sensitivity_;
  }
  // Its inverse: the raw reading of the rate omega at t.
  double RawGyroFromOmega(double omega_rad_s, double t_s) const {
    return omega_rad_s / inv_gyro_sensitivity_ + gyro_offset_ + gyro_drift_per_s_ * t_s;
  }
  // Accelerometer k raw -> specific force in its own axes (m/s²): g * S^-1 (raw - bias).
  Vec2 SpecificForceInSensor(int k, const Vec2& raw) const {
    return g_inv_s_[k] * (raw - bias_[k]);
  }
  // Accelerometer k raw -> specific force in a1's axes (m/s²): R(delta) M^mirrored f_k.
  Vec2 SpecificForceInA1(int k, const Vec2& raw) const {
    return sensor_to_a1_[k] * SpecificForceInSensor(k, raw);
  }
  // Its inverse: the raw reading of accelerometer k for a specific force in a1's axes.
  Vec2 RawFromSpecificForceInA1(int k, const Vec2& f_in_a1_mps2) const {
    // sensor_to_a1_ is a rotation, or a rotation and a mirror: orthogonal.
    return g_inv_s_[k].inverse() * (sensor_to_a1_[k].transpose() * f_in_a1_mps2) + bias_[k];
  }
  // The 2x2 map from sensor k's axes into a1's axes.
  const Mat2& SensorToA1(int k) const { return sensor_to_a1_[k]; }
  double gravity_mps2() const { return gravity_mps2_; }

 private:
  SensorConverter() = default;
  double gyro_offset_ = 0.0;
  double gyro_drift_per_s_ = 0.0;
  double inv_gyro_sensitivity_ = 1.0;
  double gravity_mps2_ = kStandardGravityMps2;
  std::array<Vec2, kMaxAccelerometers> bias_{};
  std::array<Mat2, kMaxAccelerometers> g_inv_s_{};
  std::array<Mat2, kMaxAccelerometers> sensor_to_a1_{};
};

// The inverse models, used by the simulator: physical -> raw.
double GyroRawFromOmega(const GyroCalibration& gyro, double omega_rad_s, double t_s);
Vec2 AccelRawFromSpecificForce(const AccelCalibration& accel, const Vec2& f_in_sensor_mps2,
                               double gravity_mps2);
// a1-frame vector -> sensor k's axes: M^mirrored R(-delta) v (positioning-math.md §1).
Vec2 A1ToSensor(const AccelCalibration& accel, const Vec2& v_in_a1);
Mat2 SensorToA1Matrix(double delta_rad, bool mirrored);

}  // namespace accelpos
