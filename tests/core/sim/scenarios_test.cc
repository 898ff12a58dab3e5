// Scenario designs against scenarios.md's numbers, determinism, saturation, encoder and the
// perturbed calibration.
#include "core/sim/scenarios.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "core/sim/simulator.h"
#include "tests/core/sim/sim_testing.h"

namespace accelpos::sim {
namespace {

constexpr double kDeg = kDegToRad;
constexpr double kPi = std::numbers::pi;
// Geometry checks compare drawn numbers with their range bounds; 1e-12 absorbs the law-of-
// cosines round trip.
constexpr double kGeometryTolerance = 1e-12;
// The motion is checked on a 1 ms grid; the design keeps the true peak 0.2 % under the
// limit, far more than a 1 ms grid can miss.
constexpr double kRateGridStepS = 1e-3;

struct Range {
  double lo, hi;
};
struct Expected {
  std::string name;
  Range d12, d1, d2;          // distances (m)
  double delta_lo, delta_hi;  // rad
  Range duration;
  double peak_hi_rad_s;
};

std::vector<Expected> PositioningExpectations() {
  const Range thesis12{0.440, 0.440}, thesis1{0.652, 0.652}, thesis2{0.736, 0.736};
  const Range thesis_t{80, 100};
  return {
      {"thesis", thesis12, thesis1, thesis2, 10 * kDeg, 10 * kDeg, thesis_t, 70 * kDeg},
      {"short_arm",
       {0.10, 0.25},
       {0.10, 0.25},
       {0.10, 0.25},
       -30 * kDeg,
       30 * kDeg,
       thesis_t,
       70 * kDeg},
      {"long_arm", {1.5, 3}, {1.5, 3}, {1.5, 3}, -30 * kDeg, 30 * kDeg, {150, 175}, 40 * kDeg},
      {"tilted", thesis12, thesis1, thesis2, 115 * kDeg, 125 * kDeg, thesis_t, 70 * kDeg},
      {"slow", thesis12, thesis1, thesis2, 10 * kDeg, 10 * kDeg, {100, 120}, 20 * kDeg},
      {"noisy", thesis12, thesis1, thesis2, 10 * kDeg, 10 * kDeg, thesis_t, 70 * kDeg},
      {"static_heavy", thesis12, thesis1, thesis2, 10 * kDeg, 10 * kDeg, thesis_t, 70 * kDeg},
      {"random", {0.12, 2.5}, {0.12, 2.5}, {0.12, 2.5}, -kPi, kPi, {30, 180}, 70 * kDeg},
  };
}

void ExpectIn(double v, Range r, const std::string& what) {
  EXPECT_GE(v, r.lo - kGeometryTolerance) << what;
  EXPECT_LE(v, r.hi + kGeometryTolerance) << what;
}

TEST(Scenarios, PositioningGeometryAndMotionStayWithinScenariosMd) {
  for (const auto& e : PositioningExpectations()) {
    for (std::uint64_t seed : {1, 2, 3}) {
      SCOPED_TRACE(e.name + " seed " + std::to_string(seed));
      ScenarioOptions o;
      o.name = e.name;
      o.seed = seed;
      auto spec = BuildScenario(o).value();
      ASSERT_EQ(spec.placements.size(), 2u);
      const Vec2 p1 = spec.placements[0].p_from_joint_in_a1,
                 p2 = spec.placements[1].p_from_joint_in_a1;
      const double d12 = (p2 - p1).norm(), d1 = p1.norm(), d2 = p2.norm();
      ExpectIn(d12, e.d12, "|A1A2|");
      ExpectIn(d1, e.d1, "|O A1|");
      ExpectIn(d2, e.d2, "|O A2|");
      EXPECT_TRUE(GeometryIsRealistic(d12, d1, d2));
      EXPECT_GE(spec.placements[1].delta_rad, e.delta_lo - kGeometryTolerance);
      EXPECT_LE(spec.placements[1].delta_rad, e.delta_hi + kGeometryTolerance);
      // a1's y axis roughly radial, up at psi = 0.
      EXPECT_LT(std::abs(std::atan2(p1.x(), p1.y())), 10 * kDeg + kGeometryTolerance);
      ExpectIn(spec.duration_s, e.duration, "duration");
      EXPECT_NEAR(spec.motion.duration_s(), spec.duration_s, 1e-9);
      EXPECT_LE(spec.peak_rate_limit_rad_s, e.peak_hi_rad_s + kGeometryTolerance);
      EXPECT_LE(spec.motion.PeakRateOnGrid(kRateGridStepS), spec.peak_rate_limit_rad_s);
      EXPECT_LT(spec.motion.PeakRateOnGrid(kRateGridStepS), 75 * kDeg) << "under saturation";
      const auto& segs = spec.motion.segments();
      EXPECT_EQ(segs.front().kind, SegmentKind::kHold);
      EXPECT_GE(segs.front().duration_s, 2.5);
      EXPECT_LE(segs.front().duration_s, 4.0);
      EXPECT_EQ(segs.back().kind, SegmentKind::kHold);
      EXPECT_GE(segs.back().duration_s, 2.5);
      int oscillations = 0;
      for (const auto& s : segs) oscillations += s.kind == SegmentKind::kOscillation ? 1 : 0;
      EXPECT_GE(oscillations, 1);
      if (e.name == "static_heavy") {
        const double fraction = spec.motion.StaticTime() / spec.duration_s;
        EXPECT_GT(fraction, 0.6);
        EXPECT_LT(fraction, 0.8);
      }
      if (e.name == "long_arm") {
        for (double t = 0; t < spec.duration_s; t += 0.01) {
          ASSERT_LE(std::abs(spec.motion.Evaluate(t).psi_rad), 90 * kDeg + 1e-9) << t;
        }
      }
    }
  }
}

TEST(Scenarios, PeakRateIsConfigurable) {
  ScenarioOptions o;
  o.name = "thesis";
  o.seed = 2;
  o.peak_rate_rad_s = 30 * kDeg;
  auto spec = BuildScenario(o).value();
  EXPECT_EQ(spec.peak_rate_limit_rad_s, 30 * kDeg);
  const double peak = spec.motion.PeakRateOnGrid(kRateGridStepS);
  EXPECT_LE(peak, 30 * kDeg);
  EXPECT_GT(peak, 0.6 * 30 * kDeg) << "each oscillation draws 0.6-1 of the limit";
  o.peak_rate_rad_s = -1.0;
  EXPECT_EQ(BuildScenario(o).status().code(), StatusCode::kInvalidArgument);
}

TEST(Scenarios, MotionIsTwiceContinuouslyDifferentiable) {
  // Across every segment boundary psi, omega and alpha agree from both sides; inside,
  // omega and alpha are the derivatives (central differences, h = 1e-5 s: truncation
  // ~h²·|psi'''| ≈ 1e-9, rounding ~1e-16/h ≈ 1e-11).
  constexpr double kH = 1e-5;
  constexpr double kDerivativeTolerance = 1e-6;
  ScenarioOptions o;
  o.name = "random";
  o.seed = 4;
  auto spec = BuildScenario(o).value();
  const auto& motion = spec.motion;
  for (const auto& s : motion.segments()) {
    const MotionState before = motion.Evaluate(s.t0_s - 1e-12), after = motion.Evaluate(s.t0_s);
    EXPECT_NEAR(before.psi_rad, after.psi_rad, 1e-9);
    EXPECT_NEAR(before.omega_rad_s, after.omega_rad_s, 1e-9);
    EXPECT_NEAR(before.alpha_rad_s2, after.alpha_rad_s2, 1e-9);
  }
  for (double t = 0.37; t < motion.duration_s() - 1; t += 0.731) {
    const MotionState m = motion.Evaluate(t), p = motion.Evaluate(t + kH),
                      q = motion.Evaluate(t - kH);
    EXPECT_NEAR(m.omega_rad_s, (p.psi_rad - q.psi_rad) / (2 * kH), kDerivativeTolerance) << t;
    EXPECT_NEAR(m.alpha_rad_s2, (p.omega_rad_s - q.omega_rad_s) / (2 * kH), kDerivativeTolerance)
        << t;
  }
}

TEST(Scenarios, ListHasEveryNamedScenarioAndRejectsUnknownNames) {
  std::vector<std::string> names;
  for (const auto& s : ListScenarios()) names.push_back(s.name);
  for (const char* n :
       {"thesis", "short_arm", "long_arm", "tilted", "slow", "noisy", "static_heavy", "random",
        "gyro_static", "encoder_moves", "cw_ccw_pairs", "accel_8orient", "dual_position"}) {
    EXPECT_NE(std::find(names.begin(), names.end(), n), names.end()) << n;
  }
  ScenarioOptions o;
  o.name = "no_such";
  EXPECT_EQ(BuildScenario(o).status().code(), StatusCode::kInvalidArgument);
  o.name = "thesis";
  o.accel_count = 9;
  EXPECT_EQ(BuildScenario(o).status().code(), StatusCode::kInvalidArgument);
  o.accel_count = 2;
  o.units = RawUnits::kCounts;
  EXPECT_EQ(BuildScenario(o).status().code(), StatusCode::kInvalidArgument);
}

TEST(Scenarios, CalibrationScenariosFollowTheirDefinitions) {
  ScenarioOptions o;
  o.seed = 6;
  o.name = "encoder_moves";
  auto enc = BuildScenario(o).value();
  ASSERT_EQ(enc.details["moves"].size(), 10u);
  for (const auto& m : enc.details["moves"]) {
    const double a = std::abs(m["angle_rad"].get<double>()), peak = m["peak_rate_rad_s"];
    EXPECT_GE(a, 30 * kDeg);
    EXPECT_LE(a, 180 * kDeg);
    EXPECT_GE(peak, 20 * kDeg);
    EXPECT_LE(peak, 60 * kDeg);
  }
  EXPECT_LE(enc.motion.PeakRateOnGrid(kRateGridStepS), 60 * kDeg + 1e-9);
  EXPECT_TRUE(enc.encoder_column);

  o.name = "cw_ccw_pairs";
  auto pairs = BuildScenario(o).value();
  ASSERT_EQ(pairs.details["pairs"].size(), 3u);
  const double angles[3] = {90 * kDeg, 180 * kDeg, 360 * kDeg};
  for (int i = 0; i < 3; ++i) {
    const auto& p = pairs.details["pairs"][i];
    EXPECT_NEAR(std::abs(p[0]["angle_rad"].get<double>()), angles[i], 1e-12);
    EXPECT_NEAR(p[0]["angle_rad"].get<double>() + p[1]["angle_rad"].get<double>(), 0.0, 1e-12);
  }
  EXPECT_NEAR(pairs.motion.psi_end_rad(), 0.0, 1e-12);

  o.name = "dual_position";
  auto dual = BuildScenario(o).value();
  ASSERT_EQ(dual.details["pairs"].size(), 6u);
  for (int i = 0; i < 6; ++i) {
    const auto& p = dual.details["pairs"][i];
    EXPECT_NEAR(p["psi1_rad"].get<double>(), 30 * i * kDeg, 1e-12);
    const double t1 = 0.5 * (p["hold1"][0].get<double>() + p["hold1"][1].get<double>());
    const double t2 = 0.5 * (p["hold2"][0].get<double>() + p["hold2"][1].get<double>());
    EXPECT_NEAR(dual.motion.Evaluate(t1).psi_rad, 30 * i * kDeg, 1e-12);
    EXPECT_NEAR(dual.motion.Evaluate(t2).psi_rad - dual.motion.Evaluate(t1).psi_rad, kPi, 1e-12);
    EXPECT_EQ(dual.motion.Evaluate(t2).omega_rad_s, 0.0);
  }

  o.name = "accel_8orient";
  auto table = BuildScenario(o).value();
  EXPECT_EQ(table.kinematics, Kinematics::kTable);
  EXPECT_FALSE(table.encoder_column);
  ASSERT_EQ(table.table.holds.size(), 16u);
  for (int j = 0; j < 16; ++j) {
    const double phi = table.table.holds[j]["phi_rad"];
    EXPECT_NEAR(phi, 45 * j * kDeg, 0.5 * kDeg + 1e-12) << j;
    EXPECT_NEAR(
        table.table.holds[j]["t1_s"].get<double>() - table.table.holds[j]["t0_s"].get<double>(),
        5.0, 1e-9);
  }

  o.name = "gyro_static";
  auto gs = BuildScenario(o).value();
  EXPECT_EQ(gs.rate_hz, 500.0);
  EXPECT_EQ(gs.duration_s, 3600.0);
  EXPECT_TRUE(gs.temp_column);
}

TEST(Scenarios, GyroStaticStreamsAnHourWithDriftAndTemperature) {
  // The whole hour through Next() in constant memory; the offset moves as its truth says.
  ScenarioOptions o;
  o.name = "gyro_static";
  o.seed = 12;
  auto sim = Simulator::Create(o).value();
  ASSERT_EQ(sim.sample_count(), 1800000);
  ASSERT_TRUE(sim.header().channels.temp_c);
  const auto& g = sim.spec().gyro;
  constexpr double kWindowS = 60.0;
  double first = 0.0, last = 0.0;
  std::int64_t n_first = 0, n_last = 0;
  double temp_min = 1e9, temp_max = -1e9;
  Sample s;
  while (sim.Next(&s)) {
    if (s.t_s < kWindowS) {
      first += s.gyro;
      ++n_first;
    } else if (s.t_s >= 3600.0 - kWindowS) {
      last += s.gyro;
      ++n_last;
    }
    temp_min = std::min(temp_min, s.temp_c);
    temp_max = std::max(temp_max, s.temp_c);
  }
  first /= n_first;
  last /= n_last;
  // Expected from the truth: linear drift plus the temperature coefficient (window means of
  // the offset, evaluated at a fine grid).
  auto offset_mean = [&](double t0) {
    double sum = 0.0;
    for (int i = 0; i < 600; ++i) {
      const double t = t0 + (i + 0.5) * kWindowS / 600.0;
      sum += g.offset_v + g.drift_v_per_s * t +
             g.temp_coeff_v_per_c * (sim.spec().temperature.At(t) - sim.spec().temperature.mean_c);
    }
    return sum / 600.0;
  };
  // The mean of white noise (one-sided density D) over T has sd D/sqrt(2T) (0.09 mV here);
  // the difference of two window means sqrt(2) times that; 5 sd. The 2.5 Hz error averages
  // out (< 0.01 mV) and the ADC step (1.22 mV) is dithered by 11 mV rms of noise.
  const double density_v = g.noise_density_rad_s_per_rt_hz * g.sensitivity_v_per_rad_s;
  const double kWindowMeanTolerance =
      5.0 * std::numbers::sqrt2 * density_v / std::sqrt(2.0 * kWindowS);
  EXPECT_NEAR(last - first, offset_mean(3600.0 - kWindowS) - offset_mean(0.0),
              kWindowMeanTolerance);
  EXPECT_GT(temp_max - temp_min, 0.5);
}

}  // namespace
}  // namespace accelpos::sim
