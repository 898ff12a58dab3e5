#include "core/signal/static_detector.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "tests/core/filter/filter_testing.h"

namespace accelpos::signal {
namespace {

using filter::testing::Hold;
using filter::testing::RunScenario;
using filter::testing::TrueHolds;

// 14-bit ADC over ±10 V (scenarios.md).
constexpr double kAdcStepV = 20.0 / 16384.0;
// Gyro white noise 0.04 °/s/√Hz × 25 mV/(°/s) (scenarios.md); the mean over the 0.25 s
// window has σ = density/sqrt(2·0.25 s) = 1.4 mV; threshold 5σ plus the 2.5 Hz error's
// amplitude (0.05 °/s = 1.25 mV), which a 0.25 s mean does not remove.
constexpr double kGyroDensityVPerRtHz = 1e-3;
constexpr double kGyroMeanThresholdV = 5.0 * kGyroDensityVPerRtHz / 0.70710678 + 1.25e-3;
// Holds shorter than this are not required to be found: min_duration_s (0.5 s) plus the
// window (0.25 s) at each end.
constexpr double kMinFindableHoldS = 1.5;
// A detected period starts at the first quiet window: the tail of a minimum-jerk move (rate
// ∝ x², x the distance to the end) stays under the variance threshold for its last few
// tenths of a second, so the detected begin may lie that much before the true hold (and
// after, by the window, once the move is quiet enough).
constexpr double kBeginToleranceS = 0.6;
// The end is detected when the variance of the onset exceeds 6× the noise: the same quintic
// ramp, so the same bound, plus the W/2 back-off.
constexpr double kEndToleranceS = 0.6;

StaticDetectorOptions VoltsOptions(double rate_hz) {
  StaticDetectorOptions o;
  o.sample_rate_hz = rate_hz;
  o.accel_adc_step = kAdcStepV;
  o.gyro_adc_step = kAdcStepV;
  o.gyro_mean_threshold = kGyroMeanThresholdV;
  return o;
}

void ExpectHoldsFound(const std::vector<StaticPeriod>& periods, const std::vector<Hold>& holds,
                      double duration_s) {
  for (const Hold& h : holds) {
    if (h.t1_s - h.t0_s < kMinFindableHoldS) continue;
    const auto it = std::find_if(periods.begin(), periods.end(), [&](const StaticPeriod& p) {
      return p.t_begin_s < h.t1_s && p.t_end_s > h.t0_s;
    });
    ASSERT_NE(it, periods.end()) << "hold [" << h.t0_s << ", " << h.t1_s << "] not found";
    EXPECT_NEAR(it->t_begin_s, h.t0_s, kBeginToleranceS) << "hold at " << h.t0_s;
    // The last hold ends with the recording.
    const double t1 = std::min(h.t1_s, duration_s);
    EXPECT_NEAR(it->t_end_s, t1, kEndToleranceS) << "hold at " << h.t0_s;
  }
  // No false static period: each lies within a true hold (extended by the tolerances).
  for (const StaticPeriod& p : periods) {
    const bool inside = std::any_of(holds.begin(), holds.end(), [&](const Hold& h) {
      return p.t_begin_s >= h.t0_s - kBeginToleranceS && p.t_end_s <= h.t1_s + kEndToleranceS;
    });
    EXPECT_TRUE(inside) << "period [" << p.t_begin_s << ", " << p.t_end_s
                        << "] is not within a hold";
  }
}

TEST(StaticDetector, CwCcwPairsHoldsFoundWithinTolerance) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    SCOPED_TRACE(seed);
    const auto sim = RunScenario("cw_ccw_pairs", seed, RawUnits::kVolts);
    const auto& rec = sim.recording;
    auto r = DetectStaticPeriods(rec.samples, rec.header.channels,
                                 VoltsOptions(sim.truth.at("rate_hz")));
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_EQ(r->periods.size(), 7u);  // a leading hold and one after each of 6 rotations
    ExpectHoldsFound(r->periods, TrueHolds(sim.truth), sim.truth.at("duration_s"));
  }
}

TEST(StaticDetector, ThesisNoFalseStaticDuringSwings) {
  // The thesis motion ends its oscillations with long quintic tapers, during which the rate
  // fades below what any detector can see (0.3 °/s = the gyro mean threshold): the begin of a
  // hold is then ill-defined, so here "no false static" is judged by the true rate: inside a
  // detected period it never exceeds 1 °/s (3× the mean threshold, allowing for the window's
  // averaging), and every hold is covered up to kEndToleranceS at each end.
  constexpr double kMaxTrueRateInStaticRadS = 1.0 * M_PI / 180.0;
  for (std::uint64_t seed : {4u, 5u}) {
    SCOPED_TRACE(seed);
    sim::ScenarioOptions so;
    so.name = "thesis";
    so.seed = seed;
    auto simulator = sim::Simulator::Create(so);
    ASSERT_TRUE(simulator.ok());
    const auto sim = RunScenario("thesis", seed, RawUnits::kVolts);
    const auto& rec = sim.recording;
    auto r = DetectStaticPeriods(rec.samples, rec.header.channels,
                                 VoltsOptions(sim.truth.at("rate_hz")));
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    for (const StaticPeriod& p : r->periods) {
      double max_rate = 0.0;
      for (std::int64_t i = p.begin_index; i <= p.end_index; ++i) {
        max_rate =
            std::max(max_rate, std::abs(simulator->TrueMotion(rec.samples[i].t_s).omega_rad_s));
      }
      EXPECT_LE(max_rate, kMaxTrueRateInStaticRadS)
          << "period [" << p.t_begin_s << ", " << p.t_end_s << "] rate at begin "
          << simulator->TrueMotion(p.t_begin_s).omega_rad_s << " end "
          << simulator->TrueMotion(p.t_end_s).omega_rad_s << " mid "
          << simulator->TrueMotion(0.5 * (p.t_begin_s + p.t_end_s)).omega_rad_s;
    }
    const double duration = sim.truth.at("duration_s");
    for (const Hold& h : TrueHolds(sim.truth)) {
      if (h.t1_s - h.t0_s < kMinFindableHoldS) continue;
      const double t1 = std::min(h.t1_s, duration);
      const bool covered = std::any_of(r->periods.begin(), r->periods.end(), [&](const auto& p) {
        return p.t_begin_s <= h.t0_s + kBeginToleranceS && p.t_end_s >= t1 - kEndToleranceS;
      });
      EXPECT_TRUE(covered) << "hold [" << h.t0_s << ", " << h.t1_s << "] not covered";
    }
  }
}

