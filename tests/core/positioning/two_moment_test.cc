#include "core/positioning/two_moment.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/common/sensor_model.h"
#include "core/sim/simulator.h"

namespace accelpos {
namespace {

constexpr double kG = kStandardGravityMps2;
// Noise-free data: the null-vector formulas lose a few digits to cancellation in u
// (products of m/s² and (rad/s)²); 1e-9 is style.md's oracle target.
constexpr double kExactTolerance = 1e-9;

// One moment from the physics of positioning-math.md §1/§3 (r = midpoint − joint).
TwoMomentSample MomentFromPhysics(const Vec2& l, const Vec2& r, double psi, double omega,
                                  double alpha) {
  const Mat2 k = alpha * J90() - omega * omega * Mat2::Identity();
  TwoMomentSample m;
  m.omega_rad_s = omega;
  m.psi_rad = psi;
  m.d_mps2 = k * l;
  m.s_mps2 = k * r + kG * Vec2(std::sin(psi), std::cos(psi));
  return m;
}

void ExpectRecovers(const Vec2& l, const Vec2& r, double a1, double a2, double w1, double w2) {
  const auto m1 = MomentFromPhysics(l, r, 0.3, w1, a1);
  const auto m2 = MomentFromPhysics(l, r, -0.7, w2, a2);
  auto res = SolveTwoMoment(m1, m2);
  ASSERT_TRUE(res.ok()) << res.status().ToString();
  EXPECT_LT((res->l_in_a1 - l).norm(), kExactTolerance) << res->l_in_a1.transpose();
  EXPECT_LT((res->r_in_a1 - r).norm(), kExactTolerance) << res->r_in_a1.transpose();
  EXPECT_LT((res->r_in_a1_moment2 - r).norm(), kExactTolerance);
  EXPECT_NEAR(res->alpha1_rad_s2, a1, kExactTolerance);
  EXPECT_NEAR(res->alpha2_rad_s2, a2, kExactTolerance);
}

TEST(TwoMoment, RecoversTheThesisGeometry) {
  // formats.md's example: l = (0.4360, −0.0591) (k = lx/ly ≈ −7.4), joint at (0, −0.652).
  const Vec2 l(0.4360, -0.0591), joint(0.0, -0.652);
  const Vec2 r = 0.5 * l - joint;
  ExpectRecovers(l, r, 1.3, -0.8, 0.9, 0.4);
}

TEST(TwoMoment, RecoversSensorsInLineAlongA1X) {
  // ly = 0: the seed's ratio form (Eq. 2-13) divides by ly; the null-vector form does not.
  ExpectRecovers(Vec2(0.3, 0.0), Vec2(0.15, 0.5), 0.7, 2.1, -1.1, 0.6);
  ExpectRecovers(Vec2(0.0, -0.25), Vec2(0.2, 0.3), -1.5, 0.4, 0.5, 1.2);
}

TEST(TwoMoment, EqualRatesWithDifferentAlphaAreStillExact) {
  // |w1| = |w2|: u = w² (alpha1 − alpha2) J l is still orthogonal to l and non-zero.
  ExpectRecovers(Vec2(0.4, -0.1), Vec2(0.3, 0.6), 1.0, -1.0, 0.8, -0.8);
  const auto m1 = MomentFromPhysics(Vec2(0.4, -0.1), Vec2(0.3, 0.6), 0.0, 0.8, 1.0);
  const auto m2 = MomentFromPhysics(Vec2(0.4, -0.1), Vec2(0.3, 0.6), 0.0, -0.8, -1.0);
  EXPECT_TRUE(SolveTwoMoment(m1, m2)->summary.ill_conditioned) << "flagged nonetheless";
}

TEST(TwoMoment, RefusesCoincidentMomentsAndFlagsSmallU) {
  const Vec2 l(0.4, -0.1), r(0.3, 0.6);
  const auto m = MomentFromPhysics(l, r, 0.2, 0.9, 0.5);
  EXPECT_EQ(SolveTwoMoment(m, m).status().code(), StatusCode::kFailedPrecondition);
  const auto still = MomentFromPhysics(l, r, 0.2, 0.0, 0.0);
  EXPECT_EQ(SolveTwoMoment(still, still).status().code(), StatusCode::kFailedPrecondition);
  const auto near = MomentFromPhysics(l, r, 0.2, 0.9 + 1e-9, 0.5 + 1e-9);
  auto res = SolveTwoMoment(m, near);
  ASSERT_TRUE(res.ok());
  EXPECT_TRUE(res->summary.ill_conditioned);
  TwoMomentSample bad = m;
  bad.d_mps2.x() = std::nan("");
  EXPECT_EQ(SolveTwoMoment(bad, m).status().code(), StatusCode::kInvalidArgument);
}

TEST(TwoMoment, RecoversTheSimulatorsGeometryFromIdealData) {
  // The oracle end to end: ideal thesis data converted with the true calibration.
  for (const char* name : {"thesis", "tilted", "random"}) {
    SCOPED_TRACE(name);
    sim::ScenarioOptions o;
    o.name = name;
    o.seed = 13;
    o.ideal = true;
    o.mirror_a2 = std::string(name) == "random";
    auto simulator = sim::Simulator::Create(o).value();
    auto conv = SensorConverter::Create(simulator.true_calibration(), simulator.header().units,
                                        simulator.header().channels)
                    .value();
    std::vector<Sample> samples;
    Sample s;
    while (simulator.Next(&s)) samples.push_back(s);
    const auto& t = simulator.truth();
    const Vec2 l(t["l"][0], t["l"][1]), r(t["r"][0], t["r"][1]);
    auto moment = [&](const Sample& x) {
      const Vec2 f1 = conv.SpecificForceInA1(0, x.accel[0]);
      const Vec2 f2 = conv.SpecificForceInA1(1, x.accel[1]);
      TwoMomentSample m;
      m.omega_rad_s = conv.OmegaRadPerS(x.gyro, x.t_s);
      m.d_mps2 = f2 - f1;
      m.s_mps2 = 0.5 * (f1 + f2);
      m.psi_rad = x.encoder_rad;  // exact in ideal mode
      return m;
    };
    int solved = 0;
    for (std::size_t i = 0; i + 1500 < samples.size() && solved < 20; i += 997) {
      const auto m1 = moment(samples[i]), m2 = moment(samples[i + 1500]);
      if (std::abs(m1.omega_rad_s) < 0.2 || std::abs(m2.omega_rad_s) < 0.2) continue;
      auto res = SolveTwoMoment(m1, m2);
      ASSERT_TRUE(res.ok()) << res.status().ToString();
      if (res->summary.ill_conditioned) continue;
      EXPECT_LT((res->l_in_a1 - l).norm(), kExactTolerance);
      EXPECT_LT((res->r_in_a1 - r).norm(), kExactTolerance);
      EXPECT_NEAR(res->alpha1_rad_s2, simulator.TrueMotion(samples[i].t_s).alpha_rad_s2,
                  kExactTolerance);
      ++solved;
    }
    EXPECT_GE(solved, 5);
  }
}

// A constant offset in d and in v (a bias residue left by a hold's correction, a gravity-angle
// offset: positioning-math.md §10) biases a pair of plain moments, and cancels in the pair of
// differences of three moments (two_moment.h), which recovers the geometry exactly; the
// difference's w² is negative here (moment 1 is the slower), which the solver must accept.
TEST(TwoMoment, DifferencesOfThreeMomentsCancelAConstantOffset) {
  const Vec2 l(0.4360, -0.0591), r(0.218, 0.622);
  const Vec2 offset_d(0.01, -0.008), offset_v(-0.02, 0.015);  // ≈ 1–2 mg
  LinearMoment m[3];
  const double omega[3] = {0.35, -0.9, 0.6}, alpha[3] = {1.1, -0.3, -0.9};
  for (int i = 0; i < 3; ++i) {
    const Mat2 k = alpha[i] * J90() - omega[i] * omega[i] * Mat2::Identity();
    m[i] = {omega[i] * omega[i], k * l + offset_d, k * r + offset_v};
  }
  auto plain = SolveLinearMoments(m[0], m[1]);
  ASSERT_TRUE(plain.ok()) << plain.status().ToString();
  EXPECT_GT((plain->l_in_a1 - l).norm() / l.norm(), 1e-2) << "the offset must matter here";
  auto differenced = SolveLinearMoments(m[0] - m[2], m[1] - m[2]);
  ASSERT_TRUE(differenced.ok()) << differenced.status().ToString();
  EXPECT_LT((m[0] - m[2]).omega2_rad2_s2, 0.0);
  EXPECT_LT((differenced->l_in_a1 - l).norm(), kExactTolerance);
  EXPECT_LT((differenced->r_in_a1 - r).norm(), kExactTolerance);
  EXPECT_LT((differenced->r_in_a1_moment2 - r).norm(), kExactTolerance);
  EXPECT_NEAR(differenced->alpha1_rad_s2, alpha[0] - alpha[2], kExactTolerance);
  // The plain moments' solver is this one on LinearMoment::Of: bit for bit.
  const TwoMomentSample p1 = MomentFromPhysics(l, r, 0.3, 0.9, 1.3);
  const TwoMomentSample p2 = MomentFromPhysics(l, r, -0.7, 0.4, -0.8);
  auto a = SolveTwoMoment(p1, p2);
  auto b = SolveLinearMoments(LinearMoment::Of(p1, kG), LinearMoment::Of(p2, kG));
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->l_in_a1, b->l_in_a1);
  EXPECT_EQ(a->r_in_a1, b->r_in_a1);
}

}  // namespace
}  // namespace accelpos
