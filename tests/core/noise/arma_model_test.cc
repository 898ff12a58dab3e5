#include "core/noise/arma_model.h"

#include <cmath>

#include <gtest/gtest.h>

#include "core/noise/arma_likelihood.h"
#include "tests/core/noise/noise_testing.h"

namespace accelpos::noise {
namespace {

constexpr double kExactTol = 1e-12;  // closed forms evaluated in double

ArmaModel Model(std::vector<double> ar, std::vector<double> ma, double s2) {
  ArmaModel m;
  m.p = static_cast<int>(ar.size());
  m.q = static_cast<int>(ma.size());
  m.ar = std::move(ar);
  m.ma = std::move(ma);
  m.sigma2 = s2;
  return m;
}

TEST(ArmaModel, Ar1AutocovarianceMatchesClosedForm) {
  const auto m = Model({0.8}, {}, 2.0);
  auto g = ArmaAutocovariance(m, 5);
  ASSERT_TRUE(g.ok());
  for (int k = 0; k <= 5; ++k) {
    EXPECT_NEAR((*g)[static_cast<size_t>(k)], 2.0 * std::pow(0.8, k) / (1 - 0.64), kExactTol * 10);
  }
}

TEST(ArmaModel, Ma1AutocovarianceAndSpectrumIntegrate) {
  const auto m = Model({0.5, -0.3}, {0.4, 0.2}, 1.5);
  auto g = ArmaAutocovariance(m, 3);
  ASSERT_TRUE(g.ok());
  // ∫_{−1/2}^{1/2} S(f) e^{i2πfk} df = γ_k (midpoint rule is spectrally accurate here).
  constexpr int kGrid = 4096;
  constexpr double kQuadTol = 1e-10;
  for (int k = 0; k <= 3; ++k) {
    double s = 0;
    for (int i = 0; i < kGrid; ++i) {
      const double f = -0.5 + (i + 0.5) / kGrid;
      s += ArmaSpectralDensity(m, f) * std::cos(2 * M_PI * f * k) / kGrid;
    }
    EXPECT_NEAR(s, (*g)[static_cast<size_t>(k)], kQuadTol) << "lag " << k;
  }
}

TEST(ArmaModel, StateSpaceIsHarveyFormWithStationaryCovariance) {
  const auto m = Model({0.5, -0.3, 0.1}, {0.4, 0.2, 0.1, 0.05}, 0.7);
  auto ss = ToStateSpace(m);
  ASSERT_TRUE(ss.ok());
  EXPECT_EQ(ss->dim, 5);  // max(p, q + 1)
  EXPECT_EQ(ss->f(2, 0), 0.1);
  EXPECT_EQ(ss->f(3, 0), 0.0);
  EXPECT_EQ(ss->f(0, 1), 1.0);
  EXPECT_EQ(ss->g(4), 0.05);
  const ArmaMatrix resid = ss->f * ss->p0 * ss->f.transpose() + ss->q - ss->p0;
  EXPECT_LT(resid.cwiseAbs().maxCoeff(), kExactTol);
}

TEST(ArmaModel, RootsCheckFlagsNonStationaryAndNonInvertible) {
  EXPECT_TRUE(CheckArmaRoots(Model({0.5}, {0.3}, 1)).stationary);
  EXPECT_FALSE(CheckArmaRoots(Model({1.1}, {}, 1)).stationary);
  EXPECT_FALSE(CheckArmaRoots(Model({0.5, 0.6}, {}, 1)).stationary);  // root sum > 1
  EXPECT_FALSE(CheckArmaRoots(Model({0.5}, {1.5}, 1)).invertible);
  EXPECT_FALSE(ToStateSpace(Model({1.1}, {}, 1)).ok());
  // 1 − 1.2 z + 0.32 z² = (1 − 0.8 z)(1 − 0.4 z): inverse roots 0.8 and 0.4.
  const auto r = CheckArmaRoots(Model({1.2, -0.32}, {}, 1));
  EXPECT_NEAR(r.max_ar_modulus, 0.8, kExactTol);
}

TEST(ArmaModel, MonahanTransformRoundTripsAndStaysStationary) {
  for (const std::vector<double>& u :
       {std::vector<double>{0.3}, {-2.0, 1.0, 0.5}, {5.0, -5.0, 3.0, -1.0}}) {
    const auto c = ConstrainStationary(u);
    const auto m = Model(c, {}, 1.0);
    EXPECT_TRUE(CheckArmaRoots(m).stationary);
    const auto back = UnconstrainStationary(c);
    for (size_t i = 0; i < u.size(); ++i)
      EXPECT_NEAR(back[i], u[i], 1e-9 * std::max(1.0, std::abs(u[i])));
  }
}

TEST(ArmaModel, RejectsInconsistentSizes) {
  ArmaModel m = Model({0.5}, {}, 1.0);
  m.p = 2;
  EXPECT_FALSE(ValidateArmaModel(m).ok());
  m = Model({0.5}, {}, -1.0);
  EXPECT_FALSE(ValidateArmaModel(m).ok());
}

TEST(ArmaLikelihood, SteadyStateGainChangesLikelihoodBelowTolerance) {
  const auto m = Model({0.6, -0.2}, {0.5}, 1.3);
  const auto x = testing::SimulateArma(m, 20000, 99);
  ArmaLikelihoodOptions exact_opt;
  exact_opt.steady_state_tolerance = 0.0;
  auto full = ArmaExactLogLikelihood(x, m, exact_opt);
  auto fast = ArmaExactLogLikelihood(x, m);
  ASSERT_TRUE(full.ok() && fast.ok());
  EXPECT_GT(fast->steady_state_from, 0);
  EXPECT_LT(fast->steady_state_from, 200);  // geometric convergence, |MA root| = 0.5
  // Relative P error ≤ 1e-12 per step over 2e4 samples: |Δ ln L| ≲ 1e-7.
  constexpr double kSteadyStateTol = 1e-6;
  EXPECT_NEAR(fast->loglik, full->loglik, kSteadyStateTol);
  // Concentrated likelihood ≥ exact at any σ², equal at σ̂².
  auto conc = ArmaConcentratedLogLikelihood(x, m);
  ASSERT_TRUE(conc.ok());
  ArmaModel at_hat = m;
  at_hat.sigma2 = conc->sigma2_hat;
  auto e = ArmaExactLogLikelihood(x, at_hat);
  ASSERT_TRUE(e.ok());
  EXPECT_NEAR(e->loglik, conc->loglik, 1e-8);
  EXPECT_GE(conc->loglik, fast->loglik);
}

TEST(ArmaLikelihood, RefusesNaNWithItsIndex) {
  auto x = testing::WhiteNoise(100, 1.0, 2);
  x[42] = NAN;
  auto l = ArmaExactLogLikelihood(x, Model({0.5}, {}, 1.0));
  ASSERT_FALSE(l.ok());
  EXPECT_NE(l.status().message().find("42"), std::string::npos);
}

}  // namespace
}  // namespace accelpos::noise
