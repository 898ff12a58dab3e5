// Gyro procedures on the simulator's calibration scenarios (known truth, several seeds) and
// on the real MPU-6050 + encoder sweep recording.
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>

#include <gtest/gtest.h>

#include "core/calibration/compute.h"
#include "core/calibration/gyro_offset.h"
#include "core/calibration/gyro_sensitivity.h"
#include "core/calibration/holds.h"
#include "core/io/recording_csv.h"
#include "core/sim/simulator.h"

namespace accelpos::calibration {
namespace {

sim::SimulationOutput RunScenario(const std::string& name, std::uint64_t seed,
                                  std::optional<double> duration_s = std::nullopt) {
  sim::ScenarioOptions o;
  o.name = name;
  o.seed = seed;
  o.duration_s = duration_s;
  auto out = sim::Simulate(o);
  EXPECT_TRUE(out.ok()) << out.status().message();
  return std::move(out).value();
}

// The target: the integral correction recovers the gyro offset within 0.5 mV.
constexpr double kIntegralCorrectionOffsetTolV = 0.5e-3;
// The target: 10 encoder moves give the sensitivity within 0.5 %.
constexpr double kMovesSensitivityTolRelative = 5e-3;

TEST(IntegralCorrection, RecoversOffsetWithinHalfMillivoltFromPerturbedStart) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    auto sim = RunScenario("cw_ccw_pairs", seed);
    ComputeOptions opt;
    opt.created_at = "2026-01-01T00:00:00Z";
    auto out = ComputeCalibrationComponent(CalibrationKind::kIntegralCorrection, sim.recording,
                                           sim.perturbed_calibration, opt);
    ASSERT_TRUE(out.ok()) << out.status().message();
    const double truth = sim.true_calibration.gyro->offset;
    const double start = sim.perturbed_calibration.gyro->offset;
    const double got = out->calibration.gyro->offset;
    EXPECT_NEAR(got, truth, kIntegralCorrectionOffsetTolV) << "seed " << seed;
    // The perturbed start is 2-4 mV off (scenarios.md), so the test can fail.
    EXPECT_GT(std::abs(start - truth), kIntegralCorrectionOffsetTolV);
    RecordProperty("error_mV_seed" + std::to_string(seed), std::to_string(1e3 * (got - truth)));
    std::printf("integral-correction seed %llu: error %.4f mV (start %.3f mV)\n",
                static_cast<unsigned long long>(seed), 1e3 * (got - truth), 1e3 * (start - truth));
    ASSERT_TRUE(out->calibration.gyro->offset_provenance);
    EXPECT_EQ(out->calibration.gyro->offset_provenance->method, "integral-correction");
  }
}

TEST(GyroSensitivity, TenEncoderMovesWithinHalfPercent) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    auto sim = RunScenario("encoder_moves", seed);
    ComputeOptions opt;
    auto out = ComputeCalibrationComponent(CalibrationKind::kGyroSensitivity, sim.recording,
                                           sim.perturbed_calibration, opt);
    ASSERT_TRUE(out.ok()) << out.status().message();
    const double truth = sim.true_calibration.gyro->sensitivity_per_rad_s;
    const double got = out->calibration.gyro->sensitivity_per_rad_s;
    EXPECT_NEAR(got / truth, 1.0, kMovesSensitivityTolRelative) << "seed " << seed;
    const auto& prov = *out->calibration.gyro->sensitivity_provenance;
    EXPECT_EQ(prov.method, "encoder-moves");
    int accepted = 0;
    for (const auto& m : prov.details["moves"]) accepted += m["accepted"].get<bool>() ? 1 : 0;
    EXPECT_EQ(accepted, 10) << "seed " << seed;
    std::printf("gyro-sensitivity seed %llu: error %.4f %%, spread ±%.3f %% over %d moves\n",
                static_cast<unsigned long long>(seed), 100.0 * (got / truth - 1.0), *prov.spread,
                accepted);
  }
}

