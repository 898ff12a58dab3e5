#include "core/positioning/norm_constraint.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>

#include "core/common/sensor_model.h"
#include "core/io/calibration_json.h"
#include "core/io/file_util.h"
#include "core/io/recording_csv.h"
#include "core/sim/simulator.h"
#include "tests/core/positioning/numerical_jacobian_testing.h"

namespace accelpos::positioning {
namespace {

// Central differences with h = 1e-6 m on a residual of size ~10 m/s² whose second derivative
// is ~q²/g ~ 10 m⁻¹·m/s²: truncation ~h²·|e'''| ~ 1e-11, rounding ~eps·10/h ~ 2e-9.
constexpr double kJacobianTolerance = 1e-7;
// Ideal data with a 21-sample smoother: the SG droop at 1-2 Hz is < 2e-10 and the 5-point
// derivative's error 5e-11; what remains is |SG(g)| ≠ g at the same level and the solver's
// tolerance, so 1e-6 relative is a test of the equations, not of the smoother.
constexpr double kIdealRelativeTolerance = 1e-6;
constexpr double kIdealShortWindowS = 0.021;
// Ideal data with the DEFAULT 301-tap smoother: |SG(g_k)| ≠ g by the smoother's droop on the
// gravity vector's harmonics (gain error 1.2e-3 at 2 Hz times their ~1e-2 amplitude): about
// 1e-5 relative in the geometry; 1e-4 leaves margin.
constexpr double kIdealDefaultRelativeTolerance = 1e-4;
// Datasheet noise with the TRUE calibration, 60 s of thesis motion: the reported sigma of each
// distance is ≈ 1–2 mm (0.2–0.3 %); 0.5 % is about 2.5 sigma on the worst distance (the same
// bound batch_ls meets on the same data).
constexpr double kNoisyRelativeTolerance = 5e-3;

sim::SimulationOutput SimulateWith(const sim::ScenarioOptions& options) {
  auto out = sim::Simulate(options);
  EXPECT_TRUE(out.ok()) << out.status().ToString();
  return std::move(out).value();
}

sim::SimulationOutput Simulate(const std::string& scenario, std::uint64_t seed, bool ideal,
                               double duration_s, int accel_count = 2, bool mirror_a2 = false) {
  sim::ScenarioOptions o;
  o.name = scenario;
  o.seed = seed;
  o.ideal = ideal;
  o.duration_s = duration_s;
  o.accel_count = accel_count;
  o.mirror_a2 = mirror_a2;
  return SimulateWith(o);
}

Vec2 JsonVec2(const nlohmann::json& j) { return Vec2(j[0].get<double>(), j[1].get<double>()); }

void ExpectDistancesNear(const PositioningResult& r, const nlohmann::json& truth, double tol) {
  EXPECT_NEAR(r.distance_joint_a1_m, truth["distance_joint_a1_m"].get<double>(),
              tol * truth["distance_joint_a1_m"].get<double>());
  if (!r.has_a2) return;
  for (const auto& [key, estimate] : {std::pair{"distance_a1_a2_m", r.distance_a1_a2_m},
                                      std::pair{"distance_joint_a2_m", r.distance_joint_a2_m}}) {
    const double t = truth[key].get<double>();
    EXPECT_NEAR(estimate, t, tol * t) << key;
  }
}

TEST(NormConstraintResidual, JacobianMatchesCentralDifferences) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 50; ++trial) {
    const Vec2 f(12.0 * u(rng), 12.0 * u(rng));
    const double w2 = 4.0 * std::abs(u(rng));
    const double alpha = 10.0 * u(rng);
    const Vec2 r(u(rng), u(rng));
    Eigen::RowVector2d analytic;
    NormConstraintResidual(f, w2, alpha, r, kStandardGravityMps2, &analytic);
    const auto numeric = testing::NumericalJacobian<1, 2>(
        [&](const Vec2& x) {
          return Eigen::Matrix<double, 1, 1>(
              NormConstraintResidual(f, w2, alpha, x, kStandardGravityMps2, nullptr));
        },
        r);
    EXPECT_LT((analytic - numeric).cwiseAbs().maxCoeff(), kJacobianTolerance) << trial;
    // With the bias as well: x = (rx, ry, bx, by).
    const Vec2 b(0.3 * u(rng), 0.3 * u(rng));
    Eigen::Matrix<double, 1, 4> analytic4;
    NormConstraintResidual(f, w2, alpha, r, b, kStandardGravityMps2, &analytic4);
    Vec4 x;
    x << r, b;
    const auto numeric4 = testing::NumericalJacobian<1, 4>(
        [&](const Vec4& y) {
          return Eigen::Matrix<double, 1, 1>(NormConstraintResidual(
              f, w2, alpha, y.head<2>(), y.tail<2>(), kStandardGravityMps2, nullptr));
        },
        x);
    EXPECT_LT((analytic4 - numeric4).cwiseAbs().maxCoeff(), kJacobianTolerance) << trial;
  }
}

