#include "core/positioning/sequential_update.h"

#include <gtest/gtest.h>

#include <random>

#include "core/positioning/measurement_noise.h"

namespace accelpos::positioning {
namespace {

// A random update problem for N states: P = A Aᵀ + 0.1 I, R correlated (as the static
// covariance the filters use), H and ν uniform in [−1, 1].
template <int N>
struct Problem {
  Eigen::Matrix<double, N, N> p;
  Eigen::Matrix<double, N, 1> x;
  Mat5 r;
  Eigen::Matrix<double, 5, N> h;
  Vec5 nu;
};
template <int N>
Problem<N> Draw(std::mt19937* rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  auto fill = [&](auto* m) {
    for (int i = 0; i < m->size(); ++i) m->data()[i] = u(*rng);
  };
  Problem<N> d;
  Eigen::Matrix<double, N, N> a;
  fill(&a);
  d.p = a * a.transpose() + 0.1 * Eigen::Matrix<double, N, N>::Identity();
  Mat5 b;
  fill(&b);
  d.r = 0.01 * (b * b.transpose() + 0.05 * Mat5::Identity());
  fill(&d.h);
  fill(&d.x);
  fill(&d.nu);
  return d;
}

// The AVX2 clone against the baseline one, bit for bit (operator== is exact), for every
// combination of the flags: what lets a checkpoint written on one CPU continue identically on
// another (sequential_update.h). A clone compiled with FMA contraction fails this at the first
// draw (checked by building UpdateAvx2 with target("avx2,fma")).
template <int N>
void ExpectBothClonesAgree() {
  if (!CpuSupports(SimdLevel::kAvx2)) GTEST_SKIP() << "this CPU has no AVX2";
  std::mt19937 rng(11);
  for (int trial = 0; trial < 50; ++trial) {
    const Problem<N> d = Draw<N>(&rng);
    const Mat5 w = WhiteningOf(d.r);
    for (const bool hold : {false, true}) {
      for (const bool jump : {false, true}) {
        auto run = [&](SimdLevel isa, Eigen::Matrix<double, N, 1>* x,
                       Eigen::Matrix<double, N, N>* p, EkfStepInfo* info) {
          *x = d.x;
          *p = d.p;
          internal::SequentialJosephUpdateWith<N>(isa, d.h, d.nu, d.r, w, x, p, info, hold, jump);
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
        EXPECT_FALSE(x_base == d.x);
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
