#include "core/noise/allan_coefficients.h"

#include <cmath>

#include <gtest/gtest.h>
#include <Eigen/QR>

#include "core/noise/nnls.h"
#include "tests/core/noise/noise_testing.h"

namespace accelpos::noise {
namespace {

TEST(Nnls, MatchesUnconstrainedWhenFeasibleAndClampsOtherwise) {
  Eigen::MatrixXd a(4, 2);
  a << 1, 0, 0, 1, 1, 1, 2, 1;
  const Eigen::Vector2d x_true(2.0, 3.0);
  auto r = SolveNnls(a, a * x_true);
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->summary.converged);
  EXPECT_NEAR((r->x - x_true).norm(), 0.0, 1e-12);
  // b pulls x_1 negative: the constrained optimum has x_1 = 0.
  auto c = SolveNnls(a, a * Eigen::Vector2d(-1.0, 3.0));
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->x(0), 0.0);
  EXPECT_GT(c->x(1), 0.0);
  // KKT: the gradient of the active (zero) variable points into the constraint.
  const Eigen::VectorXd w = a.transpose() * (a * Eigen::Vector2d(-1.0, 3.0) - a * c->x);
  EXPECT_LE(w(0), 1e-12);
  EXPECT_NEAR(w(1), 0.0, 1e-12);
}

TEST(IeeeModel, ReadOffPointsRecoverEachCoefficient) {
  // Each term alone: ADEV at its read-off τ equals the coefficient (IEEE 952 Annex C).
  IeeeNoiseCoefficients c;
  c.quantization_q_rad = 2.0;
  EXPECT_NEAR(std::sqrt(IeeeModelAvar(c, std::sqrt(3.0))), 2.0, 1e-12);
  c = {};
  c.angle_random_walk_n_rad_per_sqrt_s = 3.0;
  EXPECT_NEAR(std::sqrt(IeeeModelAvar(c, 1.0)), 3.0, 1e-12);
  c = {};
  c.rate_random_walk_k_rad_per_s_sqrt_s = 5.0;
  EXPECT_NEAR(std::sqrt(IeeeModelAvar(c, 3.0)), 5.0, 1e-12);
  c = {};
  c.rate_ramp_r_rad_s2 = 7.0;
  EXPECT_NEAR(std::sqrt(IeeeModelAvar(c, std::sqrt(2.0))), 7.0, 1e-12);
  c = {};
  c.bias_instability_b_rad_s = 1.0;
  EXPECT_NEAR(std::sqrt(IeeeModelAvar(c, 123.0)), 0.664, 1e-3);
}

// White rate noise (ARW N) plus a rate random walk (K), 1.5 M samples at 500 Hz.
struct WhitePlusWalk {
  static constexpr double kTau0 = 0.002;
  static constexpr double kN = 1e-3;  // rad/√s: per-sample σ = N/√τ0
  static constexpr double kK = 2e-4;  // rad/s/√s: per-sample step σ = K√τ0
  std::vector<double> rate;
  WhitePlusWalk() {
    const size_t n = 1'500'000;
    rate = testing::WhiteNoise(n, kN / std::sqrt(kTau0), 41);
    const auto steps = testing::WhiteNoise(n, kK * std::sqrt(kTau0), 43);
    double walk = 0;
    for (size_t i = 0; i < n; ++i) rate[i] += (walk += steps[i]);
  }
};

TEST(IeeeFit, SlopeLinesAndNnlsRecoverWhitePlusRandomWalk) {
  const WhitePlusWalk sim;
  AllanOptions o;
  o.tau0_s = WhitePlusWalk::kTau0;
  o.grid = TauGrid::kLogSpaced;
  o.points_per_decade = 10;
  auto allan = ComputeAllan(sim.rate, o);
  ASSERT_TRUE(allan.ok());
  // N is read on the short-τ half with thousands of edf: 3 % covers the fixed-slope fit's
  // bias from the K term leaking into the upper end of the range.
  constexpr double kArwRelTol = 0.03;
  // K comes from the long-τ end (τ ≳ 30 s) with few edf: each point has ~±20 % (1σ).
  constexpr double kRrwRelTol = 0.25;
  auto lines = FitIeeeSlopeLines(*allan, {});
  ASSERT_TRUE(lines.ok());
  ASSERT_TRUE(lines->n.present);
  ASSERT_TRUE(lines->k.present);
  EXPECT_NEAR(lines->n.value, WhitePlusWalk::kN, kArwRelTol * WhitePlusWalk::kN);
  EXPECT_NEAR(lines->k.value, WhitePlusWalk::kK, kRrwRelTol * WhitePlusWalk::kK);
  EXPECT_LT(lines->n.lo, lines->n.value);
  EXPECT_GT(lines->n.hi, lines->n.value);

  auto nnls = FitIeeeNnls(*allan, {});
  ASSERT_TRUE(nnls.ok()) << nnls.status().ToString();
  EXPECT_TRUE(nnls->summary.ok) << nnls->summary.message;
  EXPECT_NEAR(nnls->n.value, WhitePlusWalk::kN, kArwRelTol * WhitePlusWalk::kN);
  EXPECT_NEAR(nnls->k.value, WhitePlusWalk::kK, kRrwRelTol * WhitePlusWalk::kK);
  // Terms absent from the simulation stay small: their share of the AVAR is below 5 % at
  // every τ (near the curve's minimum the AVAR points have edf ~ 500, i.e. ~6 % relative
  // scatter, so a spurious floor of that size cannot be excluded by the data).
  constexpr double kAbsentShare = 0.05;
  const auto c = nnls->Coefficients();
  for (const auto& p : allan->points) {
    IeeeNoiseCoefficients others = c;
    others.angle_random_walk_n_rad_per_sqrt_s = 0;
    others.rate_random_walk_k_rad_per_s_sqrt_s = 0;
    EXPECT_LT(IeeeModelAvar(others, p.tau_s), kAbsentShare * p.avar) << "tau " << p.tau_s;
  }
}

