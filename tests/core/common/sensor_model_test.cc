#include "core/common/sensor_model.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

namespace accelpos {
namespace {

// Round-trip conversions are exact up to a few ulps of the raw values (~1e-16 relative).
constexpr double kRoundTripTolerance = 1e-12;

Calibration ExampleCalibration() {
  // The formats.md example calibration.
  Calibration c;
  c.raw_units = RawUnits::kVolts;
  c.gyro = GyroCalibration{};
  c.gyro->offset = 2.40733;
  c.gyro->sensitivity_per_rad_s = 1.4324;
  AccelCalibration a1;
  a1.bias = Vec2(1.3582, 1.3477);
  a1.sensitivity_per_g << -0.143378, -0.000160, -0.000160, -0.145368;
  AccelCalibration a2;
  a2.bias = Vec2(1.3594, 1.3550);
  a2.sensitivity_per_g << -0.145674, 0.000316, 0.000316, -0.144904;
  a2.delta_rad = 0.0132;
  c.accelerometers[0] = a1;
  c.accelerometers[1] = a2;
  return c;
}

ChannelSet TwoAccelsAndGyro() {
  ChannelSet ch;
  ch.gyro = true;
  ch.accel[0] = ch.accel[1] = true;
  return ch;
}

TEST(SensorConverter, RoundTripsGyroAndAccelerometers) {
  const Calibration cal = ExampleCalibration();
  auto conv = SensorConverter::Create(cal, RawUnits::kVolts, TwoAccelsAndGyro());
  ASSERT_TRUE(conv.ok()) << conv.status().ToString();
  const double omega = 0.7, t = 12.0;
  EXPECT_NEAR(conv->OmegaRadPerS(GyroRawFromOmega(*cal.gyro, omega, t), t), omega,
              kRoundTripTolerance);
  const Vec2 f(1.2, 9.7);
  for (int k = 0; k < 2; ++k) {
    const Vec2 raw = AccelRawFromSpecificForce(*cal.accelerometers[k], f, cal.gravity_mps2);
    EXPECT_TRUE(conv->SpecificForceInSensor(k, raw).isApprox(f, kRoundTripTolerance));
  }
}

TEST(SensorConverter, StillLinkAtRestReadsOneGUpInA1Frame) {
  // formats.md's example first row: psi = 0, y axis up, each accelerometer reads ≈ +1 g on y.
  const Calibration cal = ExampleCalibration();
  auto conv = SensorConverter::Create(cal, RawUnits::kVolts, TwoAccelsAndGyro()).value();
  const Vec2 gravity_in_a1(0.0, cal.gravity_mps2);
  const Vec2 f_a2 = A1ToSensor(*cal.accelerometers[1], gravity_in_a1);
  const Vec2 raw_a2 = AccelRawFromSpecificForce(*cal.accelerometers[1], f_a2, cal.gravity_mps2);
  EXPECT_TRUE(conv.SpecificForceInA1(1, raw_a2).isApprox(gravity_in_a1, kRoundTripTolerance));
  // ... and the raw y reading is about -0.145 V from its bias.
  EXPECT_NEAR(raw_a2.y() - cal.accelerometers[1]->bias.y(), -0.1449, 2e-3);
}

TEST(SensorConverter, MirroredSensorIsAReflectionNotARotation) {
  AccelCalibration a;
  a.sensitivity_per_g = kStandardGravityMps2 * Mat2::Identity();
  a.delta_rad = 0.3;
  a.mirrored = true;
  const Mat2 m = SensorToA1Matrix(a.delta_rad, a.mirrored);
  EXPECT_NEAR(m.determinant(), -1.0, kRoundTripTolerance);
  const Vec2 v(0.4, -2.0);
  EXPECT_TRUE((m * A1ToSensor(a, v)).isApprox(v, kRoundTripTolerance));
}

TEST(SensorConverter, RefusesMissingComponentsAndUnitMismatch) {
  Calibration cal = ExampleCalibration();
  ChannelSet ch = TwoAccelsAndGyro();
  ch.accel[2] = true;
  auto missing = SensorConverter::Create(cal, RawUnits::kVolts, ch);
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().message(), "calibration has no accelerometers.a3");
  auto units = SensorConverter::Create(cal, RawUnits::kSi, TwoAccelsAndGyro());
  ASSERT_FALSE(units.ok());
  EXPECT_EQ(units.status().code(), StatusCode::kFailedPrecondition);
  cal.gyro->sensitivity_per_rad_s = 0.0;
  EXPECT_FALSE(SensorConverter::Create(cal, RawUnits::kVolts, TwoAccelsAndGyro()).ok());
}

TEST(SensorConverter, IdentitySiLeavesValuesUnchanged) {
  const Calibration cal = Calibration::IdentitySi(2);
  auto conv = SensorConverter::Create(cal, RawUnits::kSi, TwoAccelsAndGyro()).value();
  EXPECT_DOUBLE_EQ(conv.OmegaRadPerS(0.25, 3.0), 0.25);
  const Vec2 f(-3.0, 9.0);
  EXPECT_TRUE(conv.SpecificForceInSensor(1, f).isApprox(f, kRoundTripTolerance));
}

}  // namespace
}  // namespace accelpos