// A move whose rate reaches the saturation level is refused with that reason (its integral
// would be short of the encoder's angle), the others still count; all moves saturated is a
// refusal, not a value.
TEST(GyroSensitivity, SaturatedMovesAreRefusedNamingTheReason) {
  auto sim = RunScenario("encoder_moves", 5);
  const double offset = sim.true_calibration.gyro->offset;
  // The largest |V − O| of the recording: a level just under it saturates at least that move;
  // a quarter of it saturates every move (all moves are faster than that at their peak).
  double peak = 0.0;
  for (const auto& s : sim.recording.samples) peak = std::max(peak, std::abs(s.gyro - offset));
  ComputeOptions opt;
  opt.gyro_saturation_raw = 0.999 * peak;
  auto some = ComputeCalibrationComponent(CalibrationKind::kGyroSensitivity, sim.recording,
                                          sim.perturbed_calibration, opt);
  ASSERT_TRUE(some.ok()) << some.status().message();
  int saturated = 0, accepted = 0;
  for (const auto& m : some->calibration.gyro->sensitivity_provenance->details["moves"]) {
    accepted += m["accepted"].get<bool>() ? 1 : 0;
    saturated += m.value("reason", "") == "saturated gyro" ? 1 : 0;
  }
  EXPECT_GE(saturated, 1);
  EXPECT_EQ(accepted + saturated, 10);
  // Every move saturated: the encoder-move estimator refuses, naming the reason; `calib
  // compute` then falls back to the sweep regression, which uses only the unsaturated windows
  // and says why the moves were not used.
  EncoderMovesOptions mo;
  mo.saturation_raw = 0.25 * peak;
  auto moves =
      EstimateGyroSensitivityFromMoves(sim.recording.samples, sim.recording.header.channels, mo);
  ASSERT_FALSE(moves.ok());
  EXPECT_NE(moves.status().message().find("saturated gyro"), std::string::npos)
      << moves.status().message();
  opt.gyro_saturation_raw = mo.saturation_raw;
  auto fallback = ComputeCalibrationComponent(CalibrationKind::kGyroSensitivity, sim.recording,
                                              sim.perturbed_calibration, opt);
  if (fallback.ok()) {
    const auto& prov = *fallback->calibration.gyro->sensitivity_provenance;
    EXPECT_NE(prov.method, "encoder-moves");
    EXPECT_NE(prov.details.dump().find("saturated gyro"), std::string::npos) << prov.details.dump();
  } else {
    EXPECT_NE(fallback.status().message().find("saturated gyro"), std::string::npos)
        << fallback.status().message();
  }
}

TEST(GyroSensitivity, RefusesRecordingWithoutRotation) {
  auto sim = RunScenario("encoder_moves", 4, 2.0);  // only the initial hold
  EncoderMovesOptions o;
  auto r =
      EstimateGyroSensitivityFromMoves(sim.recording.samples, sim.recording.header.channels, o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("static period"), std::string::npos) << r.status().message();
}

TEST(GyroOffset, StaticAverageAndAllanAdviceOnShortStaticRecording) {
  // 120 s of gyro_static at 500 Hz: the mean is the offset (Eq. 3-1) up to drift.
  sim::ScenarioOptions o;
  o.name = "gyro_static";
  o.seed = 5;
  o.duration_s = 120.0;
  auto sim = sim::Simulate(o);
  ASSERT_TRUE(sim.ok());
  GyroOffsetOptions go;
  auto r = EstimateGyroOffsetStatic(sim->recording.samples, sim->recording.header.channels, go);
  ASSERT_TRUE(r.ok()) << r.status().message();
  const double truth =
      sim->true_calibration.gyro->offset + sim->true_calibration.gyro->offset_drift_per_s * 60.0;
  // White noise 0.04 °/s/√Hz = 1.0 mV/√Hz at 25 mV/(°/s): over 120 s ≈ 0.09 mV; plus the
  // temperature wave and drift (≤ a few tenths of a mV in 2 min): 1 mV is ~3× that.
  constexpr double kStaticOffsetTolV = 1e-3;
  EXPECT_NEAR(r->offset, truth, kStaticOffsetTolV);
  ASSERT_EQ(r->advice.size(), go.advice_targets.size());
  // 1 mV needs well under a second of averaging; 0.1 mV several seconds or more.
  ASSERT_TRUE(r->advice[0].required_s);
  EXPECT_LT(*r->advice[0].required_s, 10.0);
  if (r->advice[2].required_s) {
    EXPECT_GT(*r->advice[2].required_s, *r->advice[0].required_s);
  }
}

