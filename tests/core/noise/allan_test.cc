#include "core/noise/allan.h"

#include <cmath>

#include <gtest/gtest.h>

#include "tests/core/noise/noise_testing.h"

namespace accelpos::noise {
namespace {

// Cumulative-sum vs definition on the same 2048 stored doubles: only rounding differs.
constexpr double kDefinitionRelTol = 1e-10;

TEST(Allan, MatchesNumpyDefinitionOverlappingAndNonOverlapping) {
  const auto& ref = testing::NoiseReference().at("allan");
  const auto rate = testing::JsonVector(ref.at("rate"));
  auto c = BuildCumulativeRate(rate);
  ASSERT_TRUE(c.ok());
  const auto ms = ref.at("m").get<std::vector<int64_t>>();
  const auto ov = testing::JsonVector(ref.at("avar_overlapping"));
  const auto nov = testing::JsonVector(ref.at("avar_non_overlapping"));
  for (size_t i = 0; i < ms.size(); ++i) {
    EXPECT_NEAR(OverlappingAvar(*c, ms[i]), ov[i], kDefinitionRelTol * ov[i]) << "m " << ms[i];
    EXPECT_NEAR(NonOverlappingAvar(*c, ms[i]), nov[i], kDefinitionRelTol * nov[i]) << "m " << ms[i];
  }
}

// Direct overlapping AVAR in long double from cluster sums (no cumulative sum at all).
double DirectOverlapping(const std::vector<double>& w, int64_t m) {
  const auto n = static_cast<int64_t>(w.size());
  long double window = 0, s = 0;
  std::vector<long double> means(static_cast<size_t>(n - m + 1));
  for (int64_t i = 0; i < m; ++i) window += w[static_cast<size_t>(i)];
  for (int64_t k = 0; k + m <= n; ++k) {
    if (k > 0)
      window += static_cast<long double>(w[static_cast<size_t>(k + m - 1)]) -
                w[static_cast<size_t>(k - 1)];
    means[static_cast<size_t>(k)] = window / m;
  }
  for (int64_t k = 0; k + 2 * m <= n; ++k) {
    const long double d = means[static_cast<size_t>(k + m)] - means[static_cast<size_t>(k)];
    s += d * d;
  }
  return static_cast<double>(s / (2.0L * static_cast<long double>(n - 2 * m + 1)));
}

TEST(Allan, CumulativeSumKeepsPrecisionOverMillionsOfSamples) {
  // 2 M samples of a 50 rad/s rate with 1e-3 rad/s noise: a naive double cumulative sum of
  // the raw rate reaches 1e8 and loses ~1e-8 absolute per step. Demeaning + long double
  // accumulation keeps the short-τ variance (1e-6) to ~1e-9 relative. (The sliding-window
  // direct computation itself drifts by ~1e-11.)
  constexpr double kLongSeriesRelTol = 1e-8;
  auto w = testing::WhiteNoise(2'000'000, 1e-3, 11);
  for (size_t i = 0; i < w.size(); ++i) w[i] += 50.0 + 1e-6 * static_cast<double>(i % 1000);
  auto c = BuildCumulativeRate(w);
  ASSERT_TRUE(c.ok());
  for (int64_t m : {1, 10, 1000, 100000}) {
    const double direct = DirectOverlapping(w, m);
    EXPECT_NEAR(OverlappingAvar(*c, m), direct, kLongSeriesRelTol * direct) << "m " << m;
  }
}

TEST(Allan, WhiteNoiseFollowsSigmaOverRootTauWithinErrorBars) {
  constexpr double kSigma = 0.01, kTau0 = 0.002;
  const auto w = testing::WhiteNoise(400000, kSigma, 3);
  for (auto est : {AllanEstimator::kOverlapping, AllanEstimator::kNonOverlapping}) {
    AllanOptions o;
    o.tau0_s = kTau0;
    o.estimator = est;
    // Bonferroni: ~32 interval checks (16 τ × 2 estimators) at a family-wise 1 % false
    // alarm rate need 1 − 0.01/32 per interval.
    o.confidence = 1.0 - 0.01 / 32;
    o.noise = PowerLawNoise::kWhiteFm;
    auto r = ComputeAllan(w, o);
    ASSERT_TRUE(r.ok());
    for (const auto& p : r->points) {
      if (p.m > 400000 / 10) continue;  // edf formulas are for m ≪ N
      const double truth = kSigma / std::sqrt(static_cast<double>(p.m));
      EXPECT_GE(truth, p.adev_lo) << "m " << p.m;
      EXPECT_LE(truth, p.adev_hi) << "m " << p.m;
    }
  }
}

TEST(Allan, OverlappingErrorBarsAreTighterAndSlopeSelectsNoiseType) {
  const auto w = testing::WhiteNoise(100000, 1.0, 5);
  AllanOptions o;
  o.tau0_s = 1.0;
  auto ov = ComputeAllan(w, o);
  o.estimator = AllanEstimator::kNonOverlapping;
  auto nov = ComputeAllan(w, o);
  ASSERT_TRUE(ov.ok() && nov.ok());
  for (size_t i = 1; i < 10; ++i) {
    EXPECT_GT(ov->points[i].edf, nov->points[i].edf) << "m " << ov->points[i].m;
    EXPECT_EQ(ov->points[i].noise, PowerLawNoise::kWhiteFm);
    // Non-overlapping: edf = K − 1, the §8 relative error 1/sqrt(2(K−1)).
    EXPECT_DOUBLE_EQ(nov->points[i].relative_error_simple,
                     1.0 / std::sqrt(2.0 * nov->points[i].edf));
  }
}

TEST(Allan, RandomWalkHasSlopeHalf) {
  constexpr double kK = 1e-4;  // rad/s/√s
  constexpr double kTau0 = 0.01;
  // Slope over two decades of a long RRW record; its statistical scatter is ~0.03.
  constexpr double kSlopeTol = 0.08;
  auto g = testing::WhiteNoise(1'000'000, kK * std::sqrt(kTau0), 17);
  double acc = 0;
  for (double& v : g) v = (acc += v);
  AllanOptions o;
  o.tau0_s = kTau0;
  auto r = ComputeAllan(g, o);
  ASSERT_TRUE(r.ok());
  const auto& p1 = r->points[4];   // m = 16
  const auto& p2 = r->points[12];  // m = 4096
  const double slope = std::log(p2.adev / p1.adev) / std::log(p2.tau_s / p1.tau_s);
  EXPECT_NEAR(slope, 0.5, kSlopeTol);
  EXPECT_EQ(p2.noise, PowerLawNoise::kRandomWalkFm);
}

TEST(Allan, RefusesNaNWithItsIndex) {
  auto w = testing::WhiteNoise(5000, 1.0, 1);
  w[1234] = std::numeric_limits<double>::quiet_NaN();
  AllanOptions o;
  o.tau0_s = 0.001;
  auto r = ComputeAllan(w, o);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("1234"), std::string::npos) << r.status().message();
  w[1234] = std::numeric_limits<double>::infinity();
  EXPECT_FALSE(ComputeAllan(w, o).ok());
}

TEST(Allan, RejectsBadOptions) {
  const auto w = testing::WhiteNoise(100, 1.0, 1);
  AllanOptions o;  // tau0 = 0
  EXPECT_FALSE(ComputeAllan(w, o).ok());
  o.tau0_s = 1.0;
  o.confidence = 1.5;
  EXPECT_FALSE(ComputeAllan(w, o).ok());
}

TEST(Allan, GridsAreUniqueIncreasingIntegers) {
  const auto oct = OctaveClusterSizes(1000);
  ASSERT_EQ(oct.size(), 10u);
  EXPECT_EQ(oct.back(), 512);
  const auto log = LogSpacedClusterSizes(2'880'000, 16);
  EXPECT_TRUE(std::is_sorted(log.begin(), log.end()));
  EXPECT_EQ(std::adjacent_find(log.begin(), log.end()), log.end());
  EXPECT_EQ(log.front(), 1);
  EXPECT_LE(log.back(), 2'880'000);
  EXPECT_GT(log.size(), 80u);  // ~6.5 decades × 16, minus duplicates at small m
}

TEST(RequiredSamplesForError, TenPercentNeeds51Clusters) {
  auto n = RequiredSamplesForError(0.10, 100);
  ASSERT_TRUE(n.ok());
  EXPECT_EQ(*n, 5100);
  auto n5 = RequiredSamplesForError(0.05, 1);
  ASSERT_TRUE(n5.ok());
  EXPECT_EQ(*n5, 201);  // 1 + 1/(2·0.0025)
  EXPECT_FALSE(RequiredSamplesForError(0.0, 10).ok());
}

TEST(SinusoidDetection, PureSinusoidHasZeroAllanVarianceAtItsPeriod) {
  constexpr double kF = 2.5, kTau0 = 0.001;  // the seed's 2.5 Hz at 1 kHz
  std::vector<double> w(60000);
  for (size_t i = 0; i < w.size(); ++i) w[i] = 0.01 * std::sin(2 * M_PI * kF * i * kTau0);
  auto c = BuildCumulativeRate(w);
  ASSERT_TRUE(c.ok());
  // A²sin⁴(πfτ)/(πfτ)²: zero at τ = 1/f (m = 400) and 2/f; the peak near τ = 0.37/f.
  const double peak = OverlappingAvar(*c, 148);
  constexpr double kZeroRatio = 1e-8;  // end effects of 60 s of data, (A²/N)-level
  EXPECT_LT(OverlappingAvar(*c, 400), kZeroRatio * peak);
  EXPECT_LT(OverlappingAvar(*c, 800), kZeroRatio * peak);
  const double theory_peak =
      1e-4 * std::pow(std::sin(M_PI * kF * 0.148), 4) / std::pow(M_PI * kF * 0.148, 2);
  EXPECT_NEAR(peak, theory_peak, 1e-2 * theory_peak);  // finite-record effect ≲ 1 %

  SinusoidDetectionOptions o;
  o.tau0_s = kTau0;
  auto d = DetectSinusoidFromAllanValley(w, o);
  ASSERT_TRUE(d.ok());
  ASSERT_TRUE(d->detected) << d->message;
  EXPECT_NEAR(d->frequency_hz, kF, 1e-3 * kF);  // m resolved to the sample: 1/400
  EXPECT_NEAR(d->tau_valley_s, 0.4, 1e-9);
}

TEST(SinusoidDetection, FindsSinusoidInNoiseAndNoneInWhiteNoise) {
  constexpr double kF = 2.5, kTau0 = 0.001;
  auto w = testing::WhiteNoise(300000, 0.01, 23);
  SinusoidDetectionOptions o;
  o.tau0_s = kTau0;
  auto none = DetectSinusoidFromAllanValley(w, o);
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->detected) << none->message;
  for (size_t i = 0; i < w.size(); ++i) w[i] += 0.01 * std::sin(2 * M_PI * kF * i * kTau0);
  auto d = DetectSinusoidFromAllanValley(w, o);
  ASSERT_TRUE(d.ok());
  ASSERT_TRUE(d->detected) << d->message;
  // The sinusoid's valley is quartic, A²π²f⁴δ⁴ at τ = 1/f + δ, so the falling white-noise
  // term σ²τ0/τ shifts the minimum to δ = (σ²τ0 / (4π²A²f⁴τ²))^(1/3) (16 ms here, i.e. the
  // frequency reads 4 % low). Half of δ covers the grid and the noise of the curve.
  const double tau = 1.0 / kF;
  const double delta =
      std::cbrt(1e-4 * kTau0 / (4 * M_PI * M_PI * 1e-4 * std::pow(kF, 4) * tau * tau));
  EXPECT_NEAR(d->tau_valley_s, tau + delta, 0.5 * delta);
}

}  // namespace
}  // namespace accelpos::noise