TEST(NormConstraintResidual, IsZeroAtTheTrueGeometry) {
  // f = K r + g_k with |g_k| = g (§1): the residual vanishes at r.
  const double w2 = 1.3, alpha = -4.0;
  const Vec2 r(0.1, 0.65);
  Mat2 k;
  k << -w2, -alpha, alpha, -w2;
  const Vec2 f = k * r + kStandardGravityMps2 * Vec2(std::sin(0.4), std::cos(0.4));
  EXPECT_NEAR(NormConstraintResidual(f, w2, alpha, r, kStandardGravityMps2, nullptr), 0.0, 1e-12);
}

NormConstraintOptions IdealOptions() {
  NormConstraintOptions o;
  o.sg_window_s = kIdealShortWindowS;
  return o;
}

TEST(NormConstraint, RecoversTheGeometryOnIdealData) {
  for (const char* scenario : {"thesis", "tilted"}) {
    SCOPED_TRACE(scenario);
    const auto sim = Simulate(scenario, 11, /*ideal=*/true, 40.0);
    auto solved = SolveNormConstraint(sim.recording, sim.true_calibration, IdealOptions());
    ASSERT_TRUE(solved.ok()) << solved.status().ToString();
    const PositioningResult& r = solved->result;
    EXPECT_EQ(r.method, "norm");
    ExpectDistancesNear(r, sim.truth, kIdealRelativeTolerance);
    // The vectors, not only the distances: §1's sign conventions.
    const Vec2 l_true = JsonVec2(sim.truth["l"]), r_true = JsonVec2(sim.truth["r"]);
    EXPECT_LT((r.l_in_a1 - l_true).norm(), kIdealRelativeTolerance * l_true.norm());
    EXPECT_LT((r.r_in_a1 - r_true).norm(), kIdealRelativeTolerance * r_true.norm());
    EXPECT_TRUE(solved->summary.converged) << solved->summary.message;
    // a2's delta from the data equals the true one.
    ASSERT_TRUE(solved->summary.delta_from_data_rad.has_value());
    EXPECT_NEAR(*solved->summary.delta_from_data_rad, sim.truth["delta_rad"].get<double>(), 1e-6);
  }
}

TEST(NormConstraint, RecoversASingleAccelerometersLeverArm) {
  const auto sim = Simulate("thesis", 3, /*ideal=*/true, 40.0, /*accel_count=*/1);
  ASSERT_FALSE(sim.recording.header.channels.accel[1]);
  auto solved = SolveNormConstraint(sim.recording, sim.true_calibration, IdealOptions());
  ASSERT_TRUE(solved.ok()) << solved.status().ToString();
  const PositioningResult& r = solved->result;
  EXPECT_FALSE(r.has_a2);  // formats.md: joint_in_a1 and distance_joint_a1_m alone
  ExpectDistancesNear(r, sim.truth, kIdealRelativeTolerance);
  const Vec2 joint_true = JsonVec2(sim.truth["joint_in_a1"]);
  EXPECT_LT((r.joint_in_a1 - joint_true).norm(), kIdealRelativeTolerance * joint_true.norm());
  ASSERT_TRUE(r.sigma.distance_joint_a1_m.has_value());
  EXPECT_FALSE(r.sigma.distance_a1_a2_m.has_value());
  ASSERT_EQ(solved->summary.sensors.size(), 1u);
}

TEST(NormConstraint, HandlesAMirroredSecondAccelerometer) {
  // Face down, a2 sees the rotation the other way (alpha's sign flips in its axes).
  const auto sim = Simulate("thesis", 4, /*ideal=*/true, 40.0, 2, /*mirror_a2=*/true);
  ASSERT_TRUE(sim.true_calibration.accelerometers[1]->mirrored);
  auto solved = SolveNormConstraint(sim.recording, sim.true_calibration, IdealOptions());
  ASSERT_TRUE(solved.ok()) << solved.status().ToString();
  ExpectDistancesNear(solved->result, sim.truth, kIdealRelativeTolerance);
}

