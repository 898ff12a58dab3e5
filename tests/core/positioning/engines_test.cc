// Streaming engines on exact inputs (the engine alone: no sensor, no smoother).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <numbers>
#include <vector>

#include "core/positioning/analytic_engine.h"
#include "core/positioning/ekf_augmented.h"
#include "core/positioning/ekf_seed.h"
#include "tests/core/positioning/engines_testing.h"
#include "tests/core/positioning/numerical_jacobian_testing.h"

namespace accelpos::positioning {
namespace {

using testing::ExactInputOptions;
using testing::MakeExactInputs;

// Exact inputs: every pair solves §4 exactly, so the pair estimates coincide up to rounding
// (≈ 1e-12) and the KDE mode is that value; 1e-6 relative is the brief's target with margin.
constexpr double kExactRelativeTolerance = 1e-6;
// Central differences with h = 1e-6: the measurement function is a quadratic polynomial, so
// the truncation error vanishes and what is left is rounding ≈ eps·|h(x)|/h ≈ 1e-9.
constexpr double kJacobianTolerance = 1e-7;

double RelativeError(const Vec2& estimate, const Vec2& truth) {
  return (estimate - truth).norm() / truth.norm();
}

// The analytic engine with this prefilter length over `samples`, on moments less a reference moment
// (difference_moments, the default) or plain ones: its final estimate (invalid when the engine
// could not be made) and its accepted pairs.
EngineEstimate AnalyticEstimate(const std::vector<EngineSample>& samples, int prefilter_samples,
                                long long* pairs_accepted = nullptr,
                                bool difference_moments = true) {
  AnalyticEngineOptions options;
  options.prefilter_samples = prefilter_samples;
  options.difference_moments = difference_moments;
  auto engine = AnalyticEngine::Create(options);
  EXPECT_TRUE(engine.ok()) << engine.status().ToString();
  if (!engine.ok()) return {};
  for (const EngineSample& s : samples) engine->Push(s);
  if (pairs_accepted != nullptr) *pairs_accepted = engine->summary().pairs_accepted;
  return engine->Estimate();
}

// With the prefilter (the default) and without, on moments less a reference moment (the default)
// and on plain ones: the mean of exact moments is an exact moment, and so is a difference of two
// (analytic_engine.h), so all recover the geometry. The pair counts say the estimate is a
// density of many pairs, not of a handful (30 s: 2.0–3.3 thousand plain, 2.2–4.2 thousand
// differenced).
TEST(AnalyticEngine, RecoversTheGeometryFromExactInputs) {
  for (const bool differenced : {true, false}) {
    for (const int prefilter : {1, AnalyticEngineOptions{}.prefilter_samples}) {
      for (const char* scenario : {"thesis", "short_arm", "tilted"}) {
        SCOPED_TRACE(::testing::Message() << scenario << ", prefilter " << prefilter
                                          << (differenced ? ", differenced" : ", plain"));
        ExactInputOptions o;
        o.scenario = scenario;
        o.duration_s = 30.0;
        const auto in = MakeExactInputs(o);
        long long pairs = 0;
        const EngineEstimate e = AnalyticEstimate(in.samples, prefilter, &pairs, differenced);
        ASSERT_TRUE(e.valid);
        EXPECT_GT(pairs, 1000);
        EXPECT_LT(RelativeError(e.l_in_a1, in.l_true), kExactRelativeTolerance);
        EXPECT_LT(RelativeError(e.r_in_a1, in.r_true), kExactRelativeTolerance);
      }
    }
  }
}

// A constant offset in the accelerometers' readings (here 1 mg on a2's x and y, a bias
// residue such as a hold's correction leaves: the ADC step of 8.4 mg is not averaged by 2.2 mg
// of noise within a hold, positioning-math.md §10) enters d whole and s by half. The
// moments less a reference moment cancel it exactly; plain pairs read it through w² alone
// (l·d = −w²|l|²)
// and err by percent (here −5.0 % on |l|, −4.8 % on |r|; thesis seeds 17 and 23 with the
// true calibration: +3.6 %, +5.3 %).
TEST(AnalyticEngine, DifferencedMomentsCancelAConstantAccelerometerOffset) {
  ExactInputOptions o;
  o.scenario = "thesis";
  o.duration_s = 30.0;
  auto in = MakeExactInputs(o);
  const Vec2 offset_mps2(0.0098, -0.0098);
  for (EngineSample& s : in.samples) s.f2_in_a1 += offset_mps2;
  const EngineEstimate differenced = AnalyticEstimate(in.samples, 101, nullptr, true);
  const EngineEstimate plain = AnalyticEstimate(in.samples, 101, nullptr, false);
  ASSERT_TRUE(differenced.valid && plain.valid);
  EXPECT_LT(RelativeError(differenced.l_in_a1, in.l_true), kExactRelativeTolerance);
  EXPECT_LT(RelativeError(differenced.r_in_a1, in.r_true), kExactRelativeTolerance);
  EXPECT_GT(std::abs(plain.l_in_a1.norm() / in.l_true.norm() - 1.0), 0.005)
      << "the offset must matter to plain pairs";
}

// White accelerometer noise at the seed's datasheet level (2.2 mg per axis) on exact
// kinematics: the prefilter's mean of 101 samples cuts each moment's noise tenfold, and the
// density's mode follows. Over 8 noise seeds the worst |l| and |r| errors with it must stay
// below 1 % (0.57 % seen; 0.61 % on plain moments) and below half of the unfiltered engine's
// worst (2.07 % seen; 1.78 % plain).
TEST(AnalyticEngine, PrefilterCutsTheErrorOfNoisyAccelerometers) {
  constexpr double kSigmaAccelMps2 = 0.0216;  // 2.2 mg
  double worst_on = 0.0, worst_off = 0.0;
  for (std::uint64_t seed = 1; seed <= 8; ++seed) {
    ExactInputOptions o;
    o.scenario = "thesis";
    o.duration_s = 40.0;
    o.sigma_accel_mps2 = kSigmaAccelMps2;
    o.noise_seed = seed;
    const auto in = MakeExactInputs(o);
    for (const int prefilter : {1, AnalyticEngineOptions{}.prefilter_samples}) {
      const EngineEstimate e = AnalyticEstimate(in.samples, prefilter);
      ASSERT_TRUE(e.valid) << seed;
      const double err = std::max(std::abs(e.l_in_a1.norm() / in.l_true.norm() - 1.0),
                                  std::abs(e.r_in_a1.norm() / in.r_true.norm() - 1.0));
      double& worst = prefilter > 1 ? worst_on : worst_off;
      worst = std::max(worst, err);
    }
  }
  EXPECT_LT(worst_on, 0.01);
  EXPECT_LT(worst_on, 0.5 * worst_off) << "without the prefilter: " << worst_off;
}

// The quartiles are the sort's order statistics whatever the hint: none, the set's own, one a
// little off, one far off, a degenerate one, and on data with many ties (exact equality: the
// selection only reorders floats).
TEST(AnalyticEngine, SelectQuartilesEqualsTheSortWithAnyHint) {
  std::srand(11);
  for (int n : {20, 101, 4096}) {
    for (bool ties : {false, true}) {
      std::vector<float> v(static_cast<std::size_t>(n)), scratch(v.size());
      for (float& x : v) {
        const float u = static_cast<float>(std::rand()) / static_cast<float>(RAND_MAX);
        x = ties ? std::round(8.0F * u) / 8.0F : 0.3F + 0.1F * std::tan(2.5F * (u - 0.5F));
      }
      std::vector<float> sorted = v;
      std::sort(sorted.begin(), sorted.end());
      auto at = [&](double q) { return sorted[std::lround(q * (n - 1))]; };
      const float truth[3] = {at(0.25), at(0.5), at(0.75)};
      const float shifted[3] = {truth[0] + 0.01F, truth[1] - 0.01F, truth[2] + 0.02F};
      const float far[3] = {truth[0] + 5.0F, truth[1] + 6.0F, truth[2] + 7.0F};
      const float flat[3] = {truth[1], truth[1], truth[1]};
      for (const float* hint : {static_cast<const float*>(nullptr), truth, shifted, far, flat}) {
        float q[3] = {-1.0F, -1.0F, -1.0F};
        AnalyticEngine::SelectQuartiles(v.data(), n, scratch.data(), hint, q);
        for (int k = 0; k < 3; ++k) EXPECT_EQ(q[k], truth[k]) << "n " << n << " ties " << ties;
      }
    }
  }
}

TEST(AnalyticEngine, KdeModeFindsThePeakNotTheMean) {
  // 900 values near 1.0 and 300 near 3.0: the mean (1.5) is far from the peak.
  std::vector<float> v, scratch(1200);
  for (int i = 0; i < 900; ++i) v.push_back(static_cast<float>(1.0 + 0.01 * std::sin(i * 0.7)));
  for (int i = 0; i < 300; ++i) v.push_back(static_cast<float>(3.0 + 0.01 * std::cos(i * 1.3)));
  double h = 0.0, sd = 0.0;
  const double mode = AnalyticEngine::KdeMode(v.data(), 1200, 128, scratch.data(), &h, &sd);
  // The peak of the first cluster: within its ±0.01 spread.
  constexpr double kClusterHalfWidth = 0.01;
  EXPECT_NEAR(mode, 1.0, kClusterHalfWidth);
  EXPECT_GT(h, 0.0);
}

// The returned mode is the exact (untruncated) Gaussian KDE's local maximum: its derivative
// vanishes there and a dense scan of the density over ±h finds no higher point. Skewed,
// heavy-tailed values (pair estimates are ratios): a normal core plus a 20 % Cauchy-like tail.
// Tolerances: the solver stops at a step of 1e-6 h and ignores values beyond 4 h (kernel
// < e^-8), which moves the stationary point by well under 1e-3 h; the scan's step is 1e-3 h.
TEST(AnalyticEngine, KdeModeIsTheExactDensitysLocalMaximum) {
  std::vector<float> v, scratch(4096);  // floats, as the engine's reservoir holds them
  for (int i = 0; i < 4096; ++i) {
    const double u = (i + 0.5) / 4096.0;  // deterministic quantiles, shuffled below
    v.push_back(static_cast<float>(i % 5 == 0
                                       ? 0.3 + 0.05 * std::tan(3.0 * (u - 0.5))
                                       : 0.25 + 0.02 * std::sqrt(-2.0 * std::log(u)) *
                                                    std::cos(2.0 * std::numbers::pi * u * 7.0)));
  }
  double h = 0.0, sd = 0.0;
  const double mode = AnalyticEngine::KdeMode(v.data(), 4096, 128, scratch.data(), &h, &sd);
  ASSERT_GT(h, 0.0);
  auto density = [&](double x) {
    double f = 0.0;
    for (double y : v) f += std::exp(-(y - x) * (y - x) / (2.0 * h * h));
    return f;
  };
  double s0 = 0.0, s1 = 0.0;
  for (double y : v) {
    const double k = std::exp(-(y - mode) * (y - mode) / (2.0 * h * h));
    s0 += k;
    s1 += k * (y - mode);
  }
  EXPECT_LT(std::abs(s1 / s0), 1e-3 * h);  // f'(mode) ∝ S1: zero
  const double f_mode = density(mode);
  for (int j = -1000; j <= 1000; ++j) {
    if (std::abs(j) < 2) continue;
    EXPECT_LE(density(mode + 1e-3 * h * j), f_mode) << "at mode + " << j << "e-3 h";
  }
}

TEST(AnalyticEngine, SkipsSlowPairsAndRejectsBadOptions) {
  AnalyticEngineOptions bad;
  bad.pair_stride = 0;
  EXPECT_FALSE(AnalyticEngine::Create(bad).ok());
  auto engine = AnalyticEngine::Create();
  ASSERT_TRUE(engine.ok());
  EngineSample s;
  s.omega_rad_s = 0.01;  // below min_omega_rad_s
  for (int i = 0; i < 1000; ++i) engine->Push(s);
  EXPECT_EQ(engine->summary().pairs_tried, 0);
  EXPECT_FALSE(engine->Estimate().valid);
}

TEST(EkfSeed, JacobianMatchesCentralDifferences) {
  for (const Vec6& x :
       {Vec6(1.2, -3.4, 0.21, 0.62, 0.43, -0.06), Vec6(-0.3, 7.0, -1.5, 2.0, 0.1, 0.2),
        Vec6(0.0, 0.0, 0.1, -0.1, 0.05, 0.3)}) {
    const Mat56 analytic = EkfSeed::MeasurementJacobian(x);
    const Mat56 numeric = testing::NumericalJacobian<5, 6>(
        [](const Vec6& v) -> Vec5 { return EkfSeed::Measurement(v); }, x);
    EXPECT_LT((analytic - numeric).cwiseAbs().maxCoeff(), kJacobianTolerance) << x.transpose();
  }
}

TEST(EkfAugmented, JacobianMatchesCentralDifferences) {
  constexpr double g = 9.80665;
  Vec8 x;
  x << 1.2, -3.4, 0.21, 0.62, 0.43, -0.06, 0.7, 0.003;
  for (double psi : {0.0, 0.7, -2.5}) {
    x[6] = psi;
    const Mat58 analytic = EkfAugmented::MeasurementJacobian(x, g);
    const Mat58 numeric = testing::NumericalJacobian<5, 8>(
        [](const Vec8& v) -> Vec5 { return EkfAugmented::Measurement(v, g); }, x);
    // sin/cos are not polynomial: truncation h²·g/6 ≈ 2e-12 stays below the rounding term.
    EXPECT_LT((analytic - numeric).cwiseAbs().maxCoeff(), kJacobianTolerance) << psi;
  }
}

// Ideal data, exact inputs, tiny R: the EKF is a (nearly) exact nonlinear least-squares solver
// once alpha is tracked. What limits it is the constant-alpha model: alpha lags the true
// alpha by the filter's tracking error, which the tiny R forces into the state instead.
TEST(EkfSeed, ConvergesOnExactInputs) {
  ExactInputOptions o;
  o.duration_s = 40.0;
  const auto in = MakeExactInputs(o);
  EkfSeedOptions eo;
  eo.r = testing::WhiteNoiseR(1e-4, 1e-5);
  auto ekf = EkfSeed::Create(eo);
  ASSERT_TRUE(ekf.ok());
  for (const EngineSample& s : in.samples) ekf->Push(s);
  const EngineEstimate e = ekf->Estimate();
  EXPECT_LT(RelativeError(e.l_in_a1, in.l_true), kExactRelativeTolerance);
  EXPECT_LT(RelativeError(e.r_in_a1, in.r_true), kExactRelativeTolerance);
}

TEST(EkfAugmented, ConvergesOnExactInputs) {
  ExactInputOptions o;
  o.duration_s = 40.0;
  const auto in = MakeExactInputs(o);
  EkfAugmentedOptions eo;
  eo.r = testing::WhiteNoiseR(1e-4, 1e-5);
  auto ekf = EkfAugmented::Create(eo);
  ASSERT_TRUE(ekf.ok());
  for (const EngineSample& s : in.samples) ekf->Push(s);
  const EngineEstimate e = ekf->Estimate();
  EXPECT_LT(RelativeError(e.l_in_a1, in.l_true), kExactRelativeTolerance);
  EXPECT_LT(RelativeError(e.r_in_a1, in.r_true), kExactRelativeTolerance);
}

// Until the warm start both filters hold their distances at the prior and report no estimate
// (EkfWarmStartOptions::hold_distances_until_ready); from the warm start on they estimate. The
// prior is l = r = 0 with sd 1 m, so "held" is exact: the states stay 0.
template <typename Filter, typename Options>
void ExpectDistancesHeldUntilTheWarmStart() {
  ExactInputOptions o;
  o.duration_s = 20.0;
  const auto in = MakeExactInputs(o);
  Options eo;
  eo.r = testing::WhiteNoiseR(1e-4, 1e-5);
  auto ekf = Filter::Create(eo);
  ASSERT_TRUE(ekf.ok());
  long long held_dynamic = 0;
  bool started = false;
  for (const EngineSample& s : in.samples) {
    ekf->Push(s);
    const EngineEstimate e = ekf->Estimate();
    if (!e.valid) {
      ASSERT_FALSE(started) << "t " << s.t_s << ": the estimate went invalid again";
      ASSERT_TRUE((ekf->state().template segment<4>(2).array() == 0.0).all()) << "t " << s.t_s;
      held_dynamic += s.is_static ? 0 : 1;
    } else {
      started = true;
    }
  }
  EXPECT_GT(held_dynamic, 0);  // the warm start needs some motion: there were samples to hold
  ASSERT_TRUE(started);
  EXPECT_LT(RelativeError(ekf->Estimate().l_in_a1, in.l_true), kExactRelativeTolerance);
}

TEST(EkfSeed, HoldsItsDistancesUntilTheWarmStart) {
  ExpectDistancesHeldUntilTheWarmStart<EkfSeed, EkfSeedOptions>();
}

TEST(EkfAugmented, HoldsItsDistancesUntilTheWarmStart) {
  ExpectDistancesHeldUntilTheWarmStart<EkfAugmented, EkfAugmentedOptions>();
}

// The warm start's least squares on exact kinematics: nothing but rounding, so 1e-9.
constexpr double kWarmStartExactTolerance = 1e-9;

TEST(EkfWarmStart, SolvesTheExactGeometry) {
  ExactInputOptions o;
  o.duration_s = 20.0;
  const auto in = MakeExactInputs(o);
  EkfWarmStartOptions wo;
  wo.excitation = 10.0;
  EkfWarmStart w(wo);
  for (const EngineSample& s : in.samples) {
    w.Push(s, in.dt_s, 9.80665);
    if (w.ready()) break;
  }
  ASSERT_TRUE(w.ready());
  const Vec4 x = w.Solution();
  EXPECT_LT(RelativeError(x.segment<2>(0), in.r_true), kWarmStartExactTolerance);
  EXPECT_LT(RelativeError(x.segment<2>(2), in.l_true), kWarmStartExactTolerance);
}

// A slow swing gathers excitation slowly (slow, long_arm: ≈ 0.2 (rad/s²)²·s per second), so the
// warm start must also come after min_motion_s of motion, before `excitation` is reached.
TEST(EkfWarmStart, ComesAfterTheMinimumMotionOnASlowSwing) {
  ExactInputOptions o;
  o.scenario = "slow";
  o.duration_s = 60.0;
  const auto in = MakeExactInputs(o);
  EkfWarmStartOptions wo;
  EkfWarmStart w(wo);
  for (const EngineSample& s : in.samples) {
    w.Push(s, in.dt_s, 9.80665);
    if (w.ready()) break;
  }
  ASSERT_TRUE(w.ready());
  EXPECT_LT(w.excitation(), wo.excitation);
  EXPECT_GE(w.motion_s(), wo.min_motion_s);
  // This swing gathers min_motion_excitation after 34 s: that is the bound which held last, and
  // the warm start came with the sample that crossed it (one sample adds < 1e-3).
  EXPECT_GE(w.excitation(), wo.min_motion_excitation);
  EXPECT_LT(w.excitation(), wo.min_motion_excitation + 1e-3);
  const Vec4 x = w.Solution();
  EXPECT_LT(RelativeError(x.segment<2>(0), in.r_true), kWarmStartExactTolerance);
  EXPECT_LT(RelativeError(x.segment<2>(2), in.l_true), kWarmStartExactTolerance);
}

// JerkTracker on a sinusoidal alpha = A sin(w t) (jerk J cos(w t), J = A w), built directly.
// Its envelopes lie between the mean square (peak²/2) and the peak².
EngineSample AlphaSample(double t_s, double alpha_rad_s2, bool is_static = false) {
  EngineSample s;
  s.t_s = t_s;
  s.alpha_rad_s2 = alpha_rad_s2;
  s.is_static = is_static;
  return s;
}

TEST(JerkTracker, FollowsTheJerkEnvelopeAndRisesFastWhenTheMotionGrows) {
  const QJerkAdaptationOptions qo;
  JerkTracker tracker(qo, /*alpha_noise_variance=*/0.0);
  EXPECT_FALSE(tracker.has_value());
  EXPECT_EQ(tracker.QJerk(2000.0), 2000.0);
  const double w = 2.0 * std::numbers::pi * 0.2, dt = 1e-3;
  double amplitude = 0.5;  // rad/s²: jerk 0.63 rad/s³, a slow swing's
  double t = 0.0;
  for (; t < 60.0; t += dt) tracker.Push(AlphaSample(t, amplitude * std::sin(w * t)));
  ASSERT_TRUE(tracker.has_value());
  // Between the mean of jerk² (J²/2) and its peak J²: the envelope rises with rise_s = 1 s and
  // decays with decay_s = 10 s over a 5 s period. The lag's difference quotient keeps
  // sin(w L/2)/(w L/2) > 0.999 of J here.
  const double j_peak_sq = std::pow(amplitude * w, 2);
  EXPECT_GT(tracker.jerk_sq(), 0.5 * j_peak_sq);
  EXPECT_LT(tracker.jerk_sq(), 1.0 * j_peak_sq);
  EXPECT_GT(tracker.alpha_sq(), 0.5 * amplitude * amplitude);
  EXPECT_LT(tracker.alpha_sq(), 1.0 * amplitude * amplitude);
  EXPECT_DOUBLE_EQ(tracker.QJerk(2000.0),
                   std::max(qo.min, qo.scale * std::sqrt(tracker.jerk_sq() * tracker.alpha_sq())));
  // Ten times the amplitude: within 3 s (three rise time constants) the envelope is past the new
  // mean jerk², 50× the old one.
  amplitude *= 10.0;
  const double t_switch = t;
  for (; t < t_switch + 3.0; t += dt) tracker.Push(AlphaSample(t, amplitude * std::sin(w * t)));
  EXPECT_GT(tracker.jerk_sq(), 0.5 * std::pow(amplitude * w, 2));
}

TEST(JerkTracker, IgnoresStaticSamplesAndRemovesAlphaNoise) {
  const QJerkAdaptationOptions qo;
  // A constant alpha with noise variance v: every difference is pure noise, 2v/L² at most.
  const double v = 1e-4, lag = qo.lag_s;
  JerkTracker tracker(qo, v);
  double t = 0.0;
  for (int k = 0; k < 5000; ++k, t += 1e-3) {
    // ± sqrt(v) alternating: a difference over an odd number of samples is 2 sqrt(v), jerk² 4v/L²,
    // an even one 0; the tracker subtracts 2v/L² (an upper bound for a correlated noise).
    tracker.Push(AlphaSample(t, (k % 2 == 0 ? 1.0 : -1.0) * std::sqrt(v)));
  }
  ASSERT_TRUE(tracker.has_value());
  EXPECT_LE(tracker.jerk_sq(), 2.0 * v / (lag * lag) * 1.0001);
  // Static samples pass no difference: a jump of alpha across a hold is not a jerk.
  JerkTracker held(qo, 0.0);
  for (int k = 0; k < 200; ++k) held.Push(AlphaSample(k * 1e-3, 0.0));
  held.Push(AlphaSample(0.5, 0.0, /*is_static=*/true));
  held.Push(AlphaSample(1.0, 100.0));
  held.Push(AlphaSample(1.2, 100.0));
  EXPECT_EQ(held.jerk_sq(), 0.0);
  QJerkAdaptationOptions off = qo;
  off.enabled = false;
  EXPECT_EQ(JerkTracker(off, 0.0).QJerk(2000.0), 2000.0);
  QJerkAdaptationOptions bad = qo;
  bad.lag_s = 0.0;
  EXPECT_FALSE(bad.Validate().ok());
}

// The driver sets the smoothed alpha's noise variance after Create() (from the initial static
// period); a restoring driver creates the filter from its configured options, without it. Load
// must bring it back, or a warm start re-opened after the restore (ReopenDistances, a detected
// slip) would solve without the errors-in-variables correction the uninterrupted filter uses.
TEST(EkfAugmented, RestoreKeepsTheDriversAlphaNoiseVariance) {
  ExactInputOptions o;
  o.duration_s = 10.0;
  const auto in = MakeExactInputs(o);
  EkfAugmentedOptions configured;
  configured.r = testing::WhiteNoiseR(1e-4, 1e-5);
  EkfAugmentedOptions driven = configured;
  driven.warm_start.alpha_noise_variance = 9e-4;
  auto a = EkfAugmented::Create(driven);
  ASSERT_TRUE(a.ok());
  for (size_t k = 0; k < 5000; ++k) a->Push(in.samples[k]);
  ArchiveWriter w;
  a->Save(&w);
  auto b = EkfAugmented::Create(configured);
  ASSERT_TRUE(b.ok());
  ArchiveReader r(w.bytes());
  ASSERT_TRUE(b->Load(&r).ok());
  EXPECT_EQ(b->options().warm_start.alpha_noise_variance, 9e-4);
  a->ReopenDistances(0.1);
  b->ReopenDistances(0.1);
  for (size_t k = 5000; k < in.samples.size(); ++k) {
    a->Push(in.samples[k]);
    b->Push(in.samples[k]);
  }
  EXPECT_TRUE((a->state().array() == b->state().array()).all());
}

// After the warm start the filter's own updates decide: started from a warm start biased by
// +5 % (simulated by a biased prior with the warm start off and the same sd), the seed EKF
// still ends at the exact geometry, well inside 1 % of the bias it was given.
constexpr double kFromBiasedStartTolerance = 1e-3;

TEST(EkfSeed, LeavesABiasedStartForTheTruth) {
  ExactInputOptions o;
  o.duration_s = 40.0;
  const auto in = MakeExactInputs(o);
  EkfSeedOptions eo;
  eo.r = testing::WhiteNoiseR(1e-4, 1e-5);
  eo.warm_start.enabled = false;
  eo.initial_rl_m << 1.05 * in.r_true, 1.05 * in.l_true;
  eo.initial_sigma_m = EkfWarmStartOptions{}.sigma_m;
  auto ekf = EkfSeed::Create(eo);
  ASSERT_TRUE(ekf.ok());
  for (const EngineSample& s : in.samples) ekf->Push(s);
  const EngineEstimate e = ekf->Estimate();
  EXPECT_LT(RelativeError(e.l_in_a1, in.l_true), kFromBiasedStartTolerance);
  EXPECT_LT(RelativeError(e.r_in_a1, in.r_true), kFromBiasedStartTolerance);
}

}  // namespace
}  // namespace accelpos::positioning
