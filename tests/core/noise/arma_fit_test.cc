#include "core/noise/arma_fit.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/Cholesky>

#include "core/noise/arma_likelihood.h"
#include "tests/core/noise/noise_testing.h"

namespace accelpos::noise {
namespace {

// Our Kalman filter and statsmodels' evaluate the same exact likelihood; 1e-3 absolute is
// the brief's bound (both are exact: expect agreement to ~1e-8).
constexpr double kLlfAtTheirParamsTol = 1e-3;
// Both optimise the same likelihood; statsmodels' L-BFGS stops at a projected gradient of
// ~1e-5 on ln L, so its optimum may be lower than ours by ~1e-5, never higher by > 1e-2.
constexpr double kLlfOptimumSlack = 1e-2;
// Coefficients of well-identified models: at Δ ln L ≤ 1e-4 from the optimum with Fisher
// information ~N per parameter, the coefficients differ by ≲ sqrt(2e-4/3000) ≈ 3e-4.
constexpr double kWellIdentifiedCoefTol = 1e-3;
// Weakly identified ARMA(3,2): compare spectra; two near-optimal fits differ mostly where
// the spectrum is small. 2 % max relative difference over frequency.
constexpr double kSpectrumRelTol = 0.02;

ArmaModel FromJson(const nlohmann::json& f) {
  ArmaModel m;
  m.p = f.at("p");
  m.q = f.at("q");
  m.ar = f.at("ar").get<std::vector<double>>();
  m.ma = f.at("ma").get<std::vector<double>>();
  m.sigma2 = f.at("sigma2");
  return m;
}

double MaxSpectrumRelDiff(const ArmaModel& a, const ArmaModel& b) {
  double worst = 0;
  for (int i = 0; i <= 500; ++i) {
    const double f = 0.5 * i / 500.0;
    const double sa = ArmaSpectralDensity(a, f), sb = ArmaSpectralDensity(b, f);
    worst = std::max(worst, std::abs(sa - sb) / sb);
  }
  return worst;
}

// ∫|S_a − S_b| df / ∫ S_b df over [0, 1/2]: relative difference of the power.
double PowerWeightedSpectrumDiff(const ArmaModel& a, const ArmaModel& b) {
  double num = 0, den = 0;
  for (int i = 0; i <= 500; ++i) {
    const double f = 0.5 * i / 500.0;
    const double sb = ArmaSpectralDensity(b, f);
    num += std::abs(ArmaSpectralDensity(a, f) - sb);
    den += sb;
  }
  return num / den;
}

// Standard errors of ln S(f) at a fitted model by the delta method: g(f) = ∂ ln S(f)/∂θ and
// the observed information F = −∂² ln L/∂θ² (central differences), se² = gᵀ F⁻¹ g, over
// θ = (ar, ma, ln σ²). Empty when F is not positive definite.
std::vector<double> LogSpectrumStandardErrors(const std::vector<double>& x, const ArmaModel& m,
                                              const std::vector<double>& freqs) {
  const int k = m.p + m.q + 1;
  auto unpack = [&](const Eigen::VectorXd& th) {
    ArmaModel r = m;
    for (int i = 0; i < m.p; ++i) r.ar[static_cast<size_t>(i)] = th(i);
    for (int j = 0; j < m.q; ++j) r.ma[static_cast<size_t>(j)] = th(m.p + j);
    r.sigma2 = std::exp(th(k - 1));
    return r;
  };
  Eigen::VectorXd th(k);
  for (int i = 0; i < m.p; ++i) th(i) = m.ar[static_cast<size_t>(i)];
  for (int j = 0; j < m.q; ++j) th(m.p + j) = m.ma[static_cast<size_t>(j)];
  th(k - 1) = std::log(m.sigma2);
  auto loglik = [&](const Eigen::VectorXd& t) {
    auto l = ArmaExactLogLikelihood(x, unpack(t));
    return l.ok() ? l->loglik : std::nan("");
  };
  // ln L ~ 4e3 is exact to ~1e-12 relative: h = 1e-3 gives second differences good to
  // ~1e-9·4e3/1e-6 ≈ 1e-2 of entries ~ N = 3000.
  constexpr double kH = 1e-3;
  Eigen::MatrixXd info(k, k);
  const double l0 = loglik(th);
  for (int a = 0; a < k; ++a) {
    for (int b = a; b < k; ++b) {
      Eigen::VectorXd e_a = Eigen::VectorXd::Zero(k), e_b = Eigen::VectorXd::Zero(k);
      e_a(a) = kH;
      e_b(b) = kH;
      const double d = a == b ? (loglik(th + e_a) - 2 * l0 + loglik(th - e_a)) / (kH * kH)
                              : (loglik(th + e_a + e_b) - loglik(th + e_a - e_b) -
                                 loglik(th - e_a + e_b) + loglik(th - e_a - e_b)) /
                                    (4 * kH * kH);
      info(a, b) = info(b, a) = -d;
    }
  }
  Eigen::LLT<Eigen::MatrixXd> llt(info);
  if (llt.info() != Eigen::Success) return {};
  std::vector<double> se;
  for (double f : freqs) {
    Eigen::VectorXd g(k);
    for (int a = 0; a < k; ++a) {
      Eigen::VectorXd e = Eigen::VectorXd::Zero(k);
      e(a) = 1e-6;
      g(a) = (std::log(ArmaSpectralDensity(unpack(th + e), f)) -
              std::log(ArmaSpectralDensity(unpack(th - e), f))) /
             2e-6;
    }
    se.push_back(std::sqrt(g.dot(llt.solve(g))));
  }
  return se;
}

// Two near-optimal fits of a weakly identified model on the same data. With ln L quadratic
// about our optimum θ̂ (zero gradient), Δθ = θ_ref − θ̂ has ΔθᵀFΔθ = 2 Δ ln L, and by
// Cauchy–Schwarz |Δ ln S(f)| ≈ |g(f)ᵀΔθ| ≤ sqrt(2 Δ ln L) · se(f): the spectra may differ
// only as far as the likelihood gap and the spectrum's own standard errors allow. The factor
// 2 covers the quadratic approximation over the gap (the two optima have different root
// structures) and the finite-difference information; Δ ln L is floored at 0.5 (a 1σ step),
// the resolution of a "same fit" statement.
constexpr double kSpectrumSeFactor = 2.0;
constexpr double kMinLoglikGap = 0.5;

TEST(ArmaFit, LikelihoodAtStatsmodelsParamsMatchesItsLlf) {
  const auto x = testing::JsonVector(testing::NoiseReference().at("arma_series").at("x"));
  for (const auto& f : testing::NoiseReference().at("arma_fits")) {
    auto l = ArmaExactLogLikelihood(x, FromJson(f));
    ASSERT_TRUE(l.ok()) << l.status().ToString();
    EXPECT_NEAR(l->loglik, f.at("llf").get<double>(), kLlfAtTheirParamsTol)
        << "ARMA(" << f.at("p") << "," << f.at("q") << ")";
  }
}

TEST(ArmaFit, OptimumIsAtLeastStatsmodelsAndCoefficientsAgreeWhenIdentified) {
  const auto x = testing::JsonVector(testing::NoiseReference().at("arma_series").at("x"));
  ArmaFitOptions o;
  o.demean = false;  // statsmodels' trend='n' fits the raw series
  for (const auto& f : testing::NoiseReference().at("arma_fits")) {
    const ArmaModel ref = FromJson(f);
    auto fit = FitArma(x, ref.p, ref.q, o);
    ASSERT_TRUE(fit.ok()) << fit.status().ToString();
    const std::string name = "ARMA(" + std::to_string(ref.p) + "," + std::to_string(ref.q) + ")";
    EXPECT_TRUE(fit->summary.converged) << name << ": " << fit->summary.message;
    EXPECT_GE(fit->loglik, f.at("llf").get<double>() - kLlfOptimumSlack) << name;
    // Same definitions (k = p + q + 1): the criteria differ exactly by −2 Δ ln L.
    const double dll = fit->loglik - f.at("llf").get<double>();
    EXPECT_NEAR(fit->aic - f.at("aic").get<double>(), -2 * dll, 1e-6) << name;
    EXPECT_NEAR(fit->bic - f.at("bic").get<double>(), -2 * dll, 1e-6) << name;
    EXPECT_NEAR(fit->hqic - f.at("hqic").get<double>(), -2 * dll, 1e-6) << name;
    EXPECT_TRUE(fit->roots.stationary && fit->roots.invertible) << name;
    if (ref.p + ref.q <= 2) {
      for (int i = 0; i < ref.p; ++i) {
        EXPECT_NEAR(fit->model.ar[static_cast<size_t>(i)], ref.ar[static_cast<size_t>(i)],
                    kWellIdentifiedCoefTol)
            << name;
      }
      for (int j = 0; j < ref.q; ++j) {
        EXPECT_NEAR(fit->model.ma[static_cast<size_t>(j)], ref.ma[static_cast<size_t>(j)],
                    kWellIdentifiedCoefTol)
            << name;
      }
      EXPECT_NEAR(fit->model.sigma2, ref.sigma2, kWellIdentifiedCoefTol * ref.sigma2) << name;
    } else {
      // Weakly identified: our optimum (higher ln L) may be another local optimum with a
      // different root structure; its spectrum must still carry the same power, within the
      // sampling error of a 6-parameter spectrum on 3000 samples.
      std::vector<double> freqs;
      for (int i = 0; i <= 50; ++i) freqs.push_back(0.5 * i / 50.0);
      const std::vector<double> se = LogSpectrumStandardErrors(x, fit->model, freqs);
      ASSERT_EQ(se.size(), freqs.size()) << name << ": observed information not positive definite";
      const double gap = std::max(dll, kMinLoglikGap);
      for (size_t i = 0; i < freqs.size(); ++i) {
        const double d = std::abs(std::log(ArmaSpectralDensity(fit->model, freqs[i])) -
                                  std::log(ArmaSpectralDensity(ref, freqs[i])));
        EXPECT_LE(d, kSpectrumSeFactor * std::sqrt(2.0 * gap) * se[i])
            << name << " f " << freqs[i] << " se " << se[i] << " dlnL " << dll;
      }
      // And the power: the earlier integrated criterion, now with the same bound.
      EXPECT_LT(PowerWeightedSpectrumDiff(fit->model, ref),
                kSpectrumSeFactor * std::sqrt(2.0 * gap) * *std::max_element(se.begin(), se.end()))
          << name;
      // Started at statsmodels' estimate, we stay at their optimum: same spectrum.
      ArmaFitOptions warm = o;
      warm.start = ref;
      auto local = FitArma(x, ref.p, ref.q, warm);
      ASSERT_TRUE(local.ok()) << local.status().ToString();
      EXPECT_GE(local->loglik, f.at("llf").get<double>() - kLlfOptimumSlack) << name;
      EXPECT_LT(MaxSpectrumRelDiff(local->model, ref), kSpectrumRelTol) << name;
    }
  }
}

TEST(ArmaFit, InjectedArmaNoiseOnStaticDataIsRecovered) {
  // Static gyro: offset 0.02 rad/s plus ARMA(2,1) noise, as the seed's HF part.
  ArmaModel truth;
  truth.p = 2;
  truth.q = 1;
  truth.ar = {0.9, -0.3};
  truth.ma = {0.5};
  truth.sigma2 = 1e-6;
  auto x = testing::SimulateArma(truth, 50000, 2024);
  for (double& v : x) v += 0.02;
  ArmaFitOptions o;
  auto fit = FitArma(x, 2, 1, o);
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  EXPECT_NEAR(fit->mean, 0.02, 1e-4);  // σ_x/√N·(1/(1−Σa))-ish ≈ 2e-5
  // 2(ln L̂ − ln L_true) ~ χ²(4): below 18.5 with 99.9 % probability, never negative.
  std::vector<double> xd = x;
  for (double& v : xd) v -= fit->mean;
  auto l_true = ArmaExactLogLikelihood(xd, truth);
  ASSERT_TRUE(l_true.ok());
  EXPECT_GE(fit->loglik, l_true->loglik);
  EXPECT_LT(2 * (fit->loglik - l_true->loglik), 18.5);
  // Spectrum: relative standard error of an ARMA spectrum with 4 parameters on 5e4 samples is
  // ~sqrt(8/N) ≈ 1.3 %; allow 4σ-ish.
  constexpr double kInjectedSpectrumTol = 0.06;
  EXPECT_LT(MaxSpectrumRelDiff(fit->model, truth), kInjectedSpectrumTol);
}

TEST(ArmaFit, SelectionOverSeedCandidatesPrefersAdequateModel) {
  ArmaModel truth;
  truth.p = 2;
  truth.q = 1;
  truth.ar = {0.9, -0.3};
  truth.ma = {0.5};
  truth.sigma2 = 1.0;
  const auto x = testing::SimulateArma(truth, 20000, 77);
  auto sel = SelectArmaOrder(x, SeedCandidateOrders(), InformationCriterion::kBic, {});
  ASSERT_TRUE(sel.ok()) << sel.status().ToString();
  EXPECT_EQ(sel->fits.size(), 14u);  // 4 AR + 1 + 2 + 3 + 4
  const ArmaFit& best = sel->fits[sel->best];
  // BIC is consistent: with 2e4 samples it picks the true order (or a model equivalent in
  // spectrum); AR(1)/AR(2) are far worse.
  EXPECT_GE(best.model.p + best.model.q, 3);
  constexpr double kSelectedSpectrumTol = 0.1;
  EXPECT_LT(MaxSpectrumRelDiff(best.model, truth), kSelectedSpectrumTol);
  // The seed's AIC and the likelihood AIC rank AR(1) below the selected model alike.
  EXPECT_LT(best.seed_aic, sel->fits[0].seed_aic);
  EXPECT_LT(best.aic, sel->fits[0].aic);
}

TEST(ArmaFit, CssAndHannanRissanenAreCloseToMleOnLongSeries) {
  ArmaModel truth;
  truth.p = 1;
  truth.q = 1;
  truth.ar = {0.7};
  truth.ma = {0.3};
  truth.sigma2 = 1.0;
  const auto x = testing::SimulateArma(truth, 100000, 5);
  ArmaFitOptions o;
  auto mle = FitArma(x, 1, 1, o);
  o.estimator = ArmaEstimator::kCss;
  auto css = FitArma(x, 1, 1, o);
  o.estimator = ArmaEstimator::kHannanRissanen;
  auto hr = FitArma(x, 1, 1, o);
  ASSERT_TRUE(mle.ok() && css.ok() && hr.ok());
  // CSS differs from the MLE by O(1/N) (conditioning on one sample); HR by O(1/√N)·c.
  constexpr double kCssTol = 1e-3, kHrTol = 0.02;
  EXPECT_NEAR(css->model.ar[0], mle->model.ar[0], kCssTol);
  EXPECT_NEAR(css->model.ma[0], mle->model.ma[0], kCssTol);
  EXPECT_NEAR(hr->model.ar[0], mle->model.ar[0], kHrTol);
  EXPECT_NEAR(hr->model.ma[0], mle->model.ma[0], kHrTol);
  EXPECT_GE(mle->loglik, css->loglik - 1e-6);
  EXPECT_GE(mle->loglik, hr->loglik);
}

TEST(ArmaFit, RefusesBadInput) {
  auto x = testing::WhiteNoise(1000, 1.0, 3);
  EXPECT_FALSE(FitArma(x, 5, 0, {}).ok());
  EXPECT_FALSE(FitArma(x, 0, 0, {}).ok());
  x[500] = NAN;
  auto r = FitArma(x, 1, 0, {});
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("500"), std::string::npos);
}

}  // namespace
}  // namespace accelpos::noise
