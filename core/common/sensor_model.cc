#include "core/common/sensor_model.h"

#include <cmath>
#include <string>

#include <Eigen/LU>

namespace accelpos {

Mat2 SensorToA1Matrix(double delta_rad, bool mirrored) {
  Mat2 m = Mat2::Identity();
  if (mirrored) m(1, 1) = -1.0;
  return Rotation2(delta_rad) * m;
}

Result<SensorConverter> SensorConverter::Create(const Calibration& calibration_in,
                                                RawUnits recording_units,
                                                const ChannelSet& channels) {
  if (calibration_in.raw_units != recording_units) {
    return FailedPrecondition(std::string("calibration raw_units is '") +
                              RawUnitsName(calibration_in.raw_units) +
                              "' but the recording is in '" + RawUnitsName(recording_units) + "'");
  }
  const Calibration& c = calibration_in;
  SensorConverter conv;
  if (!(c.gravity_mps2 > 0.0) || !std::isfinite(c.gravity_mps2)) {
    return InvalidArgument("calibration gravity_mps2 must be a positive finite number");
  }
  conv.gravity_mps2_ = c.gravity_mps2;
  if (channels.gyro) {
    if (!c.gyro) return FailedPrecondition("calibration has no gyro component");
    if (c.gyro->sensitivity_per_rad_s == 0.0 || !std::isfinite(c.gyro->sensitivity_per_rad_s)) {
      return InvalidArgument("calibration gyro.sensitivity_per_rad_s must be finite and non-zero");
    }
    conv.gyro_offset_ = c.gyro->offset;
    conv.gyro_drift_per_s_ = c.gyro->offset_drift_per_s;
    conv.inv_gyro_sensitivity_ = 1.0 / c.gyro->sensitivity_per_rad_s;
  }
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    conv.bias_[k].setZero();
    conv.g_inv_s_[k].setIdentity();
    conv.sensor_to_a1_[k].setIdentity();
    if (!channels.accel[k]) continue;
    if (!c.accelerometers[k]) {
      return FailedPrecondition("calibration has no accelerometers." + AccelName(k));
    }
    const AccelCalibration& a = *c.accelerometers[k];
    const double det = a.sensitivity_per_g.determinant();
    if (!(std::abs(det) > 0.0) || !std::isfinite(det)) {
      return InvalidArgument("calibration accelerometers." + AccelName(k) +
                             ".sensitivity_per_g is singular");
    }
    conv.bias_[k] = a.bias;
    conv.g_inv_s_[k] = c.gravity_mps2 * a.sensitivity_per_g.inverse();
    // a1 defines the body frame; its own alignment is ignored (formats.md: relative to a1).
    conv.sensor_to_a1_[k] = k == 0 ? Mat2::Identity() : SensorToA1Matrix(a.delta_rad, a.mirrored);
  }
  return conv;
}

double GyroRawFromOmega(const GyroCalibration& gyro, double omega_rad_s, double t_s) {
  return gyro.offset + gyro.offset_drift_per_s * t_s + gyro.sensitivity_per_rad_s * omega_rad_s;
}

Vec2 AccelRawFromSpecificForce(const AccelCalibration& accel, const Vec2& f_in_sensor_mps2,
                               double gravity_mps2) {
  return accel.bias + accel.sensitivity_per_g * (f_in_sensor_mps2 / gravity_mps2);
}

Vec2 A1ToSensor(const AccelCalibration& accel, const Vec2& v_in_a1) {
  // Inverse of SensorToA1Matrix: (R M)^-1 = M R(-delta).
  return SensorToA1Matrix(accel.delta_rad, accel.mirrored).inverse() * v_in_a1;
}

}  // namespace accelpos
