#include "core/calibration/integral_correction.h"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "tests/core/filter/filter_testing.h"

namespace accelpos::calibration {
namespace {

using filter::testing::RunScenario;

constexpr double kAdcStepV = 20.0 / 16384.0;  // 14-bit over ±10 V
// The calibration issue's target. Expected error: white noise of 1 mV/√Hz averaged over the
// ~3 × 2 rotations + half holds (≈ 40 s in all): σ ≈ 1 mV/√(2·40 s) ≈ 0.11 mV, plus the
// drift's curvature over the recording (< 0.05 mV): 0.5 mV is > 4σ.
constexpr double kOffsetRecoveryTolV = 0.5e-3;

IntegralCorrectionOptions OptionsFor(const sim::SimulationOutput& sim, double offset_error_v) {
  const GyroCalibration& g = *sim.true_calibration.gyro;
  IntegralCorrectionOptions o;
  o.static_detector.sample_rate_hz = sim.truth.at("rate_hz");
  o.static_detector.accel_adc_step = kAdcStepV;
  o.static_detector.gyro_adc_step = kAdcStepV;
  o.static_detector.gyro_mean_threshold = 8.3e-3;  // as static_detector_test.cc (5σ + 2.5 Hz)
  // The stored model is wrong by −offset_error: the correction must add it back.
  o.offset = g.offset - offset_error_v;
  o.offset_drift_per_s = g.offset_drift_per_s;
  o.sensitivity_per_rad_s = g.sensitivity_per_rad_s;
  return o;
}

TEST(IntegralCorrection, Eq35OnGivenSegments) {
  // V = O_true + rate; cw and ccw integrate to equal and opposite angles.
  const double o_true = 2.40733, o = 2.40338;
  std::vector<double> cw, ccw;
  for (int i = 0; i < 100; ++i) cw.push_back(o_true + 0.3 * std::sin(M_PI * i / 99.0));
  for (int i = 0; i < 50; ++i) ccw.push_back(o_true - 0.6 * std::sin(M_PI * i / 49.0));
  // Σ sin(πi/(n−1)) over n points: equal for 0.3·(n=100) and 0.6·(n=50) only approximately.
  double angle = 0.0;
  for (double v : cw) angle += v - o_true;
  for (double v : ccw) angle += v - o_true;
  const double expected = (o_true - o) + angle / 150.0;
  constexpr double kRoundingTol = 1e-12;
  EXPECT_NEAR(IntegralOffsetCorrection(cw, ccw, o), expected, kRoundingTol);
}

TEST(IntegralCorrection, SeedOffsetErrorRecoveredOnCwCcwPairs) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    for (double error_v : {3.95e-3, -2.5e-3, 10e-3}) {
      SCOPED_TRACE(testing::Message() << "seed " << seed << " error " << error_v);
      const auto sim = RunScenario("cw_ccw_pairs", seed, RawUnits::kVolts);
      auto r = ComputeIntegralCorrection(sim.recording.samples, sim.recording.header.channels,
                                         OptionsFor(sim, error_v));
      ASSERT_TRUE(r.ok()) << r.status().ToString();
      EXPECT_EQ(r->summary.pairs_accepted, 3);
      EXPECT_EQ(r->summary.rotations, 6);
      EXPECT_NEAR(r->d_offset, error_v, kOffsetRecoveryTolV);
      for (const auto& p : r->pairs) EXPECT_NEAR(p.d_offset, error_v, 2 * kOffsetRecoveryTolV);
      // The encoder angles match the scenario's commanded rotations (truth details).
      const auto& pairs = sim.truth.at("details").at("pairs");
      // Two 10-bit encoder steps (the means of two holds, each rounded to 2π/1024).
      constexpr double kEncoderAngleTol = 2.0 * 2.0 * M_PI / 1024.0;
      for (int k = 0; k < 6; ++k) {
        const double commanded = pairs.at(k / 2).at(k % 2).at("angle_rad");
        EXPECT_NEAR(r->rotations[k].encoder_angle_rad, commanded, kEncoderAngleTol);
        // Gyro angle with the true sensitivity: the commanded angle plus the injected offset
        // error integrated over the segment. Left: the angle random walk, 0.04 °/s/√Hz over
        // ≤ 20 s ≈ 0.003 rad, and the 2.5 Hz error (< 0.001 rad); 0.01 rad is 3σ.
        constexpr double kGyroAngleTolRad = 0.01;
        const auto& rot = r->rotations[k];
        const double offset_part = error_v * static_cast<double>(rot.samples) /
                                   (sim.true_calibration.gyro->sensitivity_per_rad_s *
                                    sim.truth.at("rate_hz").get<double>());
        EXPECT_NEAR(rot.gyro_angle_rad, commanded + offset_part, kGyroAngleTolRad);
      }
      const auto details = r->Details();
      EXPECT_EQ(details.at("pairs").size(), 3u);
      EXPECT_EQ(details.at("rotations").size(), 6u);
    }
  }
}

TEST(IntegralCorrection, RefusesPairWithUnequalEncoderAngles) {
  auto sim = RunScenario("cw_ccw_pairs", 1, RawUnits::kVolts);
  // Corrupt the encoder after the second pair's first rotation: its second rotation then
  // reads 0.1 rad too much (10 encoder steps).
  const auto& pairs = sim.truth.at("details").at("pairs");
  const double t_cut = pairs.at(1).at(1).at("t0_s");
  for (auto& s : sim.recording.samples) {
    if (s.t_s >= t_cut) s.encoder_rad += 0.1;
  }
  auto r = ComputeIntegralCorrection(sim.recording.samples, sim.recording.header.channels,
                                     OptionsFor(sim, 3.95e-3));
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  int refused_with_encoder_reason = 0;
  for (const auto& p : r->pairs) {
    if (!p.accepted && p.reason.find("encoder") != std::string::npos) ++refused_with_encoder_reason;
  }
  EXPECT_GE(refused_with_encoder_reason, 1);
  EXPECT_LT(r->summary.pairs_accepted, 3);
}

TEST(IntegralCorrection, NoPairIsFailedPrecondition) {
  const auto sim = RunScenario("gyro_static", 1, RawUnits::kVolts, 20.0);
  auto r = ComputeIntegralCorrection(sim.recording.samples, sim.recording.header.channels,
                                     OptionsFor(sim, 0.0));
  // gyro_static has no accelerometers in some configurations; either way no pair exists.
  ASSERT_FALSE(r.ok());
}

}  // namespace
}  // namespace accelpos::calibration
