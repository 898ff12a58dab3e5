#include "core/positioning/sequential_update.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cstdlib>
#include <random>

#include "core/positioning/engine_sample.h"
#include "core/positioning/measurement_noise.h"

namespace accelpos::positioning {
namespace {

// A random update problem: P = A Aᵀ + 0.1 I, R = r_scale (B Bᵀ + 0.05 I) (correlated, as the
// static covariance), H uniform in [−1, 1]; drawn in that order from std::rand
// (Eigen's Random()).
template <int N = 8>
struct RandomUpdate {
  Eigen::Matrix<double, N, N> p;
  Mat5 r;
  Eigen::Matrix<double, 5, N> h;
};
template <int N = 8>
RandomUpdate<N> DrawRandomUpdate(double r_scale) {
  RandomUpdate<N> u;
  const Eigen::Matrix<double, N, N> a = Eigen::Matrix<double, N, N>::Random();
  u.p = a * a.transpose() + 0.1 * Eigen::Matrix<double, N, N>::Identity();
  const Mat5 b = Mat5::Random();
  u.r = r_scale * (b * b.transpose() + 0.05 * Mat5::Identity());
  u.h = Eigen::Matrix<double, 5, N>::Random();
  return u;
}

// The one-scalar-at-a-time Joseph update against the joint textbook one, K = P Hᵀ S⁻¹,
// P⁺ = (I − K H) P (I − K H)ᵀ + K R Kᵀ: the same x, P and NIS in exact arithmetic, so equal to
// rounding (1e-10 relative: 8×8 products of O(1) entries, S conditioned to ≈ 1e3 here) on
// random draws with a correlated R, the filters' real case (the static covariance).
TEST(SequentialJosephUpdate, EqualsTheJointJosephUpdate) {
  std::srand(7);
  for (int trial = 0; trial < 20; ++trial) {
    const auto [p, r, h] = DrawRandomUpdate(0.01);
    const Vec5 nu = Vec5::Random();
    const Vec8 x0 = Vec8::Random();

    const Mat5 s = h * p * h.transpose() + r;
    const Eigen::Matrix<double, 8, 5> k = p * h.transpose() * s.inverse();
    const Vec8 x_joint = x0 + k * nu;
    const Mat8 ikh = Mat8::Identity() - k * h;
    const Mat8 p_joint = ikh * p * ikh.transpose() + k * r * k.transpose();
    const double nis_joint = nu.dot(s.inverse() * nu);

    Vec8 x = x0;
    Mat8 p_seq = p;
    EkfStepInfo info;
    SequentialJosephUpdate<8>(h, nu, r, WhiteningOf(r), &x, &p_seq, &info);
    EXPECT_LE((x - x_joint).norm(), 1e-10 * x_joint.norm()) << trial;
    EXPECT_LE((p_seq - p_joint).norm(), 1e-10 * p.norm()) << trial;
    EXPECT_NEAR(info.nis, nis_joint, 1e-10 * nis_joint) << trial;
    EXPECT_EQ(p_seq, p_seq.transpose()) << trial;  // symmetric by construction, exactly
    // score_l / information_l: the d rows' own block of S.
    const Mat2 s_dd_inv = s.block<2, 2>(0, 0).inverse();
    const Mat2 h_dl = h.block<2, 2>(0, 4);
    EXPECT_LE((info.information_l - h_dl.transpose() * s_dd_inv * h_dl).norm(),
              1e-10 * info.information_l.norm())
        << trial;
    EXPECT_LE((info.score_l - h_dl.transpose() * s_dd_inv * nu.head<2>()).norm(),
              1e-10 * info.score_l.norm())
        << trial;
    // The same score with the distances' gains held (then from S_dd directly, not from the
    // scalar updates, whose second P is no longer P − a₀a₀ᵀ/s₀).
    Vec8 x_held = x0;
    Mat8 p_held = p;
    EkfStepInfo held;
    SequentialJosephUpdate<8>(h, nu, r, WhiteningOf(r), &x_held, &p_held, &held,
                              /*hold_distances=*/true);
    EXPECT_LE((held.score_l - info.score_l).norm(), 1e-10 * info.score_l.norm()) << trial;
    EXPECT_LE((held.information_l - info.information_l).norm(), 1e-10 * info.information_l.norm())
        << trial;
  }
}

// jump_score off (the engine runner's choice without the jump test): the same update bit for
// bit (the score is an output only), and the score left at zero.
TEST(SequentialJosephUpdate, WithoutTheJumpScoreTheUpdateIsTheSame) {
  std::srand(13);
  const auto [p, r, h] = DrawRandomUpdate(0.01);
  const Vec5 nu = Vec5::Random();
  for (const bool hold : {false, true}) {
    Vec8 x_with = Vec8::Random(), x_without = x_with;
    Mat8 p_with = p, p_without = p;
    EkfStepInfo with, without;
    SequentialJosephUpdate<8>(h, nu, r, WhiteningOf(r), &x_with, &p_with, &with, hold, true);
    SequentialJosephUpdate<8>(h, nu, r, WhiteningOf(r), &x_without, &p_without, &without, hold,
                              false);
    EXPECT_EQ(x_with, x_without) << hold;
    EXPECT_EQ(p_with, p_without) << hold;
    EXPECT_EQ(with.nis, without.nis) << hold;
    EXPECT_GT(with.information_l.norm(), 0.0) << hold;
    EXPECT_EQ(without.score_l, Vec2::Zero()) << hold;
    EXPECT_EQ(without.information_l, Mat2::Zero()) << hold;
  }
}

// hold_distances (the static samples' update): the distance states are left exactly as they
// were, and P stays the covariance of the estimate's error — Joseph's form holds for any gain,
// so the masked gain must not be paired with the optimal-gain shortcut P − K S Kᵀ. Checked by
// Monte Carlo on the linear model y = H x + v: 40000 draws of x ~ N(x0, P) and v ~ N(0, R),
// each updated from x0 with its innovation; the error covariance after the update must match
// the P returned (entries O(1); 4 % of the largest prior variance is > 5 sd of the sampling
// error of a covariance estimate from 40000 draws, sqrt(2/40000) ≈ 0.7 %); the shortcut
// P − s k kᵀ with the masked gain misses by 24–52 % of it on such draws (numpy, 3 draws).
TEST(SequentialJosephUpdate, HoldDistancesKeepsThemAndTheCovarianceOfTheRest) {
  std::srand(11);
  const auto [p, r, h] = DrawRandomUpdate(0.3);
  const Vec8 x0 = Vec8::Random();
  const Mat5 w = WhiteningOf(r);

  Vec8 x = x0;
  Mat8 p_post = p;
  EkfStepInfo info;
  SequentialJosephUpdate<8>(h, Vec5::Zero(), r, w, &x, &p_post, &info, /*hold_distances=*/true);
  EXPECT_EQ(x, x0);
  EXPECT_EQ(Mat4(p_post.block<4, 4>(2, 2)), Mat4(p.block<4, 4>(2, 2)));
  EXPECT_EQ(p_post, p_post.transpose());
  EXPECT_LT(p_post(0, 0), p(0, 0));  // the other states did learn

  const Eigen::LLT<Mat8> lp(p);
  const Eigen::LLT<Mat5> lr(r);
  std::mt19937 rng(3);
  std::normal_distribution<double> n01;
  const int draws = 40000;
  Mat8 scatter = Mat8::Zero();
  for (int i = 0; i < draws; ++i) {
    Vec8 zx;
    Vec5 zv;
    for (int j = 0; j < 8; ++j) zx[j] = n01(rng);
    for (int j = 0; j < 5; ++j) zv[j] = n01(rng);
    const Vec8 x_true = x0 + lp.matrixL() * zx;
    const Vec5 y = h * x_true + lr.matrixL() * zv;
    Vec8 xi = x0;
    Mat8 pi = p;
    SequentialJosephUpdate<8>(h, y - h * x0, r, w, &xi, &pi, &info, true);
    EXPECT_EQ(Vec4(xi.segment<4>(2)), Vec4(x0.segment<4>(2)));
    const Vec8 e = xi - x_true;
    scatter.noalias() += e * e.transpose();
  }
  scatter /= draws;
  EXPECT_LE((scatter - p_post).cwiseAbs().maxCoeff(), 0.04 * p.diagonal().maxCoeff())
      << "scatter\n"
      << scatter << "\nP\n"
      << p_post;
}

// The AVX2 clone against the baseline one, bit for bit (operator== is exact), for every
// combination of the flags: what lets a checkpoint written on one CPU continue identically on
// another (sequential_update.h). A clone compiled with FMA contraction fails this at the first
// draw (checked by building UpdateAvx2 with target("avx2,fma")).
template <int N>
void ExpectBothClonesAgree() {
  if (!CpuSupports(SimdLevel::kAvx2)) GTEST_SKIP() << "this CPU has no AVX2";
  std::srand(17);
  for (int trial = 0; trial < 50; ++trial) {
    const RandomUpdate<N> u = DrawRandomUpdate<N>(0.01);
    const Eigen::Matrix<double, N, 1> x0 = Eigen::Matrix<double, N, 1>::Random();
    const Vec5 nu = Vec5::Random();
    const Mat5 w = WhiteningOf(u.r);
    for (const bool hold : {false, true}) {
      for (const bool jump : {false, true}) {
        auto run = [&](SimdLevel isa, Eigen::Matrix<double, N, 1>* x,
                       Eigen::Matrix<double, N, N>* p_out, EkfStepInfo* info) {
          *x = x0;
          *p_out = u.p;
          internal::SequentialJosephUpdateWith<N>(isa, u.h, nu, u.r, w, x, p_out, info, hold, jump);
        };
        Eigen::Matrix<double, N, 1> x_base, x_avx;
        Eigen::Matrix<double, N, N> p_base, p_avx;
        EkfStepInfo base, avx;
        run(SimdLevel::kBaseline, &x_base, &p_base, &base);
        run(SimdLevel::kAvx2, &x_avx, &p_avx, &avx);
        SCOPED_TRACE(::testing::Message()
                     << "N " << N << " trial " << trial << " hold " << hold << " jump " << jump);
        EXPECT_TRUE(x_base == x_avx);
        EXPECT_TRUE(p_base == p_avx);
        EXPECT_EQ(base.nis, avx.nis);
        EXPECT_TRUE(base.innovation == avx.innovation);
        EXPECT_TRUE(base.score_l == avx.score_l);
        EXPECT_TRUE(base.information_l == avx.information_l);
        // The draw moved the state: equal results are not two untouched copies.
        EXPECT_FALSE(x_base == x0);
      }
    }
  }
}

TEST(SequentialJosephUpdate, BothInstructionSetsGiveTheSameBitsForTheSeedEkf) {
  ExpectBothClonesAgree<6>();
}
TEST(SequentialJosephUpdate, BothInstructionSetsGiveTheSameBitsForTheAugmentedEkf) {
  ExpectBothClonesAgree<8>();
}

}  // namespace
}  // namespace accelpos::positioning