TEST(NormConstraint, ListsEveryAccelerometerBesidesA1WithThreeOrMore) {
  const auto sim = Simulate("thesis", 5, /*ideal=*/true, 40.0, /*accel_count=*/3);
  auto solved = SolveNormConstraint(sim.recording, sim.true_calibration, IdealOptions());
  ASSERT_TRUE(solved.ok()) << solved.status().ToString();
  const PositioningResult& r = solved->result;
  ExpectDistancesNear(r, sim.truth, kIdealRelativeTolerance);
  ASSERT_EQ(r.accelerometers.size(), 2u);
  for (int k = 1; k < 3; ++k) {
    const auto& truth = sim.truth["accelerometers"][k];
    EXPECT_EQ(r.accelerometers[k - 1].name, truth["name"].get<std::string>());
    const Vec2 p_true = JsonVec2(truth["p_in_a1"]);
    EXPECT_LT((r.accelerometers[k - 1].p_in_a1 - p_true).norm(),
              kIdealRelativeTolerance * p_true.norm());
  }
}

TEST(NormConstraint, FitsOnlyTheRequestedWindow) {
  const auto sim = Simulate("thesis", 11, /*ideal=*/true, 40.0);
  auto full = SolveNormConstraint(sim.recording, sim.true_calibration, IdealOptions());
  NormConstraintOptions windowed = IdealOptions();
  windowed.window_begin_s = 10.0;
  windowed.window_end_s = 30.0;
  auto part = SolveNormConstraint(sim.recording, sim.true_calibration, windowed);
  ASSERT_TRUE(full.ok() && part.ok());
  EXPECT_LT(part->summary.samples_used, full->summary.samples_used);
  EXPECT_LE(part->summary.samples_used, 20000);  // 20 s at 1 kHz at most
  ExpectDistancesNear(part->result, sim.truth, kIdealRelativeTolerance);
}

TEST(NormConstraint, DefaultSmootherOnIdealDataIsWithinItsDroop) {
  const auto sim = Simulate("thesis", 11, /*ideal=*/true, 40.0);
  auto solved = SolveNormConstraint(sim.recording, sim.true_calibration);
  ASSERT_TRUE(solved.ok()) << solved.status().ToString();
  ExpectDistancesNear(solved->result, sim.truth, kIdealDefaultRelativeTolerance);
}

TEST(NormConstraint, NoisyThesisWithTrueCalibrationIsWithinHalfAPercent) {
  const auto sim = Simulate("thesis", 5, /*ideal=*/false, 60.0);
  auto solved = SolveNormConstraint(sim.recording, sim.true_calibration);
  ASSERT_TRUE(solved.ok()) << solved.status().ToString();
  ExpectDistancesNear(solved->result, sim.truth, kNoisyRelativeTolerance);
  const PositioningResult& r = solved->result;
  ASSERT_TRUE(r.sigma.distance_a1_a2_m.has_value());
  EXPECT_GT(*r.sigma.distance_a1_a2_m, 0.0);
  EXPECT_LT(*r.sigma.distance_a1_a2_m, 0.01 * r.distance_a1_a2_m);
  EXPECT_GT(solved->summary.excitation, 0.0);
  EXPECT_GT(solved->summary.alpha_noise_variance, 0.0);
  for (const NormSensorFit& f : solved->summary.sensors) {
    EXPECT_TRUE(f.converged) << f.name << " " << solved->summary.message
                             << " v=" << solved->summary.alpha_noise_variance
                             << " w=" << solved->summary.omega_noise_variance;
    EXPECT_FALSE(f.ambiguous) << f.name;
    EXPECT_GE(f.autocorrelation_time, 1.0);
  }
}