TEST(GyroOffset, RefusesMovingRecordingAndTooShortOne) {
  auto sim = RunScenario("encoder_moves", 1);
  GyroOffsetOptions go;
  auto moving = EstimateGyroOffsetStatic(sim.recording.samples, sim.recording.header.channels, go);
  ASSERT_FALSE(moving.ok());
  EXPECT_NE(moving.status().message().find("static"), std::string::npos);
  std::vector<Sample> first(sim.recording.samples.begin(), sim.recording.samples.begin() + 1000);
  auto short_r = EstimateGyroOffsetStatic(first, sim.recording.header.channels, go);
  ASSERT_FALSE(short_r.ok());
  EXPECT_NE(short_r.status().message().find("too short"), std::string::npos);
}

TEST(GyroOffset, FreshOffsetsFollowTheTrueOffsetAcrossHolds) {
  auto sim = RunScenario("encoder_moves", 2);
  HoldOptions ho;
  ho.detector.accel_adc_step = ho.detector.gyro_adc_step = 20.0 / 16384.0;
  auto holds = FindHolds(sim.recording.samples, sim.recording.header.channels, ho);
  ASSERT_TRUE(holds.ok());
  EXPECT_EQ(holds->size(), 11u);  // initial hold + one after each of the 10 moves
  auto f = FreshOffsetsFromHolds(*holds);
  ASSERT_TRUE(f.ok());
  // A 3-5 s hold averages the gyro's 1 mV/√Hz to ~0.5 mV, the 2.5 Hz error (1.25 mV
  // amplitude) to < 0.1 mV, and the ADC step adds LSB/√12 = 0.35 mV: 2 mV is > 3 sigma.
  constexpr double kFreshOffsetTolV = 2e-3;
  const auto& g = *sim.true_calibration.gyro;
  for (std::size_t i = 0; i < f->t_s.size(); ++i) {
    EXPECT_NEAR(f->offset[i], g.offset + g.offset_drift_per_s * f->t_s[i], kFreshOffsetTolV);
  }
}

// Real recording: MPU-6050 on a stepper shaft with an optical encoder, sweeping without holds.
TEST(GyroSensitivity, RealSweepRecordingIsStableAcrossFifths) {
  const std::filesystem::path path = std::filesystem::path(ACCELPOS_SHARED_DIR) / "data" / "real" /
                                     "song-mpu6050-encoder" / "gyro_encoder_yaw_slow.csv";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "absent: " << path;
  auto rec = ReadRecordingCsv(path.string());
  ASSERT_TRUE(rec.ok()) << rec.status().message();
  SweepRegressionOptions so;  // 0.5 s windows, as the source's note
  auto r = EstimateGyroSensitivityFromSweeps(rec->samples, rec->header.channels, so);
  ASSERT_TRUE(r.ok()) << r.status().message();
  std::printf(
      "real sweep: S = %.5f (1/S = %.5f), offset %.3g rad/s, fifths spread ±%.3f %%, "
      "max dev %.3f %%, residual %.3g rad over %d windows\n",
      r->sensitivity_per_rad_s, 1.0 / r->sensitivity_per_rad_s, r->offset, r->spread_percent,
      r->max_fifth_deviation_percent, r->residual_rms_rad, r->windows);
  // The issue: an honest regression is stable to better than ±0.3 % across fifths.
  constexpr double kFifthsStabilityPercent = 0.3;
  ASSERT_EQ(r->fifths.size(), 5u);
  EXPECT_LT(r->max_fifth_deviation_percent, kFifthsStabilityPercent);
  // The identity scale is not an answer: the source finds Δenc ≈ 0.9937 ∫gyro, i.e. S ≈
  // 1.0063; the fit must be off 1 by more than its fifths' spread.
  EXPECT_GT(std::abs(r->sensitivity_per_rad_s - 1.0), 3.0 * r->spread_percent / 100.0);
  // Within 0.3 % of the source's independent 0.9937 (a different fit of the same data).
  constexpr double kSourceAgreementRelative = 3e-3;
  EXPECT_NEAR(1.0 / r->sensitivity_per_rad_s, 0.9937, 0.9937 * kSourceAgreementRelative);
}

}  // namespace
}  // namespace accelpos::calibration
