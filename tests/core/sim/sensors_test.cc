// Unit tests of the sensor building blocks (core/sim/sensors.h).
#include "core/sim/sensors.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "core/common/sensor_model.h"
#include "core/sim/simulator.h"

namespace accelpos::sim {
namespace {

TEST(OnePoleFilter, RampLagsByTheAnalogueTimeConstant) {
  // tau y' = x − y with x = t settles to y = t − tau; the first-order-hold discretisation is
  // exact for a ramp, so the only error is the initial transient e^{-t/tau} (gone after 40
  // tau: 4e-18) and rounding (~1e-15 of t).
  constexpr double kTolerance = 1e-12;
  constexpr double kFc = 50.0, kDt = 1e-3;
  const double tau = 1.0 / (2.0 * std::numbers::pi * kFc);
  OnePoleFilter f;
  f.Configure(kFc, kDt, true);
  f.Reset(0.0);
  double y = 0.0;
  for (int n = 1; n <= 200; ++n) y = f.Step(n * kDt);
  EXPECT_NEAR(y, 200 * kDt - tau, kTolerance);
  OnePoleFilter off;
  off.Configure(kFc, kDt, false);
  EXPECT_EQ(off.Step(3.5), 3.5);
}

TEST(OnePoleNoise, UnfilteredWhiteNoiseIsBandLimitedByTheSampleRate) {
  OnePoleNoise n;
  n.Configure(2.0, 50.0, 1e-3, false);
  EXPECT_NEAR(n.rms(), 2.0 * std::sqrt(500.0), 1e-12);
  n.Configure(2.0, 50.0, 1e-3, true);
  EXPECT_NEAR(n.rms(), 2.0 * std::sqrt(std::numbers::pi * 50.0 / 2.0), 1e-12);
}

TEST(AdcParams, QuantisesToCodesAndClips) {
  AdcParams adc;
  const double lsb = adc.lsb_v();
  EXPECT_EQ(adc.Quantise(0.3 * lsb), 0.0);
  EXPECT_EQ(adc.Quantise(1.7 * lsb), 2.0 * lsb);
  EXPECT_EQ(adc.Quantise(12.0), 8191.0 * lsb);
  EXPECT_EQ(adc.Quantise(-12.0), -8192.0 * lsb);
}

TEST(OutOfPlane, CancelsInTheMeanOfBothFacesAndShowsInTheirDifference) {
  // accel_8orient with only the out-of-plane term on: per face, the mean over the 8
  // orientations is O + c·(±cos b) (the in-plane cosine averages out up to the ±0.5°
  // orientation jitter: 0.145 V/g · sin(0.5°) · 0.009 rad / sqrt(8) ≈ 4 µV); 2e-5 V.
  constexpr double kMeanTolerance = 2e-5;
  ScenarioOptions o;
  o.name = "accel_8orient";
  o.seed = 10;
  Imperfections imp = Imperfections::Ideal();
  imp.out_of_plane = true;
  o.imperfections = imp;
  auto sim = Simulator::Create(o).value();
  std::vector<Sample> samples;
  Sample s;
  while (sim.Next(&s)) samples.push_back(s);
  const auto& holds = sim.truth()["table"]["holds"];
  const double b = sim.truth()["table"]["tilt_rad"];
  for (int k = 0; k < 2; ++k) {
    Vec2 up = Vec2::Zero(), down = Vec2::Zero();
    for (const auto& h : holds) {
      const double t_mid = 0.5 * (h["t0_s"].get<double>() + h["t1_s"].get<double>());
      const Vec2 v = samples[static_cast<std::size_t>(t_mid * sim.rate_hz())].accel[k];
      (h["face"] == "up" ? up : down) += v / 8.0;
    }
    const auto& p = sim.spec().accel[k];
    EXPECT_LT((0.5 * (up + down) - p.bias_v).cwiseAbs().maxCoeff(), kMeanTolerance);
    EXPECT_LT((0.5 * (up - down) - p.out_of_plane_v_per_g * std::cos(b)).cwiseAbs().maxCoeff(),
              kMeanTolerance);
    EXPECT_GT(p.out_of_plane_v_per_g.cwiseAbs().minCoeff(), 0.004 * 0.145);
  }
}

}  // namespace
}  // namespace accelpos::sim