TEST(NormConstraint, EstimatesAnInjectedAccelerometerBias) {
  // Ideal data, but the calibration's a1 and a2 biases are off by 3 mV per axis (the
  // perturbation range of scenarios.md): the converted force is off by −g S⁻¹ Δ, which the
  // fit must find as its bias while the geometry stays exact.
  const auto sim = Simulate("thesis", 6, /*ideal=*/true, 40.0);
  Calibration cal = sim.true_calibration;
  const Vec2 shift_v(0.003, -0.003);
  std::array<Vec2, 2> expected_bias;
  for (int k = 0; k < 2; ++k) {
    AccelCalibration& a = *cal.accelerometers[k];
    a.bias += shift_v;
    expected_bias[k] = -cal.gravity_mps2 * a.sensitivity_per_g.inverse() * shift_v;
  }
  NormConstraintOptions with = IdealOptions();
  auto solved = SolveNormConstraint(sim.recording, cal, with);
  ASSERT_TRUE(solved.ok()) << solved.status().ToString();
  ExpectDistancesNear(solved->result, sim.truth, kIdealRelativeTolerance);
  for (int k = 0; k < 2; ++k) {
    ASSERT_TRUE(solved->summary.sensors[k].bias_mps2.has_value());
    EXPECT_LT((*solved->summary.sensors[k].bias_mps2 - expected_bias[k]).norm(),
              kIdealRelativeTolerance * expected_bias[k].norm())
        << k;
  }
  // Without the bias in the fit the same data miss by far more (≈ 0.2 m/s² against q·r).
  NormConstraintOptions without = with;
  without.estimate_accel_bias = false;
  auto plain = SolveNormConstraint(sim.recording, cal, without);
  ASSERT_TRUE(plain.ok()) << plain.status().ToString();
  const double err_plain =
      std::abs(plain->result.distance_joint_a1_m - sim.truth["distance_joint_a1_m"].get<double>());
  EXPECT_GT(err_plain, 100.0 * kIdealRelativeTolerance);
}

TEST(NormConstraint, RefusesRecordingsItCannotUse) {
  auto sim = Simulate("thesis", 1, /*ideal=*/true, 20.0);
  {  // No gyro column.
    Recording r = sim.recording;
    r.header.channels.gyro = false;
    auto s = SolveNormConstraint(r, sim.true_calibration);
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.status().message().find("gyro"), std::string::npos) << s.status().message();
  }
  {  // No a1 column (a2 alone cannot define the a1 frame).
    Recording r = sim.recording;
    r.header.channels.accel[0] = false;
    auto s = SolveNormConstraint(r, sim.true_calibration);
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.status().message().find("a1"), std::string::npos) << s.status().message();
  }
  {  // Only the initial static hold: no excitation.
    Recording r = sim.recording;
    r.samples.resize(2000);
    auto s = SolveNormConstraint(r, sim.true_calibration);
    ASSERT_FALSE(s.ok());
    EXPECT_EQ(s.status().code(), StatusCode::kFailedPrecondition);
    EXPECT_NE(s.status().message().find("insufficient excitation"), std::string::npos);
  }
  {  // Too short for the smoother.
    Recording r = sim.recording;
    r.samples.resize(500);
    EXPECT_EQ(SolveNormConstraint(r, sim.true_calibration).status().code(),
              StatusCode::kFailedPrecondition);
  }
  NormConstraintOptions bad;
  bad.huber_k = 0.0;
  EXPECT_EQ(SolveNormConstraint(sim.recording, sim.true_calibration, bad).status().code(),
            StatusCode::kInvalidArgument);
  NormConstraintOptions window;
  window.window_begin_s = 5.0;
  window.window_end_s = 4.0;
  EXPECT_EQ(window.Validate().code(), StatusCode::kInvalidArgument);
}