TEST(IeeeFit, RandomWalkAloneRecoversK) {
  constexpr double kK = 1e-4, kTau0 = 0.01;
  constexpr double kRrwRelTol = 0.15;  // 1 M samples: points up to τ ~ 1000 s, ±~10 % each
  auto g = testing::WhiteNoise(1'000'000, kK * std::sqrt(kTau0), 29);
  double acc = 0;
  for (double& v : g) v = (acc += v);
  AllanOptions o;
  o.tau0_s = kTau0;
  o.grid = TauGrid::kLogSpaced;
  auto allan = ComputeAllan(g, o);
  ASSERT_TRUE(allan.ok());
  auto lines = FitIeeeSlopeLines(*allan, {});
  ASSERT_TRUE(lines.ok());
  ASSERT_TRUE(lines->k.present);
  EXPECT_NEAR(lines->k.value, kK, kRrwRelTol * kK);
  EXPECT_FALSE(lines->q.present);
}

TEST(IeeeFit, RefusesTooFewPoints) {
  AllanResult empty;
  EXPECT_FALSE(FitIeeeSlopeLines(empty, {}).ok());
  EXPECT_FALSE(FitIeeeNnls(empty, {}).ok());
}

}  // namespace
}  // namespace accelpos::noise

namespace accelpos::noise {
namespace {

// Brute force over all 2^n active sets: the feasible least-squares solution of least residual.
Eigen::VectorXd BruteForceNnls(const Eigen::MatrixXd& a, const Eigen::VectorXd& b) {
  const auto n = a.cols();
  Eigen::VectorXd best = Eigen::VectorXd::Zero(n);
  double best_r = b.norm();
  for (int mask = 1; mask < (1 << n); ++mask) {
    std::vector<Eigen::Index> idx;
    for (Eigen::Index j = 0; j < n; ++j) {
      if (mask & (1 << j)) idx.push_back(j);
    }
    Eigen::MatrixXd ap(a.rows(), static_cast<Eigen::Index>(idx.size()));
    for (size_t k = 0; k < idx.size(); ++k) ap.col(static_cast<Eigen::Index>(k)) = a.col(idx[k]);
    const Eigen::VectorXd z = ap.colPivHouseholderQr().solve(b);
    if ((z.array() < 0).any()) continue;
    Eigen::VectorXd x = Eigen::VectorXd::Zero(n);
    for (size_t k = 0; k < idx.size(); ++k) x(idx[k]) = z(static_cast<Eigen::Index>(k));
    const double r = (a * x - b).norm();
    if (r < best_r) {
      best_r = r;
      best = x;
    }
  }
  return best;
}

TEST(Nnls, AgreesWithBruteForceOnRandomProblems) {
  testing::GaussianSampler g(8);
  constexpr double kNnlsTol = 1e-9;  // both are exact LS solves on the same active set
  for (int trial = 0; trial < 50; ++trial) {
    Eigen::MatrixXd a(30, 5);
    Eigen::VectorXd b(30);
    for (Eigen::Index i = 0; i < 30; ++i) {
      for (Eigen::Index j = 0; j < 5; ++j) a(i, j) = g.Next();
      b(i) = g.Next();
    }
    auto r = SolveNnls(a, b);
    ASSERT_TRUE(r.ok());
    EXPECT_TRUE(r->summary.converged);
    EXPECT_LT((r->x - BruteForceNnls(a, b)).norm(), kNnlsTol) << "trial " << trial;
  }
}

}  // namespace
}  // namespace accelpos::noise
