// Reproducibility (style.md: determinism checks are real tests), saturation, the encoder
// column and the perturbed calibration.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "core/common/sensor_model.h"
#include "core/sim/rng.h"
#include "core/sim/simulator.h"
#include "tests/core/sim/sim_testing.h"

namespace accelpos::sim {
namespace {

constexpr double kDeg = kDegToRad;

ScenarioOptions Short(const std::string& name, std::uint64_t seed) {
  ScenarioOptions o;
  o.name = name;
  o.seed = seed;
  o.duration_s = 15.0;
  return o;
}

TEST(Determinism, SameSeedGivesIdenticalBytesAndDifferentSeedsDiffer) {
  for (const char* name : {"thesis", "random", "accel_8orient"}) {
    auto a = Simulator::Create(Short(name, 42)).value();
    auto b = Simulator::Create(Short(name, 42)).value();
    auto c = Simulator::Create(Short(name, 43)).value();
    const std::uint64_t ha = testing::HashSamples(a);
    EXPECT_EQ(ha, testing::HashSamples(b)) << name;
    EXPECT_NE(ha, testing::HashSamples(c)) << name;
    a.Restart();
    EXPECT_EQ(ha, testing::HashSamples(a)) << name << ": Restart replays the same bytes";
    // Simulate() and the stream agree.
    auto out = Simulate(Short(name, 42)).value();
    EXPECT_EQ(ha, testing::HashRecording(out.recording)) << name;
    EXPECT_EQ(out.truth.dump(), Simulate(Short(name, 42)).value().truth.dump());
  }
}

TEST(Determinism, RngIsOurOwnAndFixed) {
  // mt19937_64's 10000th output for the default seed is fixed by the standard
  // ([rand.predef]); our uniform and Gaussian transforms are built on it alone.
  std::mt19937_64 engine;
  engine.discard(9999);
  EXPECT_EQ(engine(), 9981545732273789042ULL);
  SimRng r(5), s(5);
  for (int i = 0; i < 1000; ++i) {
    const double u = r.Uniform01();
    EXPECT_GE(u, 0.0);
    EXPECT_LT(u, 1.0);
    EXPECT_EQ(u, s.Uniform01());
  }
  // Gaussian moments over 200 000 draws: sd of the mean 1/sqrt(n) = 0.0022, of the variance
  // sqrt(2/n) = 0.0032; 5 sd.
  constexpr int kN = 200000;
  double m = 0.0, v = 0.0;
  for (int i = 0; i < kN; ++i) {
    const double x = r.Gaussian();
    m += x;
    v += x * x;
  }
  m /= kN;
  v = v / kN - m * m;
  EXPECT_NEAR(m, 0.0, 5.0 / std::sqrt(kN));
  EXPECT_NEAR(v, 1.0, 5.0 * std::sqrt(2.0 / kN));
}

TEST(Determinism, AccelerometerCountDoesNotChangeTheMotion) {
  ScenarioOptions a = Short("thesis", 77), b = a;
  b.accel_count = 3;
  auto sa = BuildScenario(a).value(), sb = BuildScenario(b).value();
  EXPECT_EQ(sa.motion.SegmentsJson().dump(), sb.motion.SegmentsJson().dump());
  EXPECT_EQ(sb.placements.size(), 3u);
  EXPECT_GE(sb.placements[2].p_from_joint_in_a1.norm(), 0.1);
}

TEST(Saturation, GyroClipsAt75DegPerSecond) {
  // A 180° move at 100 °/s peak through a sensor with only saturation on.
  ScenarioOptions o = Short("encoder_moves", 1);
  Imperfections imp = Imperfections::Ideal();
  imp.saturation = true;
  o.imperfections = imp;
  ScenarioSpec spec = BuildScenario(o).value();
  spec.motion = MotionProfile(0.0);
  spec.motion.AddHold(3.0);
  spec.motion.AddMinJerkMoveAtPeakRate(std::numbers::pi, 100 * kDeg);
  spec.motion.AddHold(3.0);
  spec.duration_s = spec.motion.duration_s();
  auto sim = Simulator::FromSpec(spec).value();
  auto conv =
      SensorConverter::Create(sim.true_calibration(), RawUnits::kVolts, sim.header().channels)
          .value();
  // Clipping is exact in the rate domain; the raw round trip costs ~1e-15 rad/s.
  constexpr double kClipTolerance = 1e-12;
  double max_rate = 0.0;
  int clipped = 0;
  Sample s;
  while (sim.Next(&s)) {
    const double w = conv.OmegaRadPerS(s.gyro, s.t_s);
    max_rate = std::max(max_rate, std::abs(w));
    const double truth = sim.TrueMotion(s.t_s).omega_rad_s;
    if (std::abs(truth) > 75 * kDeg) {
      EXPECT_NEAR(w, std::copysign(75 * kDeg, truth), kClipTolerance);
      ++clipped;
    } else {
      EXPECT_NEAR(w, truth, kClipTolerance);
    }
  }
  EXPECT_NEAR(max_rate, 75 * kDeg, kClipTolerance);
  EXPECT_GT(clipped, 100);
}

TEST(Encoder, ColumnIsAMultipleOfTheTenBitStep) {
  // psi / (2 pi / 1024) is an integer to within rounding (1e-9 of a step) and within half a
  // step of the true angle.
  constexpr double kStepTolerance = 1e-9;
  const double step = 2 * std::numbers::pi / 1024;
  auto sim = Simulator::Create(Short("encoder_moves", 3)).value();
  ASSERT_TRUE(sim.header().channels.encoder);
  Sample s;
  while (sim.Next(&s)) {
    ASSERT_NEAR(s.encoder_rad / step, std::round(s.encoder_rad / step), kStepTolerance);
    ASSERT_LE(std::abs(s.encoder_rad - sim.TrueMotion(s.t_s).psi_rad), 0.5 * step + 1e-12);
  }
}

TEST(PerturbedCalibration, DiffersFromTheTruthWithinTheStatedRanges) {
  for (std::uint64_t seed : {1, 2, 3, 4, 5}) {
    auto sim = Simulator::Create(Short("thesis", seed)).value();
    const Calibration& t = sim.true_calibration();
    const Calibration& p = sim.perturbed_calibration();
    const double d_off = std::abs(p.gyro->offset - t.gyro->offset);
    EXPECT_GE(d_off, 2e-3);
    EXPECT_LE(d_off, 4e-3);
    const double d_sens =
        std::abs(p.gyro->sensitivity_per_rad_s / t.gyro->sensitivity_per_rad_s - 1);
    EXPECT_GE(d_sens, 0.005 - 1e-12);
    EXPECT_LE(d_sens, 0.01 + 1e-12);
    for (int k = 0; k < 2; ++k) {
      const auto& ta = *t.accelerometers[k];
      const auto& pa = *p.accelerometers[k];
      EXPECT_LE((pa.bias - ta.bias).cwiseAbs().maxCoeff(), 3e-3);
      EXPECT_GT((pa.bias - ta.bias).cwiseAbs().maxCoeff(), 0.0);
      for (int i = 0; i < 2; ++i) {
        EXPECT_LE(std::abs(pa.sensitivity_per_g(i, i) / ta.sensitivity_per_g(i, i) - 1),
                  0.003 + 1e-12);
      }
      EXPECT_LE(std::abs(pa.sensitivity_per_g(0, 1) - ta.sensitivity_per_g(0, 1)), 1e-4 + 1e-15);
      EXPECT_EQ(pa.sensitivity_per_g(0, 1), pa.sensitivity_per_g(1, 0)) << "stays symmetric";
      EXPECT_EQ(pa.delta_rad, ta.delta_rad);
    }
  }
}

TEST(Truth, CarriesTheGeometryInTheFormatsMdConvention) {
  auto sim = Simulator::Create(Short("thesis", 1)).value();
  const auto& t = sim.truth();
  const Vec2 l(t["l"][0], t["l"][1]), r(t["r"][0], t["r"][1]);
  const Vec2 joint(t["joint_in_a1"][0], t["joint_in_a1"][1]);
  EXPECT_NEAR((joint - (0.5 * l - r)).norm(), 0.0, 1e-15);
  EXPECT_NEAR(t["distance_a1_a2_m"].get<double>(), 0.440, 1e-12);
  EXPECT_NEAR(t["distance_joint_a1_m"].get<double>(), 0.652, 1e-12);
  EXPECT_NEAR(t["distance_joint_a2_m"].get<double>(), 0.736, 1e-12);
  // formats.md's example result: l ≈ (0.4360, −0.0591), joint_in_a1 = (0, −0.652).
  EXPECT_NEAR(l.x(), 0.4360, 5e-4);
  EXPECT_NEAR(l.y(), -0.0591, 5e-4);
  EXPECT_NEAR(joint.x(), 0.0, 1e-12);
  EXPECT_NEAR(joint.y(), -0.652, 1e-12);
  EXPECT_NEAR(t["delta_rad"].get<double>(), 10 * kDeg, 1e-15);
  // at(), not operator[]: the truth is const, and operator[] on a missing key of a const
  // json is undefined behaviour (ASan caught a read of freed memory here).
  ASSERT_TRUE(t.contains("motion"));
  EXPECT_FALSE(t.at("motion").at("segments").empty());
}

}  // namespace
}  // namespace accelpos::sim
