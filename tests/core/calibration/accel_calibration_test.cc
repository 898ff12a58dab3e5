// Accelerometer procedures and frame alignment on the simulator's calibration scenarios.
#include <cmath>
#include <cstdint>
#include <numbers>
#include <string>

#include <gtest/gtest.h>

#include "core/calibration/alignment.h"
#include "core/calibration/compute.h"
#include "core/calibration/dual_position.h"
#include "core/calibration/holds.h"
#include "core/calibration/joint_multiposition.h"
#include "core/io/calibration_json.h"
#include "core/sim/simulator.h"

namespace accelpos::calibration {
namespace {

constexpr double kAdcStepV = 20.0 / 16384.0;

sim::SimulationOutput RunScenario(const std::string& name, std::uint64_t seed,
                                  bool mirror = false) {
  sim::ScenarioOptions o;
  o.name = name;
  o.seed = seed;
  o.mirror_a2 = mirror;
  auto out = sim::Simulate(o);
  EXPECT_TRUE(out.ok()) << out.status().message();
  return std::move(out).value();
}

// The target for the 8-orientation biases.
constexpr double kBiasTolV = 0.5e-3;

TEST(AccelBias, EightOrientationTwoFacesWithinHalfMillivoltFaceUpOnlyFails) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    auto sim = RunScenario("accel_8orient", seed);
    auto out = ComputeCalibrationComponent(CalibrationKind::kAccelBias, sim.recording,
                                           sim.perturbed_calibration, ComputeOptions{});
    ASSERT_TRUE(out.ok()) << out.status().message();
    double worst_up_only = 0.0, worst_start = 0.0;
    for (int k = 0; k < 2; ++k) {
      const Vec2 truth = sim.true_calibration.accelerometers[k]->bias;
      const Vec2 got = out->calibration.accelerometers[k]->bias;
      const auto& d = out->calibration.accelerometers[k]->bias_provenance->details;
      const Vec2 up(d["bias_face_up_only"][0].get<double>(),
                    d["bias_face_up_only"][1].get<double>());
      const Vec2 pv(d["bias_peak_valley"][0].get<double>(), d["bias_peak_valley"][1].get<double>());
      EXPECT_LT((got - truth).cwiseAbs().maxCoeff(), kBiasTolV) << "seed " << seed << " a" << k + 1;
      worst_up_only = std::max(worst_up_only, (up - truth).cwiseAbs().maxCoeff());
      worst_start = std::max(
          worst_start,
          (sim.perturbed_calibration.accelerometers[k]->bias - truth).cwiseAbs().maxCoeff());
      const double tilt_true = sim.truth["table"]["tilt_rad"].get<double>();
      std::printf(
          "accel-bias seed %llu a%d: fit err (%.3f, %.3f) mV, peak-valley err (%.3f, "
          "%.3f) mV, face-up-only err (%.3f, %.3f) mV, tilt %.3f° (true %.3f°)\n",
          static_cast<unsigned long long>(seed), k + 1, 1e3 * (got - truth).x(),
          1e3 * (got - truth).y(), 1e3 * (pv - truth).x(), 1e3 * (pv - truth).y(),
          1e3 * (up - truth).x(), 1e3 * (up - truth).y(),
          d["table_tilt_rad"].get<double>() * 180 / std::numbers::pi,
          tilt_true * 180 / std::numbers::pi);
      // The tilt the fit reveals: amplitudes of ~1-1.3 mV against a 1.22 mV ADC step, so only
      // a coarse check: within 0.15° (≈ 0.38 mV of amplitude at 145 mV/g).
      constexpr double kTiltTolRad = 0.15 * std::numbers::pi / 180.0;
      EXPECT_NEAR(d["table_tilt_rad"].get<double>(), tilt_true, kTiltTolRad);
    }
    // The out-of-plane term (≈ 1 % of S, ~1.4 mV) biases a face-up-only fit, and the
    // starting calibration is off by up to 3 mV: both must fail the 0.5 mV target.
    EXPECT_GT(worst_up_only, kBiasTolV) << "seed " << seed;
    EXPECT_GT(worst_start, kBiasTolV) << "seed " << seed;
  }
}

TEST(AccelBias, RefusesWhenTheSixteenHoldsAreNotFound) {
  auto sim = RunScenario("dual_position", 1);
  auto out = ComputeCalibrationComponent(CalibrationKind::kAccelBias, sim.recording,
                                         sim.perturbed_calibration, ComputeOptions{});
  ASSERT_FALSE(out.ok());
  EXPECT_NE(out.status().message().find("segments not found"), std::string::npos);
}

