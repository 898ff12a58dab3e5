// Physics of the simulator (positioning-math.md §1, §2): what a still or moving link must
// read, checked by converting the output with the TRUE calibration.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "core/common/sensor_model.h"
#include "core/sim/simulator.h"
#include "tests/core/sim/sim_testing.h"

namespace accelpos::sim {
namespace {

constexpr double kG = kStandardGravityMps2;
// Ideal mode: raw = bias + S f/g and back through S^-1 loses a few ulps of 1.4 V against
// 0.145 V/g, i.e. ~1e-14 g; 1e-12 m/s² leaves margin.
constexpr double kIdealTolerance = 1e-12;
// Dynamic ideal samples: the physics is evaluated in the same double arithmetic; 1e-9 m/s²
// is the "noise-free runs hit the truth to ~1e-9" target of style.md.
constexpr double kIdealDynamicTolerance = 1e-9;

SensorConverter ConverterFor(const Simulator& sim) {
  auto conv =
      SensorConverter::Create(sim.true_calibration(), sim.header().units, sim.header().channels);
  EXPECT_TRUE(conv.ok()) << conv.status().ToString();
  return std::move(conv).value();
}

double InitialHoldEnd(const Simulator& sim) { return sim.spec().motion.segments().front().t1_s(); }

TEST(SimulatorPhysics, IdealStillLinkReadsOneGExactlyAndSensorsAgreeInA1Frame) {
  for (int count : {1, 2, 3}) {
    ScenarioOptions o;
    o.name = "thesis";
    o.seed = 7;
    o.ideal = true;
    o.accel_count = count;
    auto sim = Simulator::Create(o).value();
    const SensorConverter conv = ConverterFor(sim);
    const double psi0 = sim.spec().motion.segments().front().psi0_rad;
    const Vec2 gravity_in_a1 = kG * Vec2(std::sin(psi0), std::cos(psi0));
    Sample s;
    int n = 0;
    while (sim.Next(&s) && s.t_s < InitialHoldEnd(sim)) {
      for (int k = 0; k < count; ++k) {
        const Vec2 f = conv.SpecificForceInA1(k, s.accel[k]);
        EXPECT_NEAR(f.norm(), kG, kIdealTolerance) << "a" << k + 1 << " t " << s.t_s;
        EXPECT_NEAR((f - gravity_in_a1).norm(), 0.0, kIdealTolerance) << "a" << k + 1;
      }
      EXPECT_NEAR(conv.OmegaRadPerS(s.gyro, s.t_s), 0.0, kIdealTolerance);
      ++n;
    }
    EXPECT_GT(n, 2000) << "the initial hold is 2.5-4 s at 1 kHz";
  }
}

TEST(SimulatorPhysics, StillLinkWithNoiseReadsOneGWithinTheNoise) {
  ScenarioOptions o;
  o.name = "thesis";
  o.seed = 11;
  auto sim = Simulator::Create(o).value();
  const SensorConverter conv = ConverterFor(sim);
  Vec2 sum[2] = {Vec2::Zero(), Vec2::Zero()};
  int n = 0;
  Sample s;
  while (sim.Next(&s) && s.t_s < InitialHoldEnd(sim)) {
    for (int k = 0; k < 2; ++k) sum[k] += conv.SpecificForceInA1(k, s.accel[k]);
    ++n;
  }
  // Mean over >= 2500 samples of 2.2 mg noise correlated over ~6 samples (the 50 Hz pole):
  // sd of the mean ≈ 2.2 mg / sqrt(2500/6) ≈ 0.11 mg. The ADC step (8.4 mg) with only 0.26
  // LSB of Gaussian dither leaves a bias of at most (LSB/pi)·exp(-2 pi² 0.26²) ≈ 0.7 mg per
  // axis. 5 sd + that bias ≈ 1.3 mg: 1.5 mg.
  constexpr double kStillTolerance = 1.5e-3 * kG;
  const Vec2 f1 = sum[0] / n, f2 = sum[1] / n;
  EXPECT_NEAR(f1.norm(), kG, kStillTolerance);
  EXPECT_NEAR(f2.norm(), kG, kStillTolerance);
  // The difference of two such means: sqrt(2) times the noise, twice the bias.
  constexpr double kDifferenceTolerance =
      2.0 * 0.7e-3 * kG + std::numbers::sqrt2 * 5 * 0.11e-3 * kG;
  EXPECT_LT((f2 - f1).norm(), kDifferenceTolerance);
}

TEST(SimulatorPhysics, IdealMovingLinkMatchesTheSpecificForceFormula) {
  ScenarioOptions o;
  o.name = "thesis";
  o.seed = 3;
  o.ideal = true;
  o.duration_s = 30.0;
  auto sim = Simulator::Create(o).value();
  const SensorConverter conv = ConverterFor(sim);
  Sample s;
  double max_omega = 0.0;
  while (sim.Next(&s)) {
    const MotionState m = sim.TrueMotion(s.t_s);
    max_omega = std::max(max_omega, std::abs(m.omega_rad_s));
    for (int k = 0; k < 2; ++k) {
      const Vec2 f = conv.SpecificForceInA1(k, s.accel[k]);
      ASSERT_LT((f - sim.TrueSpecificForceInA1(k, m)).norm(), kIdealDynamicTolerance)
          << "a" << k + 1 << " t " << s.t_s;
    }
    ASSERT_NEAR(conv.OmegaRadPerS(s.gyro, s.t_s), m.omega_rad_s, kIdealTolerance);
    ASSERT_EQ(s.encoder_rad, m.psi_rad) << "ideal encoder is exact";
  }
  EXPECT_GT(max_omega, 0.3) << "the test must see motion";
}

TEST(SimulatorPhysics, DifferenceSignalFollowsEquation2_2) {
  // d = f2_in_a1 − f1 = alpha J l − omega² l (positioning-math.md §3), independent of psi.
  ScenarioOptions o;
  o.name = "tilted";
  o.seed = 5;
  o.ideal = true;
  o.duration_s = 20.0;
  auto sim = Simulator::Create(o).value();
  const SensorConverter conv = ConverterFor(sim);
  const Vec2 l =
      sim.spec().placements[1].p_from_joint_in_a1 - sim.spec().placements[0].p_from_joint_in_a1;
  Sample s;
  while (sim.Next(&s)) {
    const MotionState m = sim.TrueMotion(s.t_s);
    const Vec2 d = conv.SpecificForceInA1(1, s.accel[1]) - conv.SpecificForceInA1(0, s.accel[0]);
    const Vec2 expected = m.alpha_rad_s2 * J90() * l - m.omega_rad_s * m.omega_rad_s * l;
    ASSERT_LT((d - expected).norm(), kIdealDynamicTolerance) << "t " << s.t_s;
  }
}

TEST(SimulatorPhysics, SlippedSensorFollowsEquation2_2WithItsNewLeverArm) {
  // Before at_s the difference signal uses the drawn l, from at_s on the slipped one.
  ScenarioOptions o;
  o.name = "thesis";
  o.seed = 4;
  o.ideal = true;
  o.duration_s = 30.0;
  const Simulator drawn = Simulator::Create(o).value();
  const Vec2 p1 = drawn.spec().placements[0].p_from_joint_in_a1;
  const Vec2 p2_before = drawn.spec().placements[1].p_from_joint_in_a1;
  const Vec2 p2_after = p2_before + Vec2(0.03, -0.05);
  o.slip = SensorSlip{1, 17.5, p2_after};
  auto sim = Simulator::Create(o).value();
  const SensorConverter conv = ConverterFor(sim);
  Sample s;
  int before = 0, after = 0;
  while (sim.Next(&s)) {
    const MotionState m = sim.TrueMotion(s.t_s);
    const Vec2 l = (s.t_s < 17.5 ? p2_before : p2_after) - p1;
    const Vec2 d = conv.SpecificForceInA1(1, s.accel[1]) - conv.SpecificForceInA1(0, s.accel[0]);
    const Vec2 expected = m.alpha_rad_s2 * J90() * l - m.omega_rad_s * m.omega_rad_s * l;
    ASSERT_LT((d - expected).norm(), kIdealDynamicTolerance) << "t " << s.t_s;
    (s.t_s < 17.5 ? before : after) += 1;
  }
  EXPECT_EQ(before, 17500);
  EXPECT_EQ(after, 12500);
  const nlohmann::json& slip = sim.truth().at("slip");
  EXPECT_EQ(slip.at("accel"), "a2");
  EXPECT_EQ(slip.at("distance_a1_a2_m").get<double>(), (p2_after - p1).norm());
  EXPECT_EQ(slip.at("distance_joint_a2_m").get<double>(), p2_after.norm());
  EXPECT_EQ(sim.truth().at("distance_joint_a2_m").get<double>(), p2_before.norm());

  // Restart() puts the sensor back where it was at t = 0.
  sim.Restart();
  ASSERT_TRUE(sim.Next(&s));
  const Vec2 d0 = conv.SpecificForceInA1(1, s.accel[1]) - conv.SpecificForceInA1(0, s.accel[0]);
  const MotionState m0 = sim.TrueMotion(0.0);
  const Vec2 l0 = p2_before - p1;
  EXPECT_LT((d0 - (m0.alpha_rad_s2 * J90() * l0 - m0.omega_rad_s * m0.omega_rad_s * l0)).norm(),
            kIdealDynamicTolerance);
}

TEST(SimulatorPhysics, SlipIsRefusedWhereItMeansNothing) {
  ScenarioOptions o;
  o.name = "thesis";
  o.slip = SensorSlip{2, 10.0, Vec2(0.1, 0.3)};
  EXPECT_EQ(Simulator::Create(o).status().code(), StatusCode::kInvalidArgument);
  o.slip = SensorSlip{1, -1.0, Vec2(0.1, 0.3)};
  EXPECT_EQ(Simulator::Create(o).status().code(), StatusCode::kInvalidArgument);
  o.name = "accel_8orient";
  o.slip = SensorSlip{1, 10.0, Vec2(0.1, 0.3)};
  EXPECT_EQ(Simulator::Create(o).status().code(), StatusCode::kInvalidArgument);
}

TEST(SimulatorPhysics, SiUnitsReadSpecificForceDirectly) {
  ScenarioOptions o;
  o.name = "thesis";
  o.seed = 2;
  o.ideal = true;
  o.units = RawUnits::kSi;
  auto sim = Simulator::Create(o).value();
  EXPECT_EQ(sim.true_calibration().raw_units, RawUnits::kSi);
  Sample s;
  ASSERT_TRUE(sim.Next(&s));
  const double psi0 = sim.spec().motion.segments().front().psi0_rad;
  EXPECT_NEAR(s.accel[0].x(), kG * std::sin(psi0), kIdealTolerance);
  EXPECT_NEAR(s.accel[0].y(), kG * std::cos(psi0), kIdealTolerance);
  EXPECT_NEAR(s.gyro, 0.0, kIdealTolerance);
}

// Gravity direction in sensor k's own axes in the middle of each hold.
std::vector<double> HoldAngles(const Simulator& sim, const std::vector<Sample>& samples, int k) {
  std::vector<double> angles;
  const AccelCalibration& a = *sim.true_calibration().accelerometers[k];
  for (const auto& seg : sim.spec().motion.segments()) {
    if (seg.kind != SegmentKind::kHold) continue;
    const auto i = static_cast<std::size_t>(0.5 * (seg.t0_s + seg.t1_s()) * sim.rate_hz());
    const Vec2 f = a.sensitivity_per_g.inverse() * (samples[i].accel[k] - a.bias);
    angles.push_back(std::atan2(f.y(), f.x()));
  }
  return angles;
}

TEST(SimulatorPhysics, MirroredA2SeesGravityTurnTheOtherWay) {
  // positioning-math.md §1, §2: theta_1 = pi/2 − psi turns against the link; a mirrored a2's
  // reading turns with it.
  constexpr double kAngleTolerance = 1e-9;
  for (bool mirrored : {false, true}) {
    ScenarioOptions o;
    o.name = "thesis";
    o.seed = 9;
    o.ideal = true;
    o.mirror_a2 = mirrored;
    auto sim = Simulator::Create(o).value();
    const auto samples = testing::Collect(sim);
    const auto a1 = HoldAngles(sim, samples, 0), a2 = HoldAngles(sim, samples, 1);
    ASSERT_GE(a1.size(), 3u);
    int compared = 0;
    for (std::size_t j = 1; j < a1.size(); ++j) {
      const double d1 = std::remainder(a1[j] - a1[0], 2 * std::numbers::pi);
      const double d2 = std::remainder(a2[j] - a2[0], 2 * std::numbers::pi);
      if (std::abs(d1) < 0.2) continue;
      EXPECT_NEAR(d2, mirrored ? -d1 : d1, kAngleTolerance) << "hold " << j;
      ++compared;
    }
    EXPECT_GT(compared, 0) << "holds at different angles are needed";
  }
}

TEST(SimulatorPhysics, TableScenarioReadsTheTiltedGravity) {
  // accel_8orient: face up, a1 reads g sin(b) (cos(phi0 − phi), sin(phi0 − phi)) in plane and
  // g cos(b) on z (only visible through the out-of-plane term, off in ideal mode).
  ScenarioOptions o;
  o.name = "accel_8orient";
  o.seed = 4;
  o.ideal = true;
  auto sim = Simulator::Create(o).value();
  const auto& holds = sim.truth()["table"]["holds"];
  ASSERT_EQ(holds.size(), 16u);
  const double b = sim.truth()["table"]["tilt_rad"],
               phi0 = sim.truth()["table"]["tilt_direction_rad"];
  EXPECT_GE(b, 0.1 * kDegToRad);
  EXPECT_LE(b, 0.5 * kDegToRad);
  const SensorConverter conv = ConverterFor(sim);
  const auto samples = testing::Collect(sim);
  for (const auto& h : holds) {
    const double t_mid = 0.5 * (h["t0_s"].get<double>() + h["t1_s"].get<double>());
    const Sample& s = samples[static_cast<std::size_t>(t_mid * sim.rate_hz())];
    const double phi = h["phi_rad"];
    const bool up = h["face"] == "up";
    const Vec2 in_plane = kG * std::sin(b) * Vec2(std::cos(phi0 - phi), std::sin(phi0 - phi));
    const Vec2 expected = up ? in_plane : Vec2(in_plane.x(), -in_plane.y());
    EXPECT_LT((conv.SpecificForceInSensor(0, s.accel[0]) - expected).norm(), kIdealTolerance);
    EXPECT_NEAR(conv.OmegaRadPerS(s.gyro, s.t_s), 0.0, kIdealTolerance);
  }
}

}  // namespace
}  // namespace accelpos::sim
