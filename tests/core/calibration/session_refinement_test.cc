#include "core/calibration/session_refinement.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "core/sim/simulator.h"

namespace accelpos::calibration {
namespace {

sim::SimulationOutput Simulate(const std::string& scenario, std::uint64_t seed, bool ideal) {
  sim::ScenarioOptions options;
  options.name = scenario;
  options.seed = seed;
  options.ideal = ideal;
  auto out = sim::Simulate(options);
  EXPECT_TRUE(out.ok()) << out.status().ToString();
  return std::move(out).value();
}

// Options under which noise-free data dominate every prior: a tiny "ADC step" (the ideal
// holds have zero variance; 1 µV keeps the weights finite), and step / gyro-mean floors far
// below the prior widths. The prior then pulls by (σ_data / σ_prior)² ≤ 1e-8 of the
// perturbation.
RecordingRefinementOptions IdealOptions() {
  RecordingRefinementOptions o;
  o.adc_lsb = 1e-6;
  // The detector measures the noise on the first second, which is 0 here: give it a floor
  // (V², far below any motion's variance).
  o.holds.detector.accel_noise_variance = 1e-12;
  o.holds.detector.gyro_noise_variance = 1e-12;
  o.refinement.step_sigma_floor_rad = 1e-7;
  o.refinement.gyro_mean_sigma_floor_v = 1e-8;
  return o;
}

const RefinedParameter* Find(const SessionRefinementResult& r, const std::string& name) {
  for (const auto& p : r.parameters) {
    if (p.name == name) return &p;
  }
  return nullptr;
}

// Noise-free recovery. What is left is the trapezoid rule on the gyro steps (≈ 1e-7 rad over
// a 1 kHz min-jerk move) spread over the parameters, and the prior's pull of ≤ 1e-8 of a
// ≤ 3 mV / 1 % perturbation. Tolerances, with a margin of ~10 over what those give:
constexpr double kIdealBiasTolV = 2e-6;  // ≈ 14 µg at 0.145 V/g
constexpr double kIdealSensitivityTolRel = 2e-5;
constexpr double kIdealDeltaTolRad = 2e-6;
constexpr double kIdealGyroOffsetTolV = 1e-6;
constexpr double kIdealGyroScaleTolRel = 2e-5;

TEST(SessionRefinement, RecoversThePerturbationOnIdealData) {
  for (const char* scenario : {"thesis", "tilted"}) {
    SCOPED_TRACE(scenario);
    const auto sim = Simulate(scenario, 1, /*ideal=*/true);
    auto refined =
        RefineCalibrationFromRecording(sim.recording, sim.perturbed_calibration, IdealOptions());
    ASSERT_TRUE(refined.ok()) << refined.status().ToString();
    const auto& r = refined->refinement;
    ASSERT_TRUE(r.summary.accepted) << r.summary.message;
    EXPECT_TRUE(r.summary.converged);
    const Calibration& c = r.calibration;
    const Calibration& t = sim.true_calibration;
    for (int k = 0; k < 2; ++k) {
      SCOPED_TRACE(AccelName(k));
      const auto& a = *c.accelerometers[k];
      const auto& at = *t.accelerometers[k];
      EXPECT_LT((a.bias - at.bias).cwiseAbs().maxCoeff(), kIdealBiasTolV);
      EXPECT_LT((a.sensitivity_per_g - at.sensitivity_per_g).cwiseAbs().maxCoeff(),
                kIdealSensitivityTolRel * std::abs(at.sensitivity_per_g(0, 0)));
      EXPECT_NEAR(a.delta_rad, at.delta_rad, kIdealDeltaTolRad);
    }
    EXPECT_NEAR(c.gyro->offset, t.gyro->offset, kIdealGyroOffsetTolV);
    EXPECT_NEAR(c.gyro->sensitivity_per_rad_s, t.gyro->sensitivity_per_rad_s,
                kIdealGyroScaleTolRel * t.gyro->sensitivity_per_rad_s);
    EXPECT_EQ(c.gyro->offset_provenance->method, "session-refinement");
  }
}

// Normalised squared distance to the truth, in units of the prior widths, over the biases,
// sensitivities, delta and the gyro's offset and scale.
double NormalisedError(const Calibration& c, const Calibration& truth,
                       const SessionRefinementResult& r) {
  double ss = 0.0;
  auto add = [&](const std::string& name, double value, double true_value) {
    const RefinedParameter* p = Find(r, name);
    ASSERT_NE(p, nullptr) << name;
    ss += std::pow((value - true_value) / p->prior_sigma, 2);
  };
  for (int k = 0; k < 2; ++k) {
    const std::string n = AccelName(k);
    const auto& a = *c.accelerometers[k];
    const auto& at = *truth.accelerometers[k];
    add(n + ".bias_x", a.bias.x(), at.bias.x());
    add(n + ".bias_y", a.bias.y(), at.bias.y());
    add(n + ".sensitivity_xx", a.sensitivity_per_g(0, 0), at.sensitivity_per_g(0, 0));
    add(n + ".sensitivity_xy", a.sensitivity_per_g(0, 1), at.sensitivity_per_g(0, 1));
    add(n + ".sensitivity_yy", a.sensitivity_per_g(1, 1), at.sensitivity_per_g(1, 1));
  }
  add("gyro.sensitivity_per_rad_s", c.gyro->sensitivity_per_rad_s,
      truth.gyro->sensitivity_per_rad_s);
  // The offset at the reference time (where it is estimated).
  const double t = r.t_ref_s;
  add("gyro.offset_at_t_ref", c.gyro->offset + c.gyro->offset_drift_per_s * t,
      truth.gyro->offset + truth.gyro->offset_drift_per_s * t);
  return ss;
}

// With datasheet noise the refined calibration must be closer to the truth than the
// perturbed prior. Expected sizes, in units of the prior widths squared: each bias error of
// the prior is uniform within ±1 σ_prior (mean square 1/3), the gyro offset's 0.4–0.8 σ and
// the scale's 0.33–0.67 σ, so the prior scores ≈ 2–3; the refined biases have posterior
// σ ≈ 0.2–0.35 σ_prior and the offset ≈ 0.02 σ_prior, so the refinement scores ≈ 0.5. Half
// of the prior's score leaves a factor of ~2 for the draw.
constexpr double kImprovementFactor = 0.5;
// The gyro offset is read directly in every hold (σ ≈ 0.1–0.2 mV) and the prior is off by
// 2–4 mV by construction: the refined error must be below a quarter of the prior's.
constexpr double kGyroOffsetImprovement = 0.25;

TEST(SessionRefinement, NoisyThesisWithPerturbedCalibrationMovesTowardsTheTruth) {
  for (std::uint64_t seed : {2u, 3u}) {
    SCOPED_TRACE(seed);
    const auto sim = Simulate("thesis", seed, /*ideal=*/false);
    auto refined = RefineCalibrationFromRecording(sim.recording, sim.perturbed_calibration);
    ASSERT_TRUE(refined.ok()) << refined.status().ToString();
    const auto& r = refined->refinement;
    ASSERT_TRUE(r.summary.accepted) << r.summary.message;
    const double before = NormalisedError(sim.perturbed_calibration, sim.true_calibration, r);
    const double after = NormalisedError(r.calibration, sim.true_calibration, r);
    EXPECT_LT(after, kImprovementFactor * before) << r.ReportText();
    const double t = r.t_ref_s;
    auto offset_at = [t](const Calibration& c) {
      return c.gyro->offset + c.gyro->offset_drift_per_s * t;
    };
    const double truth = offset_at(sim.true_calibration);
    EXPECT_LT(std::abs(offset_at(r.calibration) - truth),
              kGyroOffsetImprovement * std::abs(offset_at(sim.perturbed_calibration) - truth));
    // The posterior can only be narrower than the prior (priors are part of the normal matrix).
    for (const auto& p : r.parameters) {
      EXPECT_GT(p.posterior_sigma, 0.0) << p.name;
      EXPECT_LE(p.posterior_sigma, p.prior_sigma) << p.name;
    }
  }
}

TEST(SessionRefinement, TwoHoldsKeepThePriorWithAWarning) {
  const auto sim = Simulate("thesis", 4, /*ideal=*/false);
  auto found = FindHolds(sim.recording.samples, sim.recording.header.channels, HoldOptions{});
  ASSERT_TRUE(found.ok());
  ASSERT_GE(found->size(), 2u);
  SessionRefinementInput in;
  in.holds = {(*found)[0], (*found)[1]};
  SessionRefinementOptions options;
  options.adc_lsb = 20.0 / 16384.0;
  auto r = RefineSession(in, sim.perturbed_calibration, options);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_FALSE(r->summary.accepted);
  EXPECT_EQ(r->calibration, sim.perturbed_calibration);
  EXPECT_FALSE(r->summary.warnings.empty());
  // Two directions cannot separate bias from sensitivity: these stay near their prior widths.
  for (const char* name : {"a1.sensitivity_xx", "a1.sensitivity_yy", "a2.sensitivity_xy"}) {
    const RefinedParameter* p = Find(*r, name);
    ASSERT_NE(p, nullptr);
    EXPECT_TRUE(p->prior_dominated) << name << " " << p->posterior_sigma << " " << p->prior_sigma;
  }
  // Without steps the gyro scale keeps exactly its prior width.
  const RefinedParameter* s = Find(*r, "gyro.sensitivity_per_rad_s");
  ASSERT_NE(s, nullptr);
  EXPECT_NEAR(s->posterior_sigma, s->prior_sigma, 1e-9 * s->prior_sigma);
}

TEST(SessionRefinement, RefusesUnusableInput) {
  const auto sim = Simulate("thesis", 1, /*ideal=*/false);
  auto found = FindHolds(sim.recording.samples, sim.recording.header.channels, HoldOptions{});
  ASSERT_TRUE(found.ok());
  ASSERT_GE(found->size(), 3u);
  SessionRefinementOptions options;
  SessionRefinementInput in;
  // No hold, one hold.
  EXPECT_EQ(RefineSession(in, sim.perturbed_calibration, options).status().code(),
            StatusCode::kFailedPrecondition);
  in.holds = {(*found)[0]};
  const auto one = RefineSession(in, sim.perturbed_calibration, options);
  EXPECT_EQ(one.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(one.status().message().find("at least 2"), std::string::npos);
  // Steps that do not match the holds.
  in.holds = {(*found)[0], (*found)[1], (*found)[2]};
  in.steps.resize(1);
  EXPECT_EQ(RefineSession(in, sim.perturbed_calibration, options).status().code(),
            StatusCode::kInvalidArgument);
  // Holds out of time order.
  in.steps.clear();
  in.holds = {(*found)[1], (*found)[0]};
  EXPECT_EQ(RefineSession(in, sim.perturbed_calibration, options).status().code(),
            StatusCode::kInvalidArgument);
  // No a1 in the calibration.
  in.holds = {(*found)[0], (*found)[1]};
  Calibration no_a1 = sim.perturbed_calibration;
  no_a1.accelerometers[0].reset();
  EXPECT_EQ(RefineSession(in, no_a1, options).status().code(), StatusCode::kFailedPrecondition);
  // Bad options.
  SessionRefinementOptions bad;
  bad.bias_prior_sigma_v = 0.0;
  EXPECT_EQ(RefineSession(in, sim.perturbed_calibration, bad).status().code(),
            StatusCode::kInvalidArgument);
  // A calibration in other units than the recording.
  Calibration si = sim.perturbed_calibration;
  si.raw_units = RawUnits::kSi;
  EXPECT_EQ(RefineCalibrationFromRecording(sim.recording, si).status().code(),
            StatusCode::kFailedPrecondition);
  // A recording without any hold (the middle of a swing).
  Recording moving = sim.recording;
  const auto [b, e] = IndexRange(moving.samples, 5.0, 12.0);
  moving.samples = std::vector<Sample>(moving.samples.begin() + b, moving.samples.begin() + e);
  const auto none = RefineCalibrationFromRecording(moving, sim.perturbed_calibration);
  EXPECT_EQ(none.status().code(), StatusCode::kFailedPrecondition) << none.status().ToString();
}

// Central differences of the residuals against the analytic Jacobian. Step 1e-6 relative:
// truncation O(h²) ≈ 1e-12 and rounding ≈ eps·|r|/h ≈ 1e-10·|r|; residuals here are O(1–100).
constexpr double kJacobianTol = 1e-5;

TEST(SessionRefinement, JacobianMatchesCentralDifferences) {
  const auto sim = Simulate("thesis", 2, /*ideal=*/false);
  auto refined = RefineCalibrationFromRecording(sim.recording, sim.perturbed_calibration);
  ASSERT_TRUE(refined.ok()) << refined.status().ToString();
  SessionRefinementInput in{refined->holds, refined->steps};
  Calibration prior = sim.perturbed_calibration;
  prior.accelerometers[1]->mirrored = true;  // exercise the mirrored branch as well
  SessionRefinementOptions options;
  options.adc_lsb = 20.0 / 16384.0;
  RefinementLayout lay;
  lay.accels = {0, 1};
  lay.accels_offset = {0, 5};
  lay.gyro = lay.drift = true;
  lay.gyro_offset = 11;
  lay.gyro_drift = 12;
  lay.gyro_scale = 13;
  lay.psi0 = 14;
  lay.holds = static_cast<int>(in.holds.size());
  lay.size = lay.psi0 + lay.holds;
  Eigen::VectorXd x(lay.size);
  const auto& a1 = *prior.accelerometers[0];
  const auto& a2 = *prior.accelerometers[1];
  x << a1.bias, a1.sensitivity_per_g(0, 0), a1.sensitivity_per_g(0, 1), a1.sensitivity_per_g(1, 1),
      a2.bias, a2.sensitivity_per_g(0, 0), a2.sensitivity_per_g(0, 1), a2.sensitivity_per_g(1, 1),
      a2.delta_rad + 0.1, prior.gyro->offset, 1e-5, prior.gyro->sensitivity_per_rad_s,
      Eigen::VectorXd::LinSpaced(lay.holds, -0.5, 0.7);
  const double t_ref = 40.0;
  Eigen::VectorXd r;
  Eigen::MatrixXd j;
  RefinementResiduals(in, prior, options, lay, t_ref, x, &r, &j);
  for (int c = 0; c < lay.size; ++c) {
    const double h = 1e-6 * std::max(1e-3, std::abs(x(c)));
    Eigen::VectorXd xp = x, xm = x, rp, rm;
    Eigen::MatrixXd unused;
    xp(c) += h;
    xm(c) -= h;
    RefinementResiduals(in, prior, options, lay, t_ref, xp, &rp, &unused);
    RefinementResiduals(in, prior, options, lay, t_ref, xm, &rm, &unused);
    const Eigen::VectorXd num = (rp - rm) / (2.0 * h);
    const double scale = std::max(1.0, j.col(c).cwiseAbs().maxCoeff());
    EXPECT_LT((num - j.col(c)).cwiseAbs().maxCoeff(), kJacobianTol * scale) << "column " << c;
  }
}

// Streaming moments against the closed form for a linear signal raw = a + b t: the
// trapezoid rule is exact for m0 = a T + b (t1² − t0²)/2; for m1 = ∫ (a + b t)(t − t0) dt the
// integrand is quadratic and the rule errs by exactly T h² f''/12 = T h² b / 6.
constexpr double kExactTol = 1e-9;

TEST(SessionRefinement, MomentAccumulatorIsExactForALinearSignal) {
  const double a = 2.5, b = 0.01, t0 = 3.0, t1 = 8.0;
  GyroMomentAccumulator acc;
  for (int i = 0; i <= 5000; ++i) {
    const double t = t0 + (t1 - t0) * i / 5000.0;
    acc.Add(t, a + b * t);
  }
  const GyroMoments m = acc.Take();
  const double T = t1 - t0;
  EXPECT_NEAR(m.m0, a * T + 0.5 * b * (t1 * t1 - t0 * t0), kExactTol);
  const double h = T / 5000.0;
  EXPECT_NEAR(m.m1, (a + b * t0) * T * T / 2.0 + b * T * T * T / 3.0 + T * h * h * b / 6.0,
              kExactTol);
  EXPECT_TRUE(m.usable);
  // A constant raw value c over a step: the angle step is c·∫w; ∫w = Ta/2 + Tm + Tb/2.
  GyroMoments ha{0.0, 2.0, 2.0 * 1.5, 1.5 * 2.0}, mid{2.0, 5.0, 3.0 * 1.5, 1.5 * 4.5},
      hb{5.0, 9.0, 4.0 * 1.5, 1.5 * 8.0};
  const GyroStep st = MakeGyroStep(ha, mid, hb);
  EXPECT_NEAR(st.weight_integral_s, 1.0 + 3.0 + 2.0, kExactTol);
  EXPECT_NEAR(st.raw_integral, 1.5 * st.weight_integral_s, kExactTol);
  // ∫ t w dt: ramp 0..2 gives 4/3, plateau 2..5 gives 10.5, ramp-down 5..9 gives 10 + 16/6.
  EXPECT_NEAR(st.time_moment_s2, 4.0 / 3.0 + 10.5 + 10.0 + 16.0 / 6.0, kExactTol);
}

}  // namespace
}  // namespace accelpos::calibration
