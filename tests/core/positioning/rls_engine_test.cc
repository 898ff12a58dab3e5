// The streaming least squares ("rls") through the offline driver on simulated recordings.
#include "core/positioning/rls_engine.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <random>

#include "core/positioning/engine_runner.h"
#include "core/sim/simulator.h"
#include "tests/core/positioning/engines_testing.h"

namespace accelpos::positioning {
namespace {

using testing::WorstRelativeError;

TEST(RlsEngine, OptionsRejectNegativeVariance) {
  RlsEngineOptions o;
  o.alpha_noise_variance = -1.0;
  EXPECT_FALSE(RlsEngine::Create(o).ok());
}

TEST(RlsEngine, NoEstimateBeforeMinimumSamples) {
  auto e = RlsEngine::Create({});
  ASSERT_TRUE(e.ok());
  RlsSample s;
  s.omega_sq_rad2_s2 = 1.0;
  s.alpha_rad_s2 = 1.0;
  for (int i = 0; i < 50; ++i) e->Push(s);
  EXPECT_FALSE(e->Estimate().valid);
}

// Sample i (1 kHz) of a 0.7 Hz, 1.2 rad/s swing with exact §3 forces for l and r, plus a
// residual on both force terms.
RlsSample SwingSample(int i, const Vec2& l, const Vec2& r, const Vec2& residual = Vec2::Zero()) {
  const double t = i * 1e-3;
  const double omega = 1.2 * std::sin(2.0 * M_PI * 0.7 * t);
  RlsSample s;
  s.omega_sq_rad2_s2 = omega * omega;
  s.alpha_rad_s2 = 1.2 * 2.0 * M_PI * 0.7 * std::cos(2.0 * M_PI * 0.7 * t);
  Mat2 k;
  k << -s.omega_sq_rad2_s2, -s.alpha_rad_s2, s.alpha_rad_s2, -s.omega_sq_rad2_s2;
  s.d_mps2 = k * l + residual;
  s.s_minus_g_mps2 = k * r + residual;
  return s;
}

// Exact kinematics (no smoother, no noise): l and r are recovered to rounding.
TEST(RlsEngine, ExactKinematicsRecoverGeometry) {
  auto e = RlsEngine::Create({});
  ASSERT_TRUE(e.ok());
  const Vec2 l(0.43, -0.06), r(0.21, 0.62);
  for (int i = 0; i < 5000; ++i) e->Push(SwingSample(i, l, r));
  const EngineEstimate est = e->Estimate();
  ASSERT_TRUE(est.valid);
  constexpr double kRoundingTolerance_m = 1e-12;  // sums of 5000 exact products
  EXPECT_NEAR((est.l_in_a1 - l).norm(), 0.0, kRoundingTolerance_m);
  EXPECT_NEAR((est.r_in_a1 - r).norm(), 0.0, kRoundingTolerance_m);
}

// Discount (a calibration change, engine_runner.h): the estimate stands until new samples
// arrive (ratios of sums scaled alike: to rounding), its variance grows by 1/fraction, and new
// samples then count 1/fraction times as much: after the discount, samples of a different
// geometry pull the estimate towards it by their weight share.
TEST(RlsEngine, DiscountKeepsTheEstimateWidensItsVarianceAndFavoursNewSamples) {
  RlsEngineOptions o;
  o.alpha_noise_variance = 0.01;
  auto e = RlsEngine::Create(o);
  ASSERT_TRUE(e.ok());
  auto push = [&](const Vec2& l, const Vec2& r, int from, int n) {
    for (int i = from; i < from + n; ++i) {
      const double t = i * 1e-3;
      // A residual that is not in the model (so the variance is not zero).
      e->Push(SwingSample(i, l, r, Vec2(0.01 * std::sin(37.0 * t), 0.01 * std::cos(53.0 * t))));
    }
  };
  const Vec2 l(0.43, -0.06), r(0.21, 0.62);
  push(l, r, 0, 5000);
  const EngineEstimate before = e->Estimate();
  e->Discount(0.25);
  const EngineEstimate after = e->Estimate();
  ASSERT_TRUE(before.valid && after.valid);
  constexpr double kRounding = 1e-12;
  EXPECT_NEAR((after.l_in_a1 - before.l_in_a1).norm(), 0.0, kRounding);
  EXPECT_NEAR((after.r_in_a1 - before.r_in_a1).norm(), 0.0, kRounding);
  EXPECT_NEAR(after.cov_rl(3, 3) / before.cov_rl(3, 3), 4.0, 1e-9);
  // 5000 samples of a geometry 1 cm longer: with the old ones at a quarter of their weight
  // (the excitation of both stretches is the same full cycles), the estimate moves 4/5 of the
  // way; undiscounted it would move half of it. Without the errors-in-variables term here,
  // which would scale the whole estimate (there is no alpha noise in these samples).
  e = RlsEngine::Create({});
  ASSERT_TRUE(e.ok());
  push(l, r, 0, 5000);
  e->Discount(0.25);
  const Vec2 l2 = l * (1.0 + 0.01 / l.norm());
  push(l2, r, 5000, 5000);
  const double moved = (e->Estimate().l_in_a1 - l).norm() / (l2 - l).norm();
  EXPECT_NEAR(moved, 0.8, 0.02);  // the stretches' excitations differ by a part in 1e3
}

// The reported sd against the scatter of the estimates over kRuns runs of 20 s of the swing
// with AR(1) residuals (marginal sd 0.05 m/s² per axis): white (rho 0), and correlated as
// the smoother makes them (rho 0.99, tau = 199, a correlation time of 0.1 s at 1 kHz, within
// the default 602-sample blocks). The ratio of the RMS reported sd to the sd of the estimates
// over the runs is 1 when the uncertainty is right; with kRuns = 40 the scatter's sd is known
// to ±11 % (1/sqrt(2·40)), the batch means' long-run variance from 33 blocks to ±25 % in
// variance (±12 % in sd), so 0.65–1.5 holds both at over 2 sd (measured 1.03 and 0.97). The
// 32-lag sum used before expects 1 + 2 Σ_{k≤32} 0.99^k ≈ 56 for tau 199: a ratio of ≈ 0.53.
TEST(RlsEngine, ReportedSdMatchesTheScatterWithCorrelatedResiduals) {
  constexpr int kRuns = 40;
  constexpr int kSamples = 20'000;
  const Vec2 l(0.43, -0.06), r(0.21, 0.62);
  for (double rho : {0.0, 0.99}) {
    SCOPED_TRACE(rho);
    std::mt19937_64 rng(static_cast<std::uint64_t>(1000 * rho) + 5);
    std::normal_distribution<double> unit(0.0, 1.0);
    double sum_lx = 0.0, sum_lx2 = 0.0, sum_var = 0.0;
    for (int run = 0; run < kRuns; ++run) {
      auto e = RlsEngine::Create({});
      ASSERT_TRUE(e.ok());
      Vec2 z(unit(rng), unit(rng));
      for (int i = 0; i < kSamples; ++i) {
        z = rho * z + std::sqrt(1.0 - rho * rho) * Vec2(unit(rng), unit(rng));
        e->Push(SwingSample(i, l, r, 0.05 * z));
      }
      const EngineEstimate est = e->Estimate();
      ASSERT_TRUE(est.valid);
      sum_lx += est.l_in_a1.x();
      sum_lx2 += est.l_in_a1.x() * est.l_in_a1.x();
      sum_var += est.cov_rl(2, 2);
    }
    const double mean = sum_lx / kRuns;
    const double scatter_sd = std::sqrt((sum_lx2 - kRuns * mean * mean) / (kRuns - 1));
    const double reported_sd = std::sqrt(sum_var / kRuns);
    std::printf("rho %.2f: reported sd %.3g m, scatter %.3g m, ratio %.3f\n", rho, reported_sd,
                scatter_sd, reported_sd / scatter_sd);
    EXPECT_GT(reported_sd / scatter_sd, 0.65);
    EXPECT_LT(reported_sd / scatter_sd, 1.5);
  }
}

// Ideal recording through the whole driver (conversion, five streaming smoothers, delay line,
// psi): every term is smoothed alike, so the residue is the central difference's gain error
// and the sample-level psi integration (measured 5e-6); 1e-4 leaves a margin of 20. Before
// the forces were smoothed too, the same data gave +1.5e-3: this test catches that.
TEST(RlsEngine, IdealThesisRecoveredThroughDriver) {
  const auto sim = testing::SimulateScenario("thesis", 11, /*ideal=*/true, 40.0);
  auto run = RunEngineOnRecording(sim.recording, sim.true_calibration, EngineKind::kRls);
  ASSERT_TRUE(run.ok()) << run.status().ToString();
  constexpr double kIdealTolerance = 1e-4;
  EXPECT_LT(WorstRelativeError(run->result, sim.truth), kIdealTolerance);
}

// Noisy thesis (datasheet noise, 14-bit ADC, sensor filters) with the true calibration and the
// in-session refinement off (this is the least squares itself; the refinement, which moves even
// a true calibration by its own resolution, is streaming_refinement_test.cc's): measured worst
// errors 0.004 % (seed 1) and 0.07 % (seed 5) with sigma(|A1A2|) ≈ 0.4–0.5 mm (≈ 0.1 %; 0.3 mm
// before the batch means, rls_engine.h); 0.5 % is the best-engine target on thesis and
// ≈ 5 sigma. The perturbed calibration's error
// with the refinement on (0.28 %, 0.27 %) is printed, not asserted.
TEST(RlsEngine, NoisyThesisTrueCalibrationWithinHalfPercent) {
  constexpr double kTrueCalibrationTolerance = 0.005;
  for (std::uint64_t seed : {1, 5}) {
    const auto sim = testing::SimulateScenario("thesis", seed, /*ideal=*/false);
    EngineRunOptions unrefined;
    unrefined.refine_calibration = false;
    auto run =
        RunEngineOnRecording(sim.recording, sim.true_calibration, EngineKind::kRls, unrefined);
    ASSERT_TRUE(run.ok()) << run.status().ToString();
    const double worst = WorstRelativeError(run->result, sim.truth);
    auto pert = RunEngineOnRecording(sim.recording, sim.perturbed_calibration, EngineKind::kRls);
    ASSERT_TRUE(pert.ok()) << pert.status().ToString();
    std::printf("rls seed %d: worst %.4f (perturbed %.4f); sigma l %.2g m; %s\n",
                static_cast<int>(seed), worst, WorstRelativeError(pert->result, sim.truth),
                run->result.sigma.distance_a1_a2_m.value_or(-1.0), run->summary.message.c_str());
    EXPECT_LT(worst, kTrueCalibrationTolerance);
  }
}

}  // namespace
}  // namespace accelpos::positioning
