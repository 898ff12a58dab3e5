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
  // Angle random walk of the recorded (point-sampled one-pole, AR(1)) white noise:
  // N² = σ²τ0(1+φ)/(1−φ), σ² = D²π f_c/2, φ = exp(−2π f_c τ0) (8 % above the analogue D²/2,
  // see tests/core/noise/allan_band_limit_test.cc). The NNLS fit models the band limit and the
  // 2.5 Hz term; over 10 development seeds N/N_true − 1 had sd 0.42 % (|max| 0.65 %): 2 % is
  // ≈ 4.5 sd. (The plain five-term fit read 20–35 % low here; this test allowed 25 %.)
  constexpr double kArwRelativeTolerance = 0.02;
  const nlohmann::json& g = sim.truth.at("gyro");
  const double d = g.at("noise_density_rad_s_per_rt_hz").get<double>();
  const double fc = g.at("cutoff_hz").get<double>();
  const double tau0 = 1.0 / 500.0;
  const double phi = std::exp(-2.0 * M_PI * fc * tau0);
  const double truth_n = std::sqrt(d * d * M_PI * fc / 2.0 * tau0 * (1.0 + phi) / (1.0 - phi));
  ASSERT_TRUE(m.allan.contains("angle_random_walk_n_rad_per_sqrt_s")) << m.allan.dump();
  EXPECT_NEAR(m.allan.at("angle_random_walk_n_rad_per_sqrt_s").get<double>(), truth_n,
              kArwRelativeTolerance * truth_n);
  // The fitted band limit is the simulator's one-pole (1σ ≈ 1 Hz; 5 Hz > 4σ).
  constexpr double kCornerTolerance_hz = 5.0;
  ASSERT_TRUE(m.allan.contains("white_noise_corner_hz")) << m.allan.dump();
  EXPECT_NEAR(m.allan.at("white_noise_corner_hz").get<double>(), fc, kCornerTolerance_hz);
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
