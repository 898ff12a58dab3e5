#include "core/positioning/convergence.h"

#include <gtest/gtest.h>

#include <random>

#include "core/common/archive.h"

namespace accelpos::positioning {
namespace {

// Reference values from scipy.stats.chi2.ppf, printed to 3 decimals: the tolerance is their
// rounding (the quantile itself is exact to ~1e-12, core/noise/chi2.h).
constexpr double kScipyRounding = 5e-4;

TEST(ChiSquareUpperQuantile, MatchesScipyValuesInBothTails) {
  EXPECT_NEAR(ChiSquareUpperQuantile(100, 0.05), 124.342, kScipyRounding);  // ppf(0.95, 100)
  EXPECT_NEAR(ChiSquareUpperQuantile(200, 0.025), 241.058, kScipyRounding);
  // p > 1/2: the lower bound of a two-sided 95 % NEES interval (the earlier approximation
  // clamped its normal quantile at 0 here and returned 3.99·200 instead of 3.25·200).
  EXPECT_NEAR(ChiSquareUpperQuantile(200, 0.975), 162.728, kScipyRounding);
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

// An estimate every sample: 12 000 estimates over 12 s of motion. The history is bucketed by
// motion time (history_bucket_s), so it still reaches 10 s back (a ring of 8192 estimates did
// not, and never converged), and a move inside the window still counts: a 2 % step 5 s back
// keeps the state converging until the window has passed it.
TEST(ConvergenceMonitor, EstimatesEverySampleStillCoverTheStabilityWindow) {
  auto m = ConvergenceMonitor::Create();
  ASSERT_TRUE(m.ok());
  EngineSample s;
  s.omega_rad_s = 1.0;  // E grows by 1 (rad/s²)²·s per second
  const double dt = 1e-3;
  double t = 0.0;
  for (int i = 0; i < 12000; ++i) {
    t += dt;
    m->PushSample(s, dt, -1.0);
    m->Update(t, Estimate(1.0, 1e-4));
  }
  EXPECT_EQ(m->state(), ConvergenceState::kConverged);
  // A 2 % step of the geometry, then 9 s of the new value: still within one window of it.
  for (int i = 0; i < 9000; ++i) {
    t += dt;
    m->PushSample(s, dt, -1.0);
    ASSERT_EQ(m->Update(t, Estimate(1.02, 1e-4)), ConvergenceState::kConverging) << i;
  }
  // 1.1 s more (the window plus more than its bucket): converged again.
  for (int i = 0; i < 1100; ++i) {
    t += dt;
    m->PushSample(s, dt, -1.0);
    m->Update(t, Estimate(1.02, 1e-4));
  }
  EXPECT_EQ(m->state(), ConvergenceState::kConverged);
}

// A monitor (NIS window 100, the NIS test's persistence `persist` samples) brought to converged
// by 15 s of moving samples with consistent innovations (NIS 5, χ²(5)'s mean) and a steady
// estimate; `t_s` gets the time reached.
ConvergenceMonitor ConvergedMonitor(double* t_s, int persist = 100) {
  ConvergenceOptions o;
  o.nis_window = 100;
  o.nis_persist_samples = persist;
  auto m = ConvergenceMonitor::Create(o);
  EXPECT_TRUE(m.ok());
  EngineSample moving;
  moving.omega_rad_s = 1.0;
  *t_s = 0.0;
  bool fired = false;
  for (int k = 0; k < 15; ++k) {
    for (int i = 0; i < 1000; ++i) fired |= m->PushSample(moving, 1e-3, 5.0);
    m->Update(*t_s += 1.0, Estimate(1.0, 1e-4));
  }
  EXPECT_FALSE(fired);
  EXPECT_EQ(m->state(), ConvergenceState::kConverged);
  return std::move(m).value();
}

TEST(ConvergenceMonitor, InconsistentInnovationsMarkDivergedOnlyWhenConverged) {
  double t = 0.0;
  auto m = ConvergedMonitor(&t);
  ASSERT_EQ(m.state(), ConvergenceState::kConverged);
  EngineSample s;
  s.omega_rad_s = 1.0;
  bool fired = false;
  for (int i = 0; i < 200 && !fired; ++i) fired = m.PushSample(s, 1e-3, 500.0);
  EXPECT_TRUE(fired);
  EXPECT_EQ(m.state(), ConvergenceState::kDiverged);
  EXPECT_EQ(m.slips_detected(), 1);
  EXPECT_EQ(m.Update(t + 1.0, Estimate(1.0, 1e-4)), ConvergenceState::kDiverged);
}

// The NIS mean must stay above its threshold for nis_persist_samples more moving samples: a
// burst shorter than that (the start of a large move) is no divergence, a lasting one is.
TEST(ConvergenceMonitor, InconsistentInnovationsMustPersistToMarkDiverged) {
  double t = 0.0;
  auto m = ConvergedMonitor(&t, 300);
  EngineSample s;
  s.omega_rad_s = 1.0;
  bool fired = false;
  // 150 samples of NIS 500: the window's mean (threshold ≈ 20) is above from the burst's ~4th
  // sample until ~4 of them are left in the window, ~96 samples after it: ≈ 240 < 300.
  for (int i = 0; i < 150; ++i) fired |= m.PushSample(s, 1e-3, 500.0);
  for (int i = 0; i < 1000; ++i) fired |= m.PushSample(s, 1e-3, 5.0);
  EXPECT_FALSE(fired);
  EXPECT_EQ(m.slips_detected(), 0);
  EXPECT_EQ(m.Update(t + 1.0, Estimate(1.0, 1e-4)), ConvergenceState::kConverged);
  // A lasting one fires once the mean has been above it for the persistence.
  int samples = 0;
  while (!fired && samples < 1000) {
    fired = m.PushSample(s, 1e-3, 500.0);
    ++samples;
  }
  EXPECT_TRUE(fired);
  EXPECT_GT(samples, 300);  // the persistence
  EXPECT_LT(samples, 320);  // plus the few samples the window's mean needs to pass
}

// A hold says nothing of the geometry (omega = alpha = 0 leave l and r out of every
// measurement), so its innovations — there the calibration's gravity residue, not a slip — stay
// out of the NIS test: a converged filter's distances must not be re-opened by a hold (short_arm
// seed 10: a false alarm in the last hold of the recording left it 400 % off), while the same
// innovations in motion still fire.
TEST(ConvergenceMonitor, InnovationsOfAHoldDoNotMarkDiverged) {
  double t = 0.0;
  auto m = ConvergedMonitor(&t);
  ASSERT_EQ(m.state(), ConvergenceState::kConverged);
  EngineSample hold;
  hold.is_static = true;
  bool fired = false;
  for (int i = 0; i < 1000; ++i) fired |= m.PushSample(hold, 1e-3, 500.0);
  EXPECT_FALSE(fired);
  EXPECT_EQ(m.Update(t += 1.0, Estimate(1.0, 1e-4)), ConvergenceState::kConverged);
  EXPECT_EQ(m.slips_detected(), 0);
  EngineSample moving;
  moving.omega_rad_s = 1.0;
  for (int i = 0; i < 200 && !fired; ++i) fired = m.PushSample(moving, 1e-3, 500.0);
  EXPECT_TRUE(fired);
}

// The jump test (convergence.h) on synthetic innovations of a converged filter: with
// H_dl = −omega² I (omega = 1 rad/s, alpha = 0) and S_dd = sigma² I, white innovations give
// T ~ χ²(2) (threshold 20 × 27.6: never reached by 20 s of them, a 1e-6 tail per test),
// while a jump of l by 5 cm adds H_dl Δ to every innovation: T ≈ |Δ|² · 2000 / sigma² = 2000
// over a full window, so it fires within the window plus the 1 s persistence.
TEST(ConvergenceMonitor, JumpTestFiresOnACoherentJumpOfLNotOnWhiteInnovations) {
  ConvergenceOptions o;
  o.jump_test = true;
  auto m = ConvergenceMonitor::Create(o);
  ASSERT_TRUE(m.ok());
  EngineSample s;
  s.omega_rad_s = 1.0;
  const double sigma = 0.05;  // m/s², the thesis accelerometers' difference noise
  const Mat2 h = -Mat2::Identity();
  const Mat2 s_inv = Mat2::Identity() / (sigma * sigma);
  const Mat2 info = h.transpose() * s_inv * h;
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, sigma);
  auto push = [&](const Vec2& jump) {
    const Vec2 nu = h * jump + Vec2(noise(rng), noise(rng));
    const Vec2 score = h.transpose() * s_inv * nu;
    return m->PushSample(s, 1e-3, 5.0, &score, &info);
  };
  bool fired = false;
  double t = 0.0;
  for (int k = 0; k < 20; ++k) {
    for (int i = 0; i < 1000; ++i) fired |= push(Vec2::Zero());
    m->Update(t += 1.0, Estimate(1.0, 1e-4));
  }
  EXPECT_FALSE(fired);
  ASSERT_EQ(m->state(), ConvergenceState::kConverged);
  EXPECT_GT(m->last_jump_statistic(), 0.0);
  EXPECT_LT(m->last_jump_statistic(), m->jump_threshold());
  int samples = 0;
  while (!fired && samples < 5000) {
    fired = push(Vec2(0.03, -0.04));
    ++samples;
  }
  EXPECT_TRUE(fired);
  EXPECT_LE(samples, 2000 + 1000);  // the window, then the persistence
  EXPECT_EQ(m->state(), ConvergenceState::kDiverged);
  EXPECT_EQ(m->slips_detected(), 1);
}

// A checkpoint of the monitor in mid-stream, with the jump test's rings wrapped (their storage
// rotated): restored into a fresh monitor, the same further innovations give bit-identical
// statistics and the same checkpoint bytes. (The window's sum once ran in storage order, which
// a restore rebuilds oldest-first: the sums then differed in their last bits.)
TEST(ConvergenceMonitor, ARestoredMonitorContinuesBitIdentically) {
  ConvergenceOptions o;
  o.jump_test = true;
  auto a = ConvergenceMonitor::Create(o);
  ASSERT_TRUE(a.ok());
  EngineSample s;
  s.omega_rad_s = 1.0;
  std::mt19937_64 rng(11);
  auto push = [&](ConvergenceMonitor* m, std::mt19937_64* g) {
    std::normal_distribution<double> n(0.0, 1.0);
    const Vec2 score(n(*g), n(*g));
    Mat2 info;
    info << 1.0 + 0.1 * std::abs(n(*g)), 0.01 * n(*g), 0.0, 1.0 + 0.1 * std::abs(n(*g));
    info(1, 0) = info(0, 1);
    return m->PushSample(s, 1e-3, 5.0 + n(*g), &score, &info);
  };
  double t = 0.0;
  // 23.37 s: the 20-block ring and the delay line have wrapped, the cut is inside a block.
  for (int i = 0; i < 23370; ++i) {
    push(&*a, &rng);
    if (i % 1000 == 999) a->Update(t += 1.0, Estimate(1.0, 1e-4));
  }
  ArchiveWriter w;
  a->Save(&w);
  auto b = ConvergenceMonitor::Create(o);
  ASSERT_TRUE(b.ok());
  ArchiveReader r(w.bytes());
  ASSERT_TRUE(b->Load(&r).ok());
  std::mt19937_64 rng_b = rng;
  for (int i = 0; i < 5000; ++i) {
    EXPECT_EQ(push(&*a, &rng), push(&*b, &rng_b)) << i;
    ASSERT_EQ(a->last_jump_statistic(), b->last_jump_statistic()) << i;  // bitwise
    if (i % 1000 == 999) {
      t += 1.0;
      EXPECT_EQ(a->Update(t, Estimate(1.0, 1e-4)), b->Update(t, Estimate(1.0, 1e-4)));
    }
  }
  EXPECT_GT(a->last_jump_statistic(), 0.0);
  ArchiveWriter wa, wb;
  a->Save(&wa);
  b->Save(&wb);
  EXPECT_EQ(wa.bytes(), wb.bytes());
}

}  // namespace
}  // namespace accelpos::positioning