TEST(StaticDetector, MeanGyroIsTheFreshOffset) {
  const auto sim = RunScenario("cw_ccw_pairs", 1, RawUnits::kVolts);
  const auto& rec = sim.recording;
  auto r =
      DetectStaticPeriods(rec.samples, rec.header.channels, VoltsOptions(sim.truth.at("rate_hz")));
  ASSERT_TRUE(r.ok());
  const GyroCalibration& g = *sim.true_calibration.gyro;
  // White noise 1 mV/√Hz (0.04 °/s/√Hz × 25 mV/(°/s)) averaged over ≥ 2 s: σ ≈ 0.5 mV; the
  // 2.5 Hz error (1.25 mV) averages below 0.1 mV. 2 mV is 4σ.
  constexpr double kFreshOffsetTolV = 2e-3;
  for (const StaticPeriod& p : r->periods) {
    const double t_mid = 0.5 * (p.t_begin_s + p.t_end_s);
    EXPECT_NEAR(p.mean_gyro, g.offset + g.offset_drift_per_s * t_mid, kFreshOffsetTolV)
        << "period at " << p.t_begin_s;
    EXPECT_TRUE(p.mean_accel[0].allFinite());
    EXPECT_TRUE(std::isfinite(p.mean_encoder_rad));
  }
}

TEST(StaticDetector, StreamingEmitsEachPeriodWhenItEnds) {
  const auto sim = RunScenario("cw_ccw_pairs", 2, RawUnits::kVolts);
  const auto& rec = sim.recording;
  const StaticDetectorOptions o = VoltsOptions(sim.truth.at("rate_hz"));
  auto batch = DetectStaticPeriods(rec.samples, rec.header.channels, o);
  auto streaming = StreamingStaticDetector::Create(o, rec.header.channels);
  ASSERT_TRUE(batch.ok() && streaming.ok());
  std::vector<StaticPeriod> got;
  StaticPeriod p;
  for (std::size_t i = 0; i < rec.samples.size(); ++i) {
    if (streaming->Push(rec.samples[i], &p)) {
      // Emitted at most W/2 + 1 samples after its end.
      EXPECT_LE(static_cast<std::int64_t>(i) - p.end_index, o.window_samples() / 2 + 1);
      got.push_back(p);
    }
  }
  if (streaming->Finish(&p)) got.push_back(p);
  ASSERT_EQ(got.size(), batch->periods.size());
  for (std::size_t k = 0; k < got.size(); ++k) {
    EXPECT_EQ(got[k].begin_index, batch->periods[k].begin_index);
    EXPECT_EQ(got[k].end_index, batch->periods[k].end_index);
  }
}

TEST(StaticDetector, RunningVarianceSafeWithLargeOffset) {
  // A constant 1e6 + white noise of unit variance: naive Σx² − (Σx)²/n would lose every
  // digit; the shifted, periodically recomputed sums keep the variance.
  ChannelSet ch;
  ch.gyro = true;
  StaticDetectorOptions o;
  o.sample_rate_hz = 100.0;
  o.window_s = 1.0;
  o.use_accel = false;
  o.gyro_noise_variance = 1.0;
  o.min_duration_s = 0.0;
  auto d = StreamingStaticDetector::Create(o, ch);
  ASSERT_TRUE(d.ok());
  sim::SimRng rng(7);
  StaticPeriod p;
  int emitted = 0;
  for (int i = 0; i < 200000; ++i) {
    Sample s;
    s.t_s = i / 100.0;
    s.gyro = 1e6 + rng.Gaussian();
    emitted += d->Push(s, &p) ? 1 : 0;
  }
  EXPECT_EQ(emitted, 0);  // never left the static state
  ASSERT_TRUE(d->Finish(&p));
  EXPECT_EQ(p.begin_index, o.window_samples() / 2);  // given variances: no estimation period
  // Mean of 2e5 unit-variance samples: σ = 0.0022; 0.02 is 9σ.
  constexpr double kMeanTol = 0.02;
  EXPECT_NEAR(p.mean_gyro, 1e6, kMeanTol);
}

TEST(StaticDetector, OptionsValidated) {
  StaticDetectorOptions o;
  o.exit_factor = 1.0;
  EXPECT_FALSE(o.Validate().ok());
  o = {};
  o.use_accel = o.use_gyro = false;
  EXPECT_FALSE(o.Validate().ok());
  ChannelSet none;
  EXPECT_FALSE(StreamingStaticDetector::Create(StaticDetectorOptions{}, none).ok());
}

}  // namespace
}  // namespace accelpos::signal