TEST(DualPosition, RefusesSensorsLyingFlat) {
  // accel_8orient: gravity is normal to the sensors' plane; no |a| = 1 g fit is possible.
  auto sim = RunScenario("accel_8orient", 1);
  auto out = ComputeCalibrationComponent(CalibrationKind::kDualPosition, sim.recording,
                                         sim.perturbed_calibration, ComputeOptions{});
  ASSERT_FALSE(out.ok());
  EXPECT_NE(out.status().message().find("not in the sensor's plane"), std::string::npos)
      << out.status().message();
}

TEST(DualPosition, PairFormulaRecoversExactSymmetricSensitivity) {
  Mat2 s;
  s << -0.1432, 0.0003, 0.0003, -0.1461;
  const Vec2 o(1.351, 1.362);
  DualPositionOptions opt;
  opt.bias = o;
  for (double theta : {0.3, 1.7, -2.5}) {
    for (double dth : {0.9, 2.0, -1.2}) {
      const Vec2 v1 = o + s * Vec2(std::cos(theta), std::sin(theta));
      const Vec2 v2 = o + s * Vec2(std::cos(theta + dth), std::sin(theta + dth));
      auto p = DualPositionFromPair(v1, v2, dth, opt);
      ASSERT_TRUE(p.ok());
      ASSERT_TRUE(p->usable);
      // Exact data: only rounding (1e-12 of 0.145 V/g) separates the result from the truth.
      constexpr double kExactTol = 1e-12;
      EXPECT_NEAR((p->sensitivity - s).cwiseAbs().maxCoeff(), 0.0, kExactTol);
      EXPECT_NEAR(p->asymmetry, 0.0, kExactTol);
      EXPECT_NEAR(std::remainder(p->theta_rad - theta, 2 * std::numbers::pi), 0.0, 1e-9);
    }
  }
  auto skip = DualPositionFromPair(o, o + s * Vec2(1, 0), std::numbers::pi, opt);
  ASSERT_TRUE(skip.ok());
  EXPECT_FALSE(skip->usable);
}

TEST(DualPosition, IncrementalEstimatorPairsEachNewHoldWithEveryPreviousOne) {
  Mat2 s;
  s << -0.1432, 0.0003, 0.0003, -0.1461;
  DualPositionOptions opt;
  opt.bias = Vec2(1.351, 1.362);
  auto est = DualPositionEstimator::Create(opt);
  ASSERT_TRUE(est.ok());
  EXPECT_FALSE(est->Estimate().ok());  // no hold yet: a reason, not a value
  const double psi_deg[] = {0, 180, 30, 210, 60};
  for (int j = 0; j < 5; ++j) {
    const double psi = psi_deg[j] * std::numbers::pi / 180.0;
    const double theta = std::numbers::pi / 2 - psi;  // §2: theta_1 = pi/2 − psi
    ASSERT_TRUE(est->AddHold(opt.bias + s * Vec2(std::cos(theta), std::sin(theta)), psi).ok());
    EXPECT_EQ(static_cast<int>(est->pairs().size()), (j + 1) * j / 2);
  }
  auto e = est->Estimate();
  ASSERT_TRUE(e.ok());
  // Pairs 180° apart (and 0°/210°-like pairs with |sin| < 0.5) are skipped, the rest exact.
  EXPECT_GT(e->pairs_skipped, 0);
  EXPECT_GT(e->pairs_accepted, 0);
  constexpr double kExactTol = 1e-12;  // exact synthetic data: rounding only
  EXPECT_NEAR((e->sensitivity - s).cwiseAbs().maxCoeff(), 0.0, kExactTol);
}

