// Runs test, Jarque–Bera, normal probability plot, ACF/PACF against statsmodels 0.13.
#include <cmath>

#include <gtest/gtest.h>

#include "core/noise/acf.h"
#include "core/noise/normality.h"
#include "core/noise/runs.h"
#include "tests/core/noise/noise_testing.h"

namespace accelpos::noise {
namespace {

// Same formulas on the same stored doubles; only summation order differs (n ≤ 3000).
constexpr double kStatTol = 1e-10;
// statsmodels' p-values go through scipy's norm.sf / chi2.sf; ours through erfc/Q.
constexpr double kPValueRelTol = 1e-9;

const nlohmann::json& Ref() { return testing::NoiseReference(); }

TEST(RunsTest, MatchesStatsmodelsRunstest1sampMedian) {
  const auto x = testing::JsonVector(Ref().at("white").at("x"));
  RunsTestOptions o;  // median cutoff, no correction
  auto r = RunsTest(x, o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const auto& ref = Ref().at("white").at("runs_median");
  EXPECT_NEAR(r->kappa, ref.at("z").get<double>(), kStatTol);
  EXPECT_NEAR(r->p_value, ref.at("pvalue").get<double>(), kPValueRelTol);
  EXPECT_EQ(r->n_plus + r->n_minus, r->n);
  EXPECT_GE(r->n_plus, r->n_minus);  // ties at the median count +
}

TEST(RunsTest, ContinuityCorrectionMatchesStatsmodelsBelow50) {
  const auto x = testing::JsonVector(Ref().at("short_trend").at("x"));
  RunsTestOptions o;
  o.correction = true;
  auto rc = RunsTest(x, o);
  o.correction = false;
  auto rn = RunsTest(x, o);
  ASSERT_TRUE(rc.ok() && rn.ok());
  EXPECT_NEAR(rc->kappa, Ref().at("short_trend").at("runs_corrected").at("z").get<double>(),
              kStatTol);
  EXPECT_NEAR(rn->kappa, Ref().at("short_trend").at("runs_uncorrected").at("z").get<double>(),
              kStatTol);
}

TEST(RunsTest, EqualGroupsGiveTheSpecClosedForm) {
  // §8: with N+ = N− the mean is N/2 + 1 and the variance N(N−2)/(4(N−1)).
  std::vector<double> alt(100);
  for (int i = 0; i < 100; ++i)
    alt[static_cast<size_t>(i)] = (i / 5) % 2 == 0 ? -(i + 1.0) : (i + 1.0);
  RunsTestOptions o;
  o.cutoff = RunsCutoff::kValue;
  o.cutoff_value = 0.0;
  auto r = RunsTest(alt, o);
  ASSERT_TRUE(r.ok());
  ASSERT_EQ(r->n_plus, r->n_minus);
  const double n = 100.0;
  EXPECT_NEAR(r->mu_r, n / 2 + 1, 1e-12);
  EXPECT_NEAR(r->sigma_r * r->sigma_r, n * (n - 2) / (4 * (n - 1)), 1e-12);
}

TEST(StationarityRunsTest, AcceptsWhiteNoiseRejectsGrowingVariance) {
  constexpr double kSignificance = 0.05;
  const auto white = testing::WhiteNoise(360000, 1e-3, 7);
  StationarityOptions o;
  o.significance = kSignificance;
  auto ok = StationarityRunsTest(white, o);
  ASSERT_TRUE(ok.ok());
  EXPECT_TRUE(ok->runs.accepted) << ok->runs.message;
  EXPECT_EQ(ok->runs.n, 3600);
  // §8's worked numbers: N+ = N− = 1800 gives mu_r = 1801, sigma_r = 30.0 and 5 % one-sided
  // (10 % two-sided) bounds 1752 and 1850.
  EXPECT_EQ(ok->runs.n_plus, 1800);
  EXPECT_DOUBLE_EQ(ok->runs.mu_r, 1801.0);
  EXPECT_NEAR(ok->runs.sigma_r, 30.0, 0.01);
  StationarityOptions one_sided = o;
  one_sided.significance = 0.10;
  auto b = StationarityRunsTest(white, one_sided);
  ASSERT_TRUE(b.ok());
  EXPECT_NEAR(b->runs.lower_bound, 1752.0, 0.5);
  EXPECT_NEAR(b->runs.upper_bound, 1850.0, 0.5);
  // Noise whose amplitude drifts: the group RMS trends, so far too few runs.
  std::vector<double> trending = white;
  for (size_t i = 0; i < trending.size(); ++i) trending[i] *= 1.0 + 2.0 * i / trending.size();
  auto bad = StationarityRunsTest(trending, o);
  ASSERT_TRUE(bad.ok());
  EXPECT_FALSE(bad->runs.accepted) << bad->runs.message;
  EXPECT_LT(bad->runs.kappa, 0.0);
}

TEST(RunsTest, RefusesNaNWithItsIndex) {
  std::vector<double> x = {1, 2, 3, NAN, 5};
  auto r = RunsTest(x, {});
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("3"), std::string::npos);
}

TEST(JarqueBera, MatchesStatsmodels) {
  const auto x = testing::JsonVector(Ref().at("white").at("x"));
  auto jb = JarqueBera(x);
  ASSERT_TRUE(jb.ok());
  const auto& ref = Ref().at("white").at("jarque_bera");
  EXPECT_NEAR(jb->statistic, ref.at("jb").get<double>(), kStatTol * std::max(1.0, jb->statistic));
  EXPECT_NEAR(jb->p_value, ref.at("pvalue").get<double>(), kPValueRelTol);
  EXPECT_NEAR(jb->skewness, ref.at("skew").get<double>(), kStatTol);
  EXPECT_NEAR(jb->kurtosis, ref.at("kurtosis").get<double>(), kStatTol);
}

TEST(NormalProbabilityPlot, GaussianDataLieOnTheLine) {
  constexpr double kSigma = 2.0, kMean = 0.3;
  // For n = 2000 normal samples the PPCC is above 0.998 with ~99 % probability (Filliben).
  constexpr double kMinCorrelation = 0.998;
  // Slope ≈ σ within a few standard errors (σ/sqrt(2n) ≈ 0.03).
  constexpr double kSlopeTol = 0.15;
  const auto x = testing::JsonVector(Ref().at("white").at("x"));
  for (auto pos : {PlottingPositions::kBlom, PlottingPositions::kFilliben}) {
    auto plot = NormalProbabilityPlotData(x, pos);
    ASSERT_TRUE(plot.ok());
    EXPECT_TRUE(std::is_sorted(plot->sorted.begin(), plot->sorted.end()));
    EXPECT_TRUE(std::is_sorted(plot->theoretical.begin(), plot->theoretical.end()));
    EXPECT_GT(plot->correlation, kMinCorrelation);
    EXPECT_NEAR(plot->slope, kSigma, kSlopeTol);
    EXPECT_NEAR(plot->intercept, kMean, kSlopeTol);
  }
  // Exponential data bend away from the line.
  std::vector<double> expo(2000);
  for (size_t i = 0; i < expo.size(); ++i) expo[i] = -std::log((i + 0.5) / 2000.0);
  auto bent = NormalProbabilityPlotData(expo);
  ASSERT_TRUE(bent.ok());
  EXPECT_LT(bent->correlation, kMinCorrelation);
}

TEST(Acf, MatchesStatsmodelsAcfAndPacf) {
  const auto x = testing::JsonVector(Ref().at("arma_series").at("x"));
  const auto& ref = Ref().at("arma_acf");
  const int nlags = ref.at("nlags");
  auto acf = Acf(x, nlags);
  auto ywm = Pacf(x, nlags, PacfMethod::kYuleWalkerMle);
  auto yw = Pacf(x, nlags, PacfMethod::kYuleWalkerAdjusted);
  ASSERT_TRUE(acf.ok() && ywm.ok() && yw.ok());
  const auto ref_acf = testing::JsonVector(ref.at("acf"));
  const auto ref_ywm = testing::JsonVector(ref.at("pacf_ywm"));
  const auto ref_yw = testing::JsonVector(ref.at("pacf_yw"));
  for (int k = 0; k <= nlags; ++k) {
    const auto i = static_cast<size_t>(k);
    EXPECT_NEAR((*acf)[i], ref_acf[i], kStatTol) << "lag " << k;
    EXPECT_NEAR((*ywm)[i], ref_ywm[i], kStatTol) << "lag " << k;
    EXPECT_NEAR((*yw)[i], ref_yw[i], kStatTol) << "lag " << k;
  }
  const auto w = testing::JsonVector(Ref().at("white").at("x"));
  auto wacf = Acf(w, 10);
  auto wpacf = Pacf(w, 10);
  ASSERT_TRUE(wacf.ok() && wpacf.ok());
  const auto ref_wacf = testing::JsonVector(Ref().at("white").at("acf"));
  const auto ref_wpacf = testing::JsonVector(Ref().at("white").at("pacf_ywm"));
  for (size_t k = 0; k <= 10; ++k) {
    EXPECT_NEAR((*wacf)[k], ref_wacf[k], kStatTol);
    EXPECT_NEAR((*wpacf)[k], ref_wpacf[k], kStatTol);
  }
}

TEST(Pacf, RefusesTooManyLags) {
  std::vector<double> x(10, 1.0);
  x[3] = 2.0;
  EXPECT_FALSE(Pacf(x, 5).ok());
}

}  // namespace
}  // namespace accelpos::noise
