// |S⁻¹(V − O)| − 1 g validation (core/calibration/norm_residual.h).
#include "core/calibration/norm_residual.h"

#include <cmath>
#include <cstdint>
#include <vector>

#include <gtest/gtest.h>

#include "core/calibration/compute.h"
#include "core/sim/simulator.h"

namespace accelpos::calibration {
namespace {

// Exact arithmetic on constructed readings: only rounding (|residual| ~ 1) remains.
constexpr double kExactTol = 1e-12;

// Readings of magnitude `g_norm` along angle `phi` through bias O and sensitivity S.
Sample Reading(double t_s, const Vec2& bias, const Mat2& s, double g_norm, double phi) {
  Sample x;
  x.t_s = t_s;
  x.accel[0] = bias + s * (g_norm * Vec2(std::cos(phi), std::sin(phi)));
  return x;
}

Hold MakeHold(std::int64_t begin, std::int64_t end) {
  Hold h;
  h.begin_index = begin;
  h.end_index = end;
  return h;
}

TEST(NormResidual, SplitsHoldsFromMovesAndMeasuresEachMove) {
  const Vec2 bias(1.35, 1.36);
  Mat2 s;
  s << -0.145, 0.0004, 0.0004, -0.147;
  // Samples 0-9 lead-in (1.2 g), 10-19 hold (1 g), 20-29 move (1.1 g), 30-39 hold (1 g),
  // 40-44 move (0.7 g), 45-49 hold (1 g), 50-54 trailing motion (1.3 g).
  std::vector<Sample> samples;
  auto norm_at = [](int i) {
    if (i < 10) return 1.2;
    if (i < 20 || (i >= 30 && i < 40) || (i >= 45 && i < 50)) return 1.0;
    if (i < 30) return 1.1;
    if (i < 45) return 0.7;
    return 1.3;
  };
  for (int i = 0; i < 55; ++i) samples.push_back(Reading(0.01 * i, bias, s, norm_at(i), 0.1 * i));
  const std::vector<Hold> holds = {MakeHold(10, 19), MakeHold(30, 39), MakeHold(45, 49)};
  auto r = AccelNormResiduals(samples, 0, bias, s, holds);
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ(r->static_periods.samples, 25);
  EXPECT_NEAR(r->static_periods.rms_g, 0.0, kExactTol);
  EXPECT_EQ(r->motion.samples, 30);
  const double motion_mean = (10 * 0.2 + 10 * 0.1 + 5 * -0.3 + 5 * 0.3) / 30.0;
  EXPECT_NEAR(r->motion.mean_g, motion_mean, kExactTol);
  EXPECT_NEAR(r->motion.max_abs_g, 0.3, kExactTol);
  // The lead-in and the trailing motion are not moves between holds.
  ASSERT_EQ(r->move_rms_g.size(), 2u);
  EXPECT_NEAR(r->move_rms_g[0], 0.1, kExactTol);
  EXPECT_NEAR(r->move_rms_g[1], 0.3, kExactTol);
}

TEST(NormResidual, RefusesBadInputNamingIt) {
  const Vec2 bias(1.35, 1.36);
  const Mat2 s = -0.145 * Mat2::Identity();
  std::vector<Sample> samples;
  for (int i = 0; i < 20; ++i) samples.push_back(Reading(0.01 * i, bias, s, 1.0, 0.0));
  EXPECT_FALSE(AccelNormResiduals(samples, 0, bias, Mat2::Zero(), {}).ok());
  auto outside = AccelNormResiduals(samples, 0, bias, s, {MakeHold(5, 20)});
  ASSERT_FALSE(outside.ok());
  EXPECT_NE(outside.status().message().find("hold 0"), std::string::npos);
  auto overlap = AccelNormResiduals(samples, 0, bias, s, {MakeHold(2, 8), MakeHold(8, 12)});
  EXPECT_FALSE(overlap.ok());
  samples[7].accel[0].x() = std::nan("");
  auto nan = AccelNormResiduals(samples, 0, bias, s, {});
  ASSERT_FALSE(nan.ok());
  EXPECT_NE(nan.status().message().find("sample 7"), std::string::npos);
}

// The seed's Figure 4-6 on the simulator: with the dual-position calibration the static
// residual is the sensor's noise, centred on 0 g; with the perturbed start (biases ±3 mV ≈ ±20
// mg, sensitivities ±1 %) it is not; in motion the residual carries the link's acceleration.
TEST(NormResidual, DualPositionReportShowsNoiseInHoldsAndExcitationInMotion) {
  // Per-sample noise of |a| in a hold: 2.2 mg white noise through the 50 Hz pole
  // (scenarios.md) plus the 14-bit ADC step (1.22 mV / 145 mV/g = 8.4 mg, rms 2.4 mg):
  // ≈ 3.3 mg. The calibration targets (0.3 % on S ≈ 3 mg, 1 mV on the bias ≈ 7 mg at worst,
  // typically far less) add to the mean; 5 mg RMS and 2 mg |mean| leave room for neither a
  // 1 % sensitivity error (10 mg) nor a 1 mV bias error seen head-on (7 mg).
  constexpr double kStaticRmsTolG = 5e-3;
  constexpr double kStaticMeanTolG = 2e-3;
  for (std::uint64_t seed : {4u, 5u}) {
    sim::ScenarioOptions o;
    o.name = "dual_position";
    o.seed = seed;
    auto sim = sim::Simulate(o);
    ASSERT_TRUE(sim.ok()) << sim.status().message();
    auto out = ComputeCalibrationComponent(CalibrationKind::kDualPosition, sim->recording,
                                           sim->perturbed_calibration, ComputeOptions{});
    ASSERT_TRUE(out.ok()) << out.status().message();
    for (const char* name : {"a1", "a2"}) {
      const auto& r = out->report[name]["norm_residual"];
      const double start_rms = r["starting"]["static"]["rms_g"].get<double>();
      const double final_rms = r["final"]["static"]["rms_g"].get<double>();
      const double final_mean = r["final"]["static"]["mean_g"].get<double>();
      const double motion_rms = r["final"]["motion"]["rms_g"].get<double>();
      std::printf(
          "seed %llu %s: static rms %.2f mg (start %.2f mg), mean %.2f mg; motion rms %.2f mg "
          "over %zu moves\n",
          static_cast<unsigned long long>(seed), name, 1e3 * final_rms, 1e3 * start_rms,
          1e3 * final_mean, 1e3 * motion_rms, r["final"]["move_rms_g"].size());
      EXPECT_LT(final_rms, kStaticRmsTolG) << name;
      EXPECT_LT(std::abs(final_mean), kStaticMeanTolG) << name;
      EXPECT_GT(start_rms, final_rms) << name;
      EXPECT_GT(motion_rms, final_rms) << name;
      EXPECT_FALSE(r["final"]["move_rms_g"].empty()) << name;
    }
  }
}

}  // namespace
}  // namespace accelpos::calibration