// The stated outlier rule (dual_position.h: 3.5 robust sd from the median): one hold knocked
// by 20 mV (≈ 14 % of S) spoils the pairs it is in; they are rejected, no other pair is, and
// the mean of the rest is back at the truth.
TEST(DualPosition, PairsOfAKnockedHoldAreRejectedAsOutliers) {
  Mat2 s;
  s << -0.1432, 0.0003, 0.0003, -0.1461;
  DualPositionOptions opt;
  opt.bias = Vec2(1.351, 1.362);
  auto est = DualPositionEstimator::Create(opt);
  ASSERT_TRUE(est.ok());
  constexpr int kKnocked = 3;
  for (int j = 0; j < 8; ++j) {
    const double psi = j * 45.0 * std::numbers::pi / 180.0;
    const double theta = std::numbers::pi / 2 - psi;  // §2: theta_1 = pi/2 − psi
    // A deterministic ±0.05 mV pattern stands in for the holds' noise (a MAD of exactly 0
    // would be floored and tell nothing).
    Vec2 v = opt.bias + s * Vec2(std::cos(theta), std::sin(theta)) +
             Vec2(0.05e-3 * ((j % 3) - 1), 0.05e-3 * ((j % 2) ? 1 : -1));
    if (j == kKnocked) v.x() += 20e-3;
    ASSERT_TRUE(est->AddHold(v, psi).ok());
  }
  auto e = est->Estimate();
  ASSERT_TRUE(e.ok()) << e.status().message();
  int outliers = 0;
  for (const auto& p : est->pairs()) {
    if (!p.outlier) continue;
    ++outliers;
    EXPECT_TRUE(p.first == kKnocked || p.second == kKnocked) << p.first << "-" << p.second;
  }
  EXPECT_GE(outliers, 3);
  EXPECT_EQ(outliers, e->pairs_outliers);
  // 0.05 mV of noise on 145 mV/g readings: the clean pairs agree to ~0.1 %.
  constexpr double kCleanPairsTolRelative = 2e-3;
  EXPECT_NEAR(e->sensitivity(0, 0) / s(0, 0), 1.0, kCleanPairsTolRelative);
  EXPECT_NEAR(e->sensitivity(1, 1) / s(1, 1), 1.0, kCleanPairsTolRelative);
}

// The dual-position targets from a perturbed start (bias ±3 mV, gyro ±1 %).
constexpr double kSdiagTolRelative = 3e-3;
constexpr double kSxyTolVPerG = 0.5e-3;
constexpr double kRefinedBiasTolV = 1e-3;

TEST(DualPosition, JointEstimateFromPerturbedStartMeetsTargets) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    auto sim = RunScenario("dual_position", seed);
    auto out = ComputeCalibrationComponent(CalibrationKind::kDualPosition, sim.recording,
                                           sim.perturbed_calibration, ComputeOptions{});
    ASSERT_TRUE(out.ok()) << out.status().message();
    for (int k = 0; k < 2; ++k) {
      const auto& t = *sim.true_calibration.accelerometers[k];
      const auto& a = *out->calibration.accelerometers[k];
      ASSERT_EQ(a.sensitivity_provenance->method, "dual-position/joint");
      const Mat2 e = a.sensitivity_per_g - t.sensitivity_per_g;
      const auto& d = a.sensitivity_provenance->details;
      std::printf(
          "dual-position seed %llu a%d: Sxx %.3f %%, Syy %.3f %%, Sxy %.3f mV/g, bias "
          "(%.3f, %.3f) mV, gyro scale %.4f; pairs(start bias) Sxx %.3f %% spread ±%.3f "
          "%%; cond %.3g -> %.3g (|a|=1 fit %.3g -> %.3g)\n",
          static_cast<unsigned long long>(seed), k + 1, 100 * e(0, 0) / t.sensitivity_per_g(0, 0),
          100 * e(1, 1) / t.sensitivity_per_g(1, 1), 1e3 * e(0, 1), 1e3 * (a.bias - t.bias).x(),
          1e3 * (a.bias - t.bias).y(), d["joint"]["gyro_scale"].get<double>(),
          100 * (d["pairs_starting_bias"]["sxx"].get<double>() / t.sensitivity_per_g(0, 0) - 1),
          d["pairs_starting_bias"]["spread_percent"][0].get<double>(),
          d["joint"]["condition_unscaled"].get<double>(),
          d["joint"]["condition_scaled"].get<double>(),
          d["joint"]["condition_norm_fit_unscaled"].get<double>(),
          d["joint"]["condition_norm_fit_scaled"].get<double>());
      EXPECT_LT(std::abs(e(0, 0) / t.sensitivity_per_g(0, 0)), kSdiagTolRelative);
      EXPECT_LT(std::abs(e(1, 1) / t.sensitivity_per_g(1, 1)), kSdiagTolRelative);
      EXPECT_LT(std::abs(e(0, 1)), kSxyTolVPerG);
      EXPECT_LT((a.bias - t.bias).cwiseAbs().maxCoeff(), kRefinedBiasTolV);
      // The seed rejected least squares as ill-conditioned (offset columns ~1000x the
      // sensitivity columns). Measured here: in volts and V/g both column groups of the
      // |a| = 1 g Jacobian are ~1/|S| ≈ 7 per unit, so it is well conditioned unscaled
      // already (cond ≈ 1.4) and scaling by the prior widths does not need to cure anything
      // (cond ≈ 6). The check: both stay far below the 1e3 that would lose digits.
      const double cu = d["joint"]["condition_norm_fit_unscaled"].get<double>();
      const double cs = d["joint"]["condition_norm_fit_scaled"].get<double>();
      constexpr double kWellConditioned = 1e3;
      EXPECT_LT(cu, kWellConditioned);
      EXPECT_LT(cs, kWellConditioned);
    }
  }
}

