#include "core/common/calibration.h"

namespace accelpos {

Calibration Calibration::IdentitySi(int accel_count, double gravity_mps2) {
  Calibration c;
  c.raw_units = RawUnits::kSi;
  c.gravity_mps2 = gravity_mps2;
  c.gyro = GyroCalibration{};
  c.gyro->offset = 0.0;
  c.gyro->sensitivity_per_rad_s = 1.0;
  for (int k = 0; k < accel_count && k < kMaxAccelerometers; ++k) {
    AccelCalibration a;
    a.bias.setZero();
    a.sensitivity_per_g = gravity_mps2 * Mat2::Identity();
    c.accelerometers[k] = a;
  }
  return c;
}

}  // namespace accelpos
