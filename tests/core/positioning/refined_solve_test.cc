#include "core/positioning/refined_solve.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/sim/simulator.h"
#include "tests/core/positioning/engines_testing.h"

namespace accelpos::positioning {
namespace {

using testing::WorstRelativeError;

// Ideal data with the perturbed calibration: the refinement recovers the calibration to
// ≈ 1e-5 (session_refinement_test), which leaves the batch solver's own discretisation
// (1e-4, batch_ls_test) plus ≈ 1e-5 · g / q of calibration error: 5e-4 in all.
constexpr double kIdealRefinedTolerance = 5e-4;

TEST(RefinedSolve, IdealDataWithPerturbedCalibrationRecoversTheGeometry) {
  const auto sim = testing::SimulateScenario("thesis", 1, /*ideal=*/true);
  RefinedSolveOptions options;
  options.refinement.adc_lsb = 1e-6;  // ideal: no ADC; see session_refinement_test
  options.refinement.holds.detector.accel_noise_variance = 1e-12;
  options.refinement.holds.detector.gyro_noise_variance = 1e-12;
  options.refinement.refinement.step_sigma_floor_rad = 1e-7;
  auto solved = SolveBatchLsRefined(sim.recording, sim.perturbed_calibration, options);
  ASSERT_TRUE(solved.ok()) << solved.status().ToString();
  ASSERT_TRUE(solved->refined());
  EXPECT_LT(WorstRelativeError(solved->solve.result, sim.truth), kIdealRefinedTolerance);
}

// Datasheet noise, perturbed calibration, thesis: §10 reports 0.2–0.5 % after refinement in
// the seed's geometry (this code measured 0.2–0.6 % over seeds 1–5), against 1.5–3 %
// without. The test asserts the refinement's gain, not its best figure: the refined error
// is below 1 % and below the unrefined one.
constexpr double kNoisyRefinedTolerance = 1e-2;

TEST(RefinedSolve, RefinementBeatsTheStoredCalibrationOnNoisyThesis) {
  const auto sim = testing::SimulateScenario("thesis", 4, /*ideal=*/false);
  auto refined = SolveBatchLsRefined(sim.recording, sim.perturbed_calibration);
  ASSERT_TRUE(refined.ok()) << refined.status().ToString();
  ASSERT_TRUE(refined->refined()) << refined->refinement->refinement.summary.message;
  RefinedSolveOptions off;
  off.refine = false;
  auto plain = SolveBatchLsRefined(sim.recording, sim.perturbed_calibration, off);
  ASSERT_TRUE(plain.ok()) << plain.status().ToString();
  EXPECT_FALSE(plain->refinement.has_value());
  const double e_refined = WorstRelativeError(refined->solve.result, sim.truth);
  const double e_plain = WorstRelativeError(plain->solve.result, sim.truth);
  EXPECT_LT(e_refined, kNoisyRefinedTolerance);
  EXPECT_LT(e_refined, e_plain);
  // The refined delta is reported in the result (formats.md `delta_rad`).
  ASSERT_TRUE(refined->solve.result.delta_rad.has_value());
  EXPECT_EQ(*refined->solve.result.delta_rad,
            refined->calibration_used.accelerometers[1]->delta_rad);
}

TEST(RefinedSolve, WithoutHoldsItSolvesWithTheStoredCalibrationAndSaysWhy) {
  const auto sim = testing::SimulateScenario("thesis", 2, /*ideal=*/false);
  Recording moving = sim.recording;
  // Keep the first hold (the solver needs its initial static second) and the first burst.
  const auto [b, e] = calibration::IndexRange(moving.samples, 0.0, 12.0);
  moving.samples = std::vector<Sample>(moving.samples.begin() + b, moving.samples.begin() + e);
  auto solved = SolveBatchLsRefined(moving, sim.perturbed_calibration);
  ASSERT_TRUE(solved.ok()) << solved.status().ToString();
  EXPECT_FALSE(solved->refined());
  EXPECT_FALSE(solved->refinement.has_value());
  EXPECT_EQ(solved->refinement_status.code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(solved->calibration_used, sim.perturbed_calibration);
}

}  // namespace
}  // namespace accelpos::positioning
