#include "core/noise/chi2.h"

#include <cmath>

#include <gtest/gtest.h>

#include "tests/core/noise/noise_testing.h"

namespace accelpos::noise {
namespace {

// scipy's chi2.ppf (Cephes igami + refinement) is good to ~1e-13 relative; our Newton
// iteration stops at a 1e-15 step in ln x. 1e-10 leaves room for both.
constexpr double kChi2QuantileRelTol = 1e-10;
// Acklam + one Halley step is accurate to a few ulp; scipy's ndtri likewise.
constexpr double kNormalQuantileRelTol = 1e-13;
// P(Q(p)) round trip: limited only by the series/continued-fraction accuracy (~1e-15).
constexpr double kRoundTripTol = 1e-13;

TEST(Chi2Quantile, MatchesScipyPpf) {
  for (const auto& q : testing::NoiseReference().at("chi2_ppf")) {
    const double dof = q.at("dof"), p = q.at("p"), x = q.at("x");
    EXPECT_NEAR(Chi2Quantile(p, dof), x, kChi2QuantileRelTol * x) << "dof " << dof << " p " << p;
  }
}

TEST(NormalQuantile, MatchesScipyPpf) {
  for (const auto& q : testing::NoiseReference().at("norm_ppf")) {
    const double p = q.at("p"), x = q.at("x");
    EXPECT_NEAR(NormalQuantile(p), x, kNormalQuantileRelTol * std::max(1.0, std::abs(x)))
        << "p " << p;
  }
}

TEST(RegularizedGamma, InverseRoundTripsAndComplements) {
  for (double a : {0.05, 0.5, 1.0, 3.3, 20.0, 500.0}) {
    for (double p : {1e-10, 0.01, 0.3, 0.5, 0.9, 0.999999}) {
      const double x = InverseRegularizedGammaP(a, p);
      EXPECT_NEAR(RegularizedGammaP(a, x), p, kRoundTripTol * std::max(p, 1e-3)) << a << " " << p;
      EXPECT_NEAR(RegularizedGammaP(a, x) + RegularizedGammaQ(a, x), 1.0, kRoundTripTol);
    }
  }
}

TEST(RegularizedGamma, ExponentialCaseIsClosedForm) {
  // a = 1: P(1, x) = 1 − e^−x.
  for (double x : {1e-6, 0.3, 1.0, 2.0, 10.0, 50.0}) {
    EXPECT_NEAR(RegularizedGammaP(1.0, x), -std::expm1(-x), kRoundTripTol);
    EXPECT_NEAR(RegularizedGammaQ(1.0, x) / std::exp(-x), 1.0, kRoundTripTol);
  }
}

TEST(Chi2, InvalidArgumentsGiveNaN) {
  EXPECT_TRUE(std::isnan(RegularizedGammaP(-1.0, 1.0)));
  EXPECT_TRUE(std::isnan(Chi2Quantile(1.5, 3.0)));
  EXPECT_TRUE(std::isnan(NormalQuantile(-0.1)));
  EXPECT_TRUE(std::isinf(NormalQuantile(1.0)));
}

}  // namespace
}  // namespace accelpos::noise
