// `calib compute noise-model` (gyro.noise_model) on the simulator's static gyro recording.
#include <cmath>
#include <string>

#include <gtest/gtest.h>

#include "core/calibration/compute.h"
#include "core/sim/simulator.h"

namespace accelpos::calibration {
namespace {

sim::SimulationOutput GyroStatic(double duration_s) {
  sim::ScenarioOptions o;
  o.name = "gyro_static";
  o.seed = 2;
  o.duration_s = duration_s;
  auto out = sim::Simulate(o);
  EXPECT_TRUE(out.ok()) << out.status().message();
  return std::move(out).value();
}

TEST(NoiseModelCompute, FindsTheNotchTheWhiteNoiseAndAnArmaModel) {
  const auto sim = GyroStatic(300.0);
  auto out = ComputeCalibrationComponent(CalibrationKind::kNoiseModel, sim.recording,
                                         sim.true_calibration, ComputeOptions{});
  ASSERT_TRUE(out.ok()) << out.status().message();
  ASSERT_TRUE(out->calibration.gyro->noise_model.has_value());
  const GyroNoiseModel& m = *out->calibration.gyro->noise_model;
  // The simulator's periodic gyro error is at 2.5 Hz (scenarios.md); Welch with 16384-sample
  // segments at 500 Hz resolves 0.03 Hz and the peak is interpolated: 0.05 Hz is ≈ 2 bins.
  constexpr double kNotchTolerance_hz = 0.05;
  ASSERT_TRUE(m.notch_hz.has_value());
  EXPECT_NEAR(*m.notch_hz, 2.5, kNotchTolerance_hz);
  // Angle random walk: the simulated density 0.04 °/s/√Hz (one-sided) gives N = D/√2 in the
  // IEEE model. The joint NNLS fit is known to read it ≈ 16 % low on this recording (the
  // 2.5 Hz term leaks into the short-τ points; gyro signal issue note), so 25 % here.
  constexpr double kArwRelativeTolerance = 0.25;
  const double truth_n = 0.04 * M_PI / 180.0 / std::sqrt(2.0);
  ASSERT_TRUE(m.allan.contains("angle_random_walk_n_rad_per_sqrt_s")) << m.allan.dump();
  EXPECT_NEAR(m.allan.at("angle_random_walk_n_rad_per_sqrt_s").get<double>(), truth_n,
              kArwRelativeTolerance * truth_n);
  ASSERT_TRUE(m.arma.has_value());
  EXPECT_GE(m.arma->p, 1);
  EXPECT_GT(m.arma->sigma2, 0.0);
  EXPECT_EQ(static_cast<int>(m.arma->ar.size()), m.arma->p);
  ASSERT_TRUE(m.provenance.has_value());
  EXPECT_GT(m.provenance->samples, 100000);
  // The Allan curve travels in the report (CalibrationService.Compute returns it for plots).
  ASSERT_TRUE(out->report.contains("allan"));
  EXPECT_GT(out->report.at("allan").size(), 5u);
}

TEST(NoiseModelCompute, RefusesAShortStaticPeriod) {
  const auto sim = GyroStatic(30.0);
  auto out = ComputeCalibrationComponent(CalibrationKind::kNoiseModel, sim.recording,
                                         sim.true_calibration, ComputeOptions{});
  ASSERT_FALSE(out.ok());
  EXPECT_EQ(out.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(out.status().message().find("60 s"), std::string::npos) << out.status().message();
}

}  // namespace
}  // namespace accelpos::calibration