TEST(JointMultiposition, JacobianMatchesCentralDifferences) {
  std::vector<Vec2> v = {{1.2, 1.5}, {1.5, 1.3}, {1.36, 1.21}, {1.2, 1.3}};
  std::vector<Vec2> sig(4, Vec2(4e-4, 5e-4));
  std::vector<double> psi = {0.0, 1.0, 2.2, 3.1};
  Eigen::VectorXd x(10);
  x << 1.355, 1.352, -0.145, 0.0003, -0.146, 1.01, 0.3, -0.7, -1.9, 2.8;
  Eigen::VectorXd r;
  Eigen::MatrixXd j;
  JointResidualsAndJacobian(v, sig, psi, 2e-3, x, &r, &j);
  for (int c = 0; c < x.size(); ++c) {
    const double h = 1e-7;
    Eigen::VectorXd xp = x, xm = x, rp, rm;
    Eigen::MatrixXd jj;
    xp(c) += h;
    xm(c) -= h;
    JointResidualsAndJacobian(v, sig, psi, 2e-3, xp, &rp, &jj);
    JointResidualsAndJacobian(v, sig, psi, 2e-3, xm, &rm, &jj);
    const Eigen::VectorXd num = (rp - rm) / (2 * h);
    // Residuals are O(1e3) per unit parameter; central differences with h = 1e-7 are exact to
    // ~1e-6 relative (truncation h² and rounding 1e-16/h).
    constexpr double kJacobianRelTol = 1e-6;
    EXPECT_LT((num - j.col(c)).norm(), kJacobianRelTol * (1.0 + j.col(c).norm())) << "column " << c;
  }
}

// The target: delta within 0.1°.
constexpr double kDeltaTolRad = 0.1 * std::numbers::pi / 180.0;

TEST(Alignment, DeltaFromRefinedCalibrationAndMirroringDetected) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    for (bool mirror : {false, true}) {
      auto sim = RunScenario("dual_position", seed, mirror);
      // Step by step as a user would: dual-position from the perturbed start, then alignment.
      auto dp = ComputeCalibrationComponent(CalibrationKind::kDualPosition, sim.recording,
                                            sim.perturbed_calibration, ComputeOptions{});
      ASSERT_TRUE(dp.ok()) << dp.status().message();
      auto al = ComputeCalibrationComponent(CalibrationKind::kAlignment, sim.recording,
                                            dp->calibration, ComputeOptions{});
      ASSERT_TRUE(al.ok()) << al.status().message();
      const auto& a2 = *al->calibration.accelerometers[1];
      const auto& t2 = *sim.true_calibration.accelerometers[1];
      EXPECT_EQ(a2.mirrored, t2.mirrored) << "seed " << seed;
      const double err = std::remainder(a2.delta_rad - t2.delta_rad, 2 * std::numbers::pi);
      std::printf("alignment seed %llu mirror %d: delta error %.4f°, spread %.4f°\n",
                  static_cast<unsigned long long>(seed), mirror, err * 180 / std::numbers::pi,
                  *a2.alignment_provenance->spread * 180 / std::numbers::pi);
      EXPECT_LT(std::abs(err), kDeltaTolRad) << "seed " << seed;
      // The refined biases were kept (merge, not replace).
      EXPECT_EQ(al->calibration.accelerometers[0]->bias, dp->calibration.accelerometers[0]->bias);
      // psi0: the scenario starts at psi = 0.
      constexpr double kPsi0TolRad = 0.01;  // ~1.5 mV of bias error through 145 mV/g
      EXPECT_NEAR(al->report["initial_link_angle_rad"].get<double>(), 0.0, kPsi0TolRad);
    }
  }
}

TEST(Compute, OutputRoundTripsThroughCalibrationJson) {
  auto sim = RunScenario("dual_position", 4);
  auto dp = ComputeCalibrationComponent(CalibrationKind::kDualPosition, sim.recording,
                                        sim.perturbed_calibration, ComputeOptions{});
  ASSERT_TRUE(dp.ok());
  ASSERT_TRUE(ValidateCalibration(dp->calibration).ok());
  auto back = ParseCalibrationJson(CalibrationToJson(dp->calibration));
  ASSERT_TRUE(back.ok()) << back.status().message();
  EXPECT_EQ(back->accelerometers[0]->bias_provenance->by, "accelpos calib compute");
  EXPECT_EQ(back->gyro->offset, sim.perturbed_calibration.gyro->offset);  // untouched component
}

}  // namespace
}  // namespace accelpos::calibration
