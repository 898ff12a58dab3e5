#include "core/positioning/joint_refinement.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "core/positioning/refined_solve.h"
#include "core/sim/simulator.h"
#include "tests/core/positioning/engines_testing.h"

namespace accelpos::positioning {
namespace {

struct Errors {
  double worst = 0.0;
  std::array<double, 3> relative{}, sigma_ratio{};  // (estimate − truth) / truth, / sigma
};

Errors DistanceErrors(const PositioningResult& r, const nlohmann::json& truth) {
  Errors e;
  const std::array<std::pair<const char*, double>, 3> est{
      std::pair{"distance_a1_a2_m", r.distance_a1_a2_m},
      std::pair{"distance_joint_a1_m", r.distance_joint_a1_m},
      std::pair{"distance_joint_a2_m", r.distance_joint_a2_m}};
  const std::array<std::optional<double>, 3> sig{
      r.sigma.distance_a1_a2_m, r.sigma.distance_joint_a1_m, r.sigma.distance_joint_a2_m};
  for (std::size_t i = 0; i < 3; ++i) {
    const double t = truth[est[i].first].get<double>();
    e.relative[i] = (est[i].second - t) / t;
    e.sigma_ratio[i] = sig[i] && *sig[i] > 0.0 ? (est[i].second - t) / *sig[i] : 1e9;
    e.worst = std::max(e.worst, std::abs(e.relative[i]));
  }
  return e;
}

double GyroScaleRelativeError(const Calibration& c, const Calibration& truth) {
  return c.gyro->sensitivity_per_rad_s / truth.gyro->sensitivity_per_rad_s - 1.0;
}

// Ideal data (no noise, filters, ADC or drift), perturbed calibration. What remains is the
// discretisation of the smoother's edges and the central difference (≈ 1e-5 of the geometry,
// 1e-6 of the gyro scale measured here; batch_ls_test allows 1e-4 for its own): bounds 5e-5
// and 1e-5 keep a margin of ~6x while a wrong Jacobian term or a missed gyro-scale coupling
// (the holds alone leave the scale at ≈ 1e-5) would exceed them.
constexpr double kIdealGeometryTolerance = 5e-5;
constexpr double kIdealGyroScaleTolerance = 1e-5;

TEST(JointRefinement, IdealDataWithPerturbedCalibrationRecoversTheGeometry) {
  const auto sim = testing::SimulateScenario("thesis", 1, /*ideal=*/true);
  RefinedSolveOptions options;
  options.refinement.adc_lsb = 1e-6;  // ideal: no ADC; see session_refinement_test
  options.refinement.holds.detector.accel_noise_variance = 1e-12;
  options.refinement.holds.detector.gyro_noise_variance = 1e-12;
  options.refinement.refinement.step_sigma_floor_rad = 1e-7;
  auto solved = SolveBatchLsRefined(sim.recording, sim.perturbed_calibration, options);
  ASSERT_TRUE(solved.ok()) << solved.status().ToString();
  ASSERT_TRUE(solved->joint.has_value()) << solved->joint_status.ToString();
  const Errors e = DistanceErrors(solved->solve.result, sim.truth);
  EXPECT_LT(e.worst, kIdealGeometryTolerance);
  EXPECT_LT(std::abs(GyroScaleRelativeError(solved->calibration_used, sim.true_calibration)),
            kIdealGyroScaleTolerance);
}

// Datasheet noise, perturbed calibration, thesis seed 4 (fixed). The target for the
// seed's geometry is 0.5 %; the joint solve measured 0.04 % here and ≤ 0.21 % over seeds 1–5
// (docs/accuracy.md), so 0.5 % is the stated bound with room for the noise of one seed.
constexpr double kNoisyThesisTolerance = 5e-3;
// Posterior sigma honesty: each distance error within 3 posterior sigmas (the joint posterior
// includes the calibration's uncertainty, which the two-step sigma leaves out).
constexpr double kSigmaBound = 3.0;

TEST(JointRefinement, NoisyThesisMeetsTheTargetAndItsSigmasCoverTheError) {
  const auto sim = testing::SimulateScenario("thesis", 4, /*ideal=*/false);
  RefinedSolveOptions two_step;
  two_step.joint = false;
  auto plain = SolveBatchLsRefined(sim.recording, sim.perturbed_calibration, two_step);
  auto joint = SolveBatchLsRefined(sim.recording, sim.perturbed_calibration);
  ASSERT_TRUE(plain.ok() && joint.ok());
  ASSERT_TRUE(joint->joint.has_value()) << joint->joint_status.ToString();
  ASSERT_TRUE(joint->refined());
  const Errors e = DistanceErrors(joint->solve.result, sim.truth);
  EXPECT_LT(e.worst, kNoisyThesisTolerance);
  for (double z : e.sigma_ratio) EXPECT_LT(std::abs(z), kSigmaBound);
  // The dynamic phase determines the gyro scale that the holds' angle steps leave loose: its
  // posterior sigma shrinks (identifiability, §11 residual 3).
  auto sigma_of = [](const calibration::SessionRefinementResult& r, const std::string& name) {
    for (const auto& p : r.parameters) {
      if (p.name == name) return p.posterior_sigma;
    }
    return -1.0;
  };
  const double s_holds = sigma_of(plain->refinement->refinement, "gyro.sensitivity_per_rad_s");
  const double s_joint = sigma_of(joint->refinement->refinement, "gyro.sensitivity_per_rad_s");
  ASSERT_GT(s_holds, 0.0);
  ASSERT_GT(s_joint, 0.0);
  EXPECT_LT(s_joint, s_holds);
  EXPECT_EQ(*joint->solve.result.delta_rad, joint->calibration_used.accelerometers[1]->delta_rad);
}

// The Gauss–Newton gradient against central differences of the cost, every parameter, at the
// solver's starting point on noisy data (where the gradient is large and every term of the
// model is active: gyro offset, drift and scale through omega², alpha and psi; the holds'
// angles; S, O, delta; p_1, p_2). Compared in scaled units (d cost / d(x_j / scale_j), scale a
// prior sigma or 1 mm), where every parameter counts alike. Step 1e-5 of the scale: at 1e-3
// the truncation error (h² f''' / 6) of the stiff gyro-scale direction alone was 1e-3 of the
// gradient's norm. Measured agreement: ≤ 2.1e-6 of the norm per parameter (rounding in the
// smoother's sums); bound 2e-5. The derivative of the raw gravity direction at the row's own
// sample, which the solver used before its derivative through the smoother, missed by 1.6e-3
// overall and by up to a quarter on the psi columns.
constexpr double kGradientTolerance = 2e-5;

TEST(JointRefinementCost, GradientMatchesCentralDifferences) {
  const auto sim = testing::SimulateScenario("thesis", 2, /*ideal=*/false);
  RefinedSolveOptions two_step;
  two_step.joint = false;
  auto plain = SolveBatchLsRefined(sim.recording, sim.perturbed_calibration, two_step);
  ASSERT_TRUE(plain.ok() && plain->refinement) << plain.status().ToString();
  auto cost = JointRefinementCost::Create(sim.recording, sim.perturbed_calibration,
                                          *plain->refinement, plain->solve.result);
  ASSERT_TRUE(cost.ok()) << cost.status().ToString();
  const Eigen::VectorXd x = cost->start();
  Eigen::VectorXd g;
  ASSERT_TRUE(cost->Evaluate(x, &g).ok());
  const Eigen::VectorXd& scale = cost->scale();
  const Eigen::VectorXd analytic = 2.0 * g.cwiseProduct(scale);
  Eigen::VectorXd numeric(x.size());
  for (Eigen::Index j = 0; j < x.size(); ++j) {
    const double h = 1e-5 * scale[j];
    Eigen::VectorXd xp = x, xm = x;
    xp[j] += h;
    xm[j] -= h;
    auto cp = cost->Evaluate(xp), cm = cost->Evaluate(xm);
    ASSERT_TRUE(cp.ok() && cm.ok());
    numeric[j] = (*cp - *cm) / (2.0 * h) * scale[j];
  }
  const double norm = numeric.norm();
  ASSERT_GT(norm, 0.0);
  for (Eigen::Index j = 0; j < x.size(); ++j) {
    EXPECT_NEAR(analytic[j], numeric[j], kGradientTolerance * norm) << "parameter " << j;
  }
  EXPECT_FALSE(cost->Evaluate(Eigen::VectorXd::Zero(3)).ok());  // wrong size: refused
}

// Knocks in the motion (a bump on the link, a cable tug): 25 bursts of 30 ms, +0.5 g on both
// axes of a2, spread over the moving stretches (|omega| > 0.5 rad/s by the true calibration).
// The smoothed channels carry each burst over a window, so a few per cent of the rows sit
// far outside the noise.
Recording WithKnocks(const sim::SimulationOutput& sim) {
  Recording r = sim.recording;
  const GyroCalibration& gc = *sim.true_calibration.gyro;
  const Vec2 knock_raw = sim.true_calibration.accelerometers[1]->sensitivity_per_g * Vec2(0.5, 0.5);
  const std::size_t n = r.samples.size(), burst = 30;
  int placed = 0;
  for (std::size_t i = n / 100; i + burst < n && placed < 25; i += n / 100) {
    const double omega = (r.samples[i].gyro - gc.offset) / gc.sensitivity_per_rad_s;
    if (std::abs(omega) < 0.5) continue;
    for (std::size_t k = i; k < i + burst; ++k) r.samples[k].accel[1] += knock_raw;
    ++placed;
  }
  EXPECT_EQ(placed, 25);
  return r;
}

// Without the Huber weights the knocks take the joint solve past the 0.5 % target on the
// thesis (the test's premise, checked); with them it stays within it. Measured, seed 3: 1.01 %
// without, 0.10 % with (huber_k 3; 0.19 % with 1.345).
TEST(JointRefinement, HuberWeightsKeepKnocksFromBendingTheFit) {
  const auto sim = testing::SimulateScenario("thesis", 3, /*ideal=*/false);
  const Recording knocked = WithKnocks(sim);
  RefinedSolveOptions robust, plain;
  plain.joint_options.huber_k = std::numeric_limits<double>::infinity();
  auto with = SolveBatchLsRefined(knocked, sim.perturbed_calibration, robust);
  auto without = SolveBatchLsRefined(knocked, sim.perturbed_calibration, plain);
  ASSERT_TRUE(with.ok() && without.ok());
  ASSERT_TRUE(with->joint.has_value()) << with->joint_status.ToString();
  ASSERT_TRUE(without->joint.has_value()) << without->joint_status.ToString();
  EXPECT_GT(with->joint->downweighted_rows, 0);
  EXPECT_EQ(without->joint->downweighted_rows, 0);
  EXPECT_GT(DistanceErrors(without->solve.result, sim.truth).worst, kNoisyThesisTolerance);
  EXPECT_LT(DistanceErrors(with->solve.result, sim.truth).worst, kNoisyThesisTolerance);
}

TEST(JointRefinement, OptionsAreValidated) {
  JointRefinementOptions o;
  EXPECT_TRUE(o.Validate().ok());
  o.stride = 0;
  EXPECT_FALSE(o.Validate().ok());
  o = {};
  o.huber_k = 0.0;
  EXPECT_FALSE(o.Validate().ok());
}

}  // namespace
}  // namespace accelpos::positioning
