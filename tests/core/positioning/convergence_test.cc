#include "core/positioning/convergence.h"

#include <gtest/gtest.h>

namespace accelpos::positioning {
namespace {

// Wilson–Hilferty is accurate to < 0.1 % of the quantile for k ≥ 10 (Johnson, Kotz &
// Balakrishnan); reference values from scipy.stats.chi2.ppf: 124.342 (k = 100, 95 %) and
// 1308.79 (k = 1000, 0.1 % upper tail... 1 − 1e-3).
constexpr double kWilsonHilfertyRelativeTolerance = 1e-3;

TEST(ChiSquareUpperQuantile, MatchesScipyValues) {
  EXPECT_NEAR(ChiSquareUpperQuantile(100, 0.05), 124.342,
              kWilsonHilfertyRelativeTolerance * 124.342);
}

EngineEstimate Estimate(double scale, double sigma) {
  EngineEstimate e;
  e.valid = true;
  e.l_in_a1 = scale * Vec2(0.436, -0.059);
  e.r_in_a1 = scale * Vec2(0.218, 0.622);
  e.cov_rl = sigma * sigma * Mat4::Identity();
  return e;
}

TEST(ConvergenceMonitor, GoesFromInsufficientExcitationToConvergedAfterTenSecondsOfMotion) {
  auto m = ConvergenceMonitor::Create();
  ASSERT_TRUE(m.ok());
  EXPECT_EQ(m->state(), ConvergenceState::kWaitingForStatic);
  EngineSample s;
  s.omega_rad_s = 1.0;
  s.alpha_rad_s2 = 0.0;  // E grows by 1 (rad/s²)²·s per second
  const double dt = 1e-3;
  double t = 0.0;
  // 0.5 s of motion: E = 0.5 < 1.
  for (int i = 0; i < 500; ++i) m->PushSample(s, dt, -1.0);
  EXPECT_EQ(m->Update(t, Estimate(1.0, 1e-4)), ConvergenceState::kInsufficientExcitation);
  // Static time does not advance the stability clock.
  EngineSample still;
  still.is_static = true;
  for (int i = 0; i < 20000; ++i) m->PushSample(still, dt, -1.0);
  EXPECT_NEAR(m->motion_time_s(), 0.5, 1e-9);
  // Motion with a stable, precise estimate: converged once 10 s of motion are covered.
  for (int k = 1; k <= 12; ++k) {
    for (int i = 0; i < 1000; ++i) m->PushSample(s, dt, -1.0);
    t += 1.0;
    const ConvergenceState st = m->Update(t, Estimate(1.0, 1e-4));
    if (k < 10) {
      EXPECT_EQ(st, ConvergenceState::kConverging) << k;
    }
  }
  EXPECT_EQ(m->state(), ConvergenceState::kConverged);
  EXPECT_GT(m->converged_since_s(), 0.0);
  // A large sigma breaks convergence.
  EXPECT_EQ(m->Update(t + 1, Estimate(1.0, 0.05)), ConvergenceState::kConverging);
}

TEST(ConvergenceMonitor, InconsistentInnovationsMarkDivergedOnlyWhenConverged) {
  ConvergenceOptions o;
  o.nis_window = 100;
  auto m = ConvergenceMonitor::Create(o);
  ASSERT_TRUE(m.ok());
  EngineSample s;
  s.omega_rad_s = 1.0;
  double t = 0.0;
  bool fired = false;
  for (int k = 0; k < 15; ++k) {
    for (int i = 0; i < 1000; ++i) fired |= m->PushSample(s, 1e-3, 5.0);  // consistent NIS
    m->Update(t += 1.0, Estimate(1.0, 1e-4));
  }
  EXPECT_FALSE(fired);
  ASSERT_EQ(m->state(), ConvergenceState::kConverged);
  for (int i = 0; i < 200 && !fired; ++i) fired = m->PushSample(s, 1e-3, 500.0);
  EXPECT_TRUE(fired);
  EXPECT_EQ(m->state(), ConvergenceState::kDiverged);
  EXPECT_EQ(m->slips_detected(), 1);
  EXPECT_EQ(m->Update(t + 1.0, Estimate(1.0, 1e-4)), ConvergenceState::kDiverged);
}

}  // namespace
}  // namespace accelpos::positioning