// Measurement, run by hand (not a pass/fail test):
//   build-norm/tests/accelpos_test_core_positioning --gtest_also_run_disabled_tests
//   --gtest_filter='*DISABLED_Measure*'
TEST(NormConstraint, DISABLED_MeasureRelativeErrors) {
  struct Case {
    const char* scenario;
    std::uint64_t seed;
  };
  const Case cases[] = {{"thesis", 1},   {"thesis", 2}, {"thesis", 3}, {"thesis", 4},
                        {"thesis", 5},   {"tilted", 1}, {"slow", 1},   {"noisy", 1},
                        {"long_arm", 1}, {"random", 1}, {"random", 2}, {"static_heavy", 1}};
  std::printf("%-12s %4s %5s | %8s %8s %8s | %8s %8s %8s | %s\n", "scenario", "seed", "cal",
              "eA1A2%", "eOA1%", "eOA2%", "sA1A2%", "sOA1%", "sOA2%", "note");
  for (const Case& c : cases) {
    sim::ScenarioOptions o;
    o.name = c.scenario;
    o.seed = c.seed;
    const auto sim = SimulateWith(o);
    // Variants (defaults: biases estimated, errors-in-variables corrected): the true
    // calibration; the perturbed one; the perturbed one without bias estimation; the true one
    // with only the accelerometer biases / sensitivities / the gyro perturbed (defaults); the
    // true one without the errors-in-variables correction.
    const char* names[] = {"true", "pert", "pert-b", "bias", "sens", "gyro", "noEIV"};
    for (int variant = 0; variant < 7; ++variant) {
      Calibration cal =
          variant == 1 || variant == 2 ? sim.perturbed_calibration : sim.true_calibration;
      for (int k = 0; k < kMaxAccelerometers; ++k) {
        if (!cal.accelerometers[k]) continue;
        if (variant == 3) {
          cal.accelerometers[k]->bias = sim.perturbed_calibration.accelerometers[k]->bias;
        }
        if (variant == 4) {
          cal.accelerometers[k]->sensitivity_per_g =
              sim.perturbed_calibration.accelerometers[k]->sensitivity_per_g;
        }
      }
      if (variant == 5) cal.gyro = sim.perturbed_calibration.gyro;
      NormConstraintOptions options;
      options.errors_in_variables_correction = variant != 6;
      options.estimate_accel_bias = variant != 2;
      const char* label = names[variant];
      auto s = SolveNormConstraint(sim.recording, cal, options);
      if (!s.ok()) {
        std::printf("%-12s %4llu %5s | %s\n", c.scenario, static_cast<unsigned long long>(c.seed),
                    label, s.status().ToString().c_str());
        continue;
      }
      const auto& r = s->result;
      auto rel = [&](double est, const char* key) {
        return 100.0 * (est - sim.truth[key].get<double>()) / sim.truth[key].get<double>();
      };
      std::printf("%-12s %4llu %5s | %+8.3f %+8.3f %+8.3f | %8.3f %8.3f %8.3f | %s\n", c.scenario,
                  static_cast<unsigned long long>(c.seed), label,
                  rel(r.distance_a1_a2_m, "distance_a1_a2_m"),
                  rel(r.distance_joint_a1_m, "distance_joint_a1_m"),
                  rel(r.distance_joint_a2_m, "distance_joint_a2_m"),
                  100.0 * *r.sigma.distance_a1_a2_m / r.distance_a1_a2_m,
                  100.0 * *r.sigma.distance_joint_a1_m / r.distance_joint_a1_m,
                  100.0 * *r.sigma.distance_joint_a2_m / r.distance_joint_a2_m,
                  s->summary.message.c_str());
    }
  }
}

// Solves what `accelpos sim --scenario NAME --seed N --out DIR` wrote, by hand:
//   NORM_SIM_DIR=DIR build-norm/tests/accelpos_test_core_positioning
//     --gtest_also_run_disabled_tests --gtest_filter='*DISABLED_SolveSimDirectory*'
TEST(NormConstraint, DISABLED_SolveSimDirectory) {
  const char* dir = std::getenv("NORM_SIM_DIR");
  if (dir == nullptr) GTEST_SKIP() << "NORM_SIM_DIR not set";
  const std::string d(dir);
  auto recording = ReadRecordingCsv(d + "/recording.csv");
  ASSERT_TRUE(recording.ok()) << recording.status().ToString();
  auto truth_text = ReadFileToString(d + "/truth.json", 64u << 20);
  ASSERT_TRUE(truth_text.ok());
  const nlohmann::json truth = nlohmann::json::parse(*truth_text);
  for (const char* name : {"calibration.json", "calibration_perturbed.json"}) {
    auto cal = ReadCalibrationFile(d + "/" + name);
    ASSERT_TRUE(cal.ok()) << cal.status().ToString();
    auto s = SolveNormConstraint(*recording, *cal);
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    const auto& r = s->result;
    auto rel = [&](double est, const char* key) {
      return 100.0 * (est - truth[key].get<double>()) / truth[key].get<double>();
    };
    std::printf("%-28s  A1A2 %+.3f %%  OA1 %+.3f %%  OA2 %+.3f %%  | %s\n", name,
                r.has_a2 ? rel(r.distance_a1_a2_m, "distance_a1_a2_m") : 0.0,
                rel(r.distance_joint_a1_m, "distance_joint_a1_m"),
                r.has_a2 ? rel(r.distance_joint_a2_m, "distance_joint_a2_m") : 0.0,
                s->summary.message.c_str());
  }
}

}  // namespace
}  // namespace accelpos::positioning
