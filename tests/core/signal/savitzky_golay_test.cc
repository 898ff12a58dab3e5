#include "core/signal/savitzky_golay.h"

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/core/signal/signal_reference_testing.h"

namespace accelpos::signal {
namespace {

using testing::MaxRelativeError;
using testing::SignalReference;
using testing::ToVector;

// Coefficients vs the exact (rational-arithmetic) values of the reference script: our QR on a
// Vandermonde scaled to [-1, 1] has a condition number below ~100, so a few hundred ulps
// at most; 1e-12 relative to the largest coefficient.
constexpr double kCoeffRelTol = 1e-12;
// Order >= 10: the square equispaced Vandermonde (window 13, order 12) has cond ~1e4–1e5
// even when scaled, so cond·eps ≈ 1e-11; 1e-10.
constexpr double kHighOrderCoeffRelTol = 1e-10;
// Filtered outputs (interior from exact coefficients, edges from SciPy's np.polyfit): sums of
// 301 products of O(1) data; our edges go through a QR instead of polyfit's lstsq.
// 1e-9 relative to the largest output.
constexpr double kFilterRelTol = 1e-9;
// Streaming vs batch interior: the same coefficients (streaming folds the symmetric halves,
// averaging c[k] and c[W−1−k], which agree to a few ulps) summed in a different order:
// ~W·eps·Σ|c·x| ≈ 1e-14 for these O(2) signals; 1e-13.
constexpr double kStreamVsBatchAbsTol = 1e-13;
// The derivative outputs are ~1e3 times the values (delta = 1 ms): the same relative margin.
constexpr double kStreamVsBatchDerivAbsTol = 1e-10;
// A constant window: coefficient sums are 1 (smoothing) and 0 (derivative) up to rounding.
constexpr double kConstantAbsTol = 1e-14;
// |H| at the bisected cut-off: the bracket is a few ulps of f wide; |H| itself is a sum of 301
// terms (rounding ~1e-15).
constexpr double kGainAtCutoffTol = 1e-9;
// Derivative of a polynomial of degree <= order is reproduced exactly up to rounding of
// the O(1e3) signal values times the coefficient sums.
constexpr double kPolynomialAbsTol = 1e-8;
// Cut-offs are quoted to 0.01 Hz in positioning-math.md §8.
constexpr double kQuotedCutoffTolHz = 0.005;
// Our bisection vs SciPy's brentq (xtol 1e-12 Hz) on freqz of the exact coefficients; |H|
// rounding (~1e-15) over the slope (~0.1 /Hz) adds ~1e-14 Hz. 1e-9 Hz leaves room for
// brentq's stopping rule.
constexpr double kCutoffVsScipyTolHz = 1e-9;

SavitzkyGolayOptions Options(int window, int order, double delta = 1.0) {
  SavitzkyGolayOptions o;
  o.window_length = window;
  o.polynomial_order = order;
  o.delta_s = delta;
  return o;
}

TEST(SavitzkyGolayCoefficients, MatchScipySavgolCoeffs) {
  const auto& cases = SignalReference()["savgol"]["coeffs"];
  ASSERT_FALSE(cases.empty());
  for (const auto& c : cases) {
    const auto opts = Options(c["window"], c["order"], c["delta"]);
    const auto got = SavitzkyGolayCoefficients(opts, c["deriv"], c["pos"]);
    ASSERT_TRUE(got.ok()) << got.status().ToString();
    const Eigen::VectorXd want = ToVector(c["coeffs"]);
    const double tol = c["order"].get<int>() >= 10 ? kHighOrderCoeffRelTol : kCoeffRelTol;
    EXPECT_LT(MaxRelativeError(*got, want), tol)
        << "window " << c["window"] << " order " << c["order"] << " deriv " << c["deriv"] << " pos "
        << c["pos"];
  }
}

TEST(SavitzkyGolayCoefficients, DerivAboveOrderIsZero) {
  const auto got = SavitzkyGolayCoefficients(Options(7, 2), 3);
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(got->cwiseAbs().maxCoeff(), 0.0);
}

TEST(SavitzkyGolayFilter, InterpModeMatchesScipy) {
  const auto& ref = SignalReference()["savgol"];
  for (const auto& c : ref["filters"]) {
    const Eigen::VectorXd x = ToVector(ref["inputs"][c["input"].get<std::string>()]);
    const auto got =
        SavitzkyGolayFilter(x, Options(c["window"], c["order"], c["delta"]), c["deriv"]);
    ASSERT_TRUE(got.ok()) << got.status().ToString();
    const Eigen::VectorXd want = ToVector(c["output"]);
    const int m = c["window"].get<int>() / 2;
    const Eigen::Index n = want.size();
    EXPECT_LT(MaxRelativeError(got->output, want), kFilterRelTol) << c["name"];
    // The edges separately, so an interior match cannot hide an edge error.
    EXPECT_LT(MaxRelativeError(got->output.head(m), want.head(m), want.cwiseAbs().maxCoeff()),
              kFilterRelTol)
        << c["name"] << " (first edge)";
    EXPECT_LT(MaxRelativeError(got->output.tail(m), want.tail(m), want.cwiseAbs().maxCoeff()),
              kFilterRelTol)
        << c["name"] << " (last edge)";
    EXPECT_EQ(got->summary.edge_samples, m);
    EXPECT_EQ(n, x.size());
  }
}

TEST(SavitzkyGolayFilter, DerivativeOfPolynomialIsExact) {
  // x(t) = 2 + 3t − 4t² + 0.5t³ − 0.25t⁴ sampled at 1 kHz over 1.2 s: an order-4 SG
  // reproduces it and its derivative everywhere, edges included.
  const double dt = 1e-3;
  const int n = 1200;
  Eigen::VectorXd x(n), dx(n);
  for (int i = 0; i < n; ++i) {
    const double t = i * dt;
    x(i) = 2 + 3 * t - 4 * t * t + 0.5 * t * t * t - 0.25 * t * t * t * t;
    dx(i) = 3 - 8 * t + 1.5 * t * t - 1.0 * t * t * t;
  }
  const auto opts = Options(301, 4, dt);
  const auto smooth = SavitzkyGolayFilter(x, opts, 0);
  const auto deriv = SavitzkyGolayFilter(x, opts, 1);
  ASSERT_TRUE(smooth.ok() && deriv.ok());
  EXPECT_LT((smooth->output - x).cwiseAbs().maxCoeff(), kPolynomialAbsTol);
  EXPECT_LT((deriv->output - dx).cwiseAbs().maxCoeff(), kPolynomialAbsTol);
}

TEST(StreamingSavitzkyGolay, EqualsBatchInteriorWithHalfWindowLatency) {
  const auto& ref = SignalReference()["savgol"];
  const Eigen::VectorXd x = ToVector(ref["inputs"]["long"]);
  const auto opts = Options(301, 4, 1e-3);
  const auto smooth = SavitzkyGolayFilter(x, opts, 0);
  const auto deriv = SavitzkyGolayFilter(x, opts, 1);
  ASSERT_TRUE(smooth.ok() && deriv.ok());
  auto stream = StreamingSavitzkyGolay::Create(opts);
  ASSERT_TRUE(stream.ok());
  EXPECT_EQ(stream->latency_samples(), 150);
  const int m = stream->latency_samples();
  int outputs = 0;
  for (Eigen::Index k = 0; k < x.size(); ++k) {
    SavitzkyGolayEstimate e;
    if (!stream->Push(x(k), &e)) {
      EXPECT_LT(k, 300) << "no estimate after the window filled";
      continue;
    }
    EXPECT_GE(k, 300) << "estimate before the window filled";
    const Eigen::Index centre = k - m;  // the stated latency
    EXPECT_NEAR(e.value, smooth->output(centre), kStreamVsBatchAbsTol) << "sample " << centre;
    EXPECT_NEAR(e.first_derivative, deriv->output(centre), kStreamVsBatchDerivAbsTol)
        << "sample " << centre;  // derivative values are 1e3 times larger (delta = 1 ms)
    ++outputs;
  }
  EXPECT_EQ(outputs, x.size() - 300);
}

TEST(StreamingSavitzkyGolay, ResetRestartsTheWindow) {
  auto stream = StreamingSavitzkyGolay::Create(Options(5, 2));
  ASSERT_TRUE(stream.ok());
  SavitzkyGolayEstimate e;
  for (int i = 0; i < 5; ++i) (void)stream->Push(1000.0, &e);
  stream->Reset();
  for (int i = 0; i < 4; ++i) EXPECT_FALSE(stream->Push(1.0, &e));
  ASSERT_TRUE(stream->Push(1.0, &e));
  EXPECT_NEAR(e.value, 1.0, kConstantAbsTol);  // constant in, constant out; 1000 forgotten
  EXPECT_NEAR(e.first_derivative, 0.0, kConstantAbsTol);
}

// The value-only path (the rls front end's five smoothers) gives Push()'s value bit for bit,
// window filling included, for a window whose half is and is not a multiple of the 8 lanes.
TEST(StreamingSavitzkyGolay, PushValueIsPushsValueExactly) {
  for (int window : {301, 21, 7}) {
    auto both = StreamingSavitzkyGolay::Create(Options(window, window > 5 ? 4 : 2));
    ASSERT_TRUE(both.ok());
    auto value_only = *both;
    for (int i = 0; i < 2000; ++i) {
      const double x = std::sin(0.013 * i) + 0.1 * std::cos(1.7 * i * i);
      SavitzkyGolayEstimate e;
      double v = -1.0;
      const bool ready = both->Push(x, &e);
      ASSERT_EQ(value_only.PushValue(x, &v), ready) << i;
      if (ready) {
        EXPECT_EQ(v, e.value) << window << " at " << i;
      }
    }
  }
}

TEST(SavitzkyGolayCutoff, SchaferFormulaGives526HzFor4And301At1kHz) {
  const auto fc = SchaferCutoffHz(Options(301, 4), 1000.0);
  ASSERT_TRUE(fc.ok());
  EXPECT_NEAR(*fc, 5.26, kQuotedCutoffTolHz);
}

TEST(SavitzkyGolayCutoff, ComputedResponseGives562HzAndMatchesScipy) {
  const auto fc = SavitzkyGolayCutoffHz(Options(301, 4), 1000.0);
  ASSERT_TRUE(fc.ok());
  ASSERT_TRUE(fc->converged) << fc->message;
  EXPECT_NEAR(fc->cutoff_hz, 5.62, kQuotedCutoffTolHz);
  EXPECT_NEAR(fc->cutoff_hz, SignalReference()["savgol"]["cutoff_4_301_1khz_hz"].get<double>(),
              kCutoffVsScipyTolHz);
  const auto c = SavitzkyGolayCoefficients(Options(301, 4), 0);
  ASSERT_TRUE(c.ok());
  EXPECT_NEAR(CoefficientGain(*c, fc->cutoff_hz, 1000.0), 1.0 / std::sqrt(2.0), kGainAtCutoffTol);
}

TEST(SavitzkyGolayOptions, ValidateNamesTheField) {
  using ::testing::HasSubstr;
  EXPECT_THAT(Options(300, 4).Validate().message(), HasSubstr("window_length"));
  EXPECT_THAT(Options(3, 4).Validate().message(), HasSubstr("window_length"));
  EXPECT_THAT(Options(5, -1).Validate().message(), HasSubstr("polynomial_order"));
  EXPECT_THAT(Options(5, 2, 0.0).Validate().message(), HasSubstr("delta_s"));
  EXPECT_TRUE(Options(301, 4).Validate().ok());
  const auto pos = SavitzkyGolayCoefficients(Options(5, 2), 0, 5);
  EXPECT_THAT(pos.status().message(), HasSubstr("pos"));
  const auto neg = SavitzkyGolayCoefficients(Options(5, 2), -1);
  EXPECT_THAT(neg.status().message(), HasSubstr("deriv"));
  const Eigen::VectorXd short_x = Eigen::VectorXd::Ones(10);
  const auto too_short = SavitzkyGolayFilter(short_x, Options(11, 2));
  EXPECT_EQ(too_short.status().code(), StatusCode::kInvalidArgument);
  EXPECT_FALSE(StreamingSavitzkyGolay::Create(Options(4, 2)).ok());
}

// The folded window's AVX2 clone against the baseline (SSE2) one, bit for bit, for every
// half-window length up to 160 (the 8-wide blocks and every tail), values and coefficients of
// mixed sign and magnitude: the pipeline's smoothers give the same bits on every CPU
// (core/common/simd.h). Pairing the lanes differently in the reduction fails this.
TEST(SavitzkyGolay, FoldedDotClonesGiveTheSameBits) {
  if (!CpuSupports(SimdLevel::kAvx2)) GTEST_SKIP() << "this CPU has no AVX2";
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<double> old(160), young(160), c0(160), c1(160);
  for (int m = 0; m <= 160; ++m) {
    for (int i = 0; i < m; ++i) {
      old[i] = u(rng) * std::pow(10.0, 3.0 * u(rng));
      young[i] = u(rng) * std::pow(10.0, 3.0 * u(rng));
      c0[i] = u(rng);
      c1[i] = u(rng);
    }
    const double c0_mid = u(rng), x_mid = u(rng);
    double v_base = 0.0, d_base = 0.0, v_avx = 0.0, d_avx = 0.0, v_only = 0.0;
    internal::FoldedDualDotWith(SimdLevel::kBaseline, old.data(), young.data(), c0.data(),
                                c1.data(), m, c0_mid, x_mid, &v_base, &d_base);
    internal::FoldedDualDotWith(SimdLevel::kAvx2, old.data(), young.data(), c0.data(), c1.data(), m,
                                c0_mid, x_mid, &v_avx, &d_avx);
    internal::FoldedDualDotWith(SimdLevel::kAvx2, old.data(), young.data(), c0.data(), nullptr, m,
                                c0_mid, x_mid, &v_only, nullptr);
    EXPECT_EQ(v_base, v_avx) << m;
    EXPECT_EQ(d_base, d_avx) << m;
    EXPECT_EQ(v_base, v_only) << m;
  }
}

}  // namespace
}  // namespace accelpos::signal