namespace accelpos::noise {
namespace {

// Monte-Carlo check of the SP 1065 edf approximations: for R independent records the
// relative variance of the overlapping AVAR estimate is 2/edf.
double EmpiricalEdf(bool random_walk, int64_t m, uint64_t seed) {
  constexpr int kRecords = 400;
  constexpr size_t kN = 4096;
  std::vector<double> est;
  for (int r = 0; r < kRecords; ++r) {
    auto w = testing::WhiteNoise(kN, 1.0, seed + static_cast<uint64_t>(r));
    if (random_walk) {
      double acc = 0;
      for (double& v : w) v = (acc += v);
    }
    auto c = BuildCumulativeRate(w);
    est.push_back(OverlappingAvar(*c, m));
  }
  double mean = 0, var = 0;
  for (double v : est) mean += v / kRecords;
  for (double v : est) var += (v - mean) * (v - mean) / (kRecords - 1);
  return 2.0 * mean * mean / var;
}

TEST(AllanEdf, Sp1065ApproximationsMatchMonteCarlo) {
  // 400 records: the sample variance has a relative standard error ~sqrt(2/400) = 7 % (more
  // for the skewed RW FM estimates); 25 % is > 3 of those.
  constexpr double kEdfRelTol = 0.25;
  for (int64_t m : {4, 32, 256}) {
    const double wf = OverlappingAvarEdf(4097, m, PowerLawNoise::kWhiteFm);
    EXPECT_NEAR(EmpiricalEdf(false, m, 1000), wf, kEdfRelTol * wf) << "white FM m " << m;
    const double rw = OverlappingAvarEdf(4097, m, PowerLawNoise::kRandomWalkFm);
    EXPECT_NEAR(EmpiricalEdf(true, m, 5000), rw, kEdfRelTol * rw) << "RW FM m " << m;
  }
}

}  // namespace
}  // namespace accelpos::noise
