// In-session calibration refinement on the streaming path (EngineRunOptions::refine_calibration,
// positioning-math.md §10, §11): the runner's hold summaries and gyro steps against the batch
// statistics of the same samples, the refined calibration against the simulator's truth, and
// what it does to the streaming engines' accuracy with the perturbed calibration.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "core/calibration/holds.h"
#include "core/calibration/session_refinement.h"
#include "core/positioning/engine_runner.h"
#include "tests/core/positioning/engines_testing.h"

namespace accelpos::positioning {
namespace {

using testing::WorstRelativeError;

std::unique_ptr<EngineRunner> RunOn(const sim::SimulationOutput& sim, const Calibration& cal,
                                    EngineKind kind, const EngineRunOptions& options = {}) {
  auto runner = EngineRunner::Create(cal, sim.recording.header.units, sim.recording.header.channels,
                                     1e-3, kind, options);
  EXPECT_TRUE(runner.ok()) << runner.status().ToString();
  const auto& s = sim.recording.samples;
  EXPECT_TRUE((*runner)->PushSamples(s.data(), s.size()).ok());
  return std::move(runner).value();
}

// The runner keeps each hold as cumulative sums of the raw readings (recovered from the
// converted ones) between two snapshots; the same samples through HoldsFromRanges (the batch
// statistics) must give the same means to rounding (1e-9 V: sums of ~2000 readings of ~1.3 V
// whose recovery from SI is exact to ~1e-15 relative), the same variances to 1e-6 relative,
// and effective sample counts within 1 % (the streaming lag-1 products skip one boundary
// term). The gyro steps from cumulative integrals must match GyroMomentAccumulator over the
// same samples to 1e-9 V·s (trapezoids of the same values in another order).
TEST(StreamingRefinement, HoldSummariesAndStepsMatchTheBatchStatistics) {
  const auto sim = testing::SimulateScenario("thesis", 13, /*ideal=*/false, 60.0);
  auto runner = RunOn(sim, sim.perturbed_calibration, EngineKind::kRls);
  const auto& holds = runner->refinement_holds();
  const auto& steps = runner->refinement_steps();
  ASSERT_GE(holds.size(), 3U);
  ASSERT_EQ(steps.size(), holds.size() - 1);
  const auto& samples = sim.recording.samples;
  // The window is (begin snapshot, end snapshot]: its first sample follows t_begin_s.
  std::vector<calibration::GyroMoments> hold_moments;
  for (const calibration::Hold& h : holds) {
    auto r = calibration::IndexRange(samples, h.t_begin_s - 0.5e-3, h.t_begin_s + 0.5e-3);
    const std::int64_t first = r.first;
    r = calibration::IndexRange(samples, h.t_end_s - 0.5e-3, h.t_end_s + 0.5e-3);
    const std::int64_t last = r.first;
    ASSERT_NEAR(samples[first].t_s, h.t_begin_s, 1e-9);
    ASSERT_NEAR(samples[last].t_s, h.t_end_s, 1e-9);
    ASSERT_EQ(last - first, h.samples);
    auto batch =
        calibration::HoldsFromRanges(samples, sim.recording.header.channels, {{first + 1, last}});
    ASSERT_TRUE(batch.ok()) << batch.status().ToString();
    const calibration::Hold& b = batch->front();
    EXPECT_NEAR(h.mean_gyro, b.mean_gyro, 1e-9);
    EXPECT_NEAR(h.var_gyro, b.var_gyro, 1e-6 * b.var_gyro);
    for (int k = 0; k < 2; ++k) {
      for (int a = 0; a < 2; ++a) {
        EXPECT_NEAR(h.mean_accel[k](a), b.mean_accel[k](a), 1e-9) << "a" << k + 1 << " axis " << a;
        EXPECT_NEAR(h.var_accel[k](a), b.var_accel[k](a), 1e-6 * b.var_accel[k](a));
      }
    }
    EXPECT_NEAR(h.accel_effective_samples, b.accel_effective_samples,
                0.01 * b.accel_effective_samples);
    EXPECT_NEAR(h.gyro_effective_samples, b.gyro_effective_samples,
                0.01 * b.gyro_effective_samples);
    calibration::GyroMomentAccumulator acc;
    for (std::int64_t i = first; i <= last; ++i) acc.Add(samples[i].t_s, samples[i].gyro);
    hold_moments.push_back(acc.Take());
  }
  for (size_t j = 0; j + 1 < holds.size(); ++j) {
    calibration::GyroMomentAccumulator between;
    auto a = calibration::IndexRange(samples, holds[j].t_end_s - 0.5e-3, holds[j].t_end_s + 0.5e-3);
    auto b = calibration::IndexRange(samples, holds[j + 1].t_begin_s - 0.5e-3,
                                     holds[j + 1].t_begin_s + 0.5e-3);
    for (std::int64_t i = a.first; i <= b.first; ++i) between.Add(samples[i].t_s, samples[i].gyro);
    const calibration::GyroStep want =
        calibration::MakeGyroStep(hold_moments[j], between.Take(), hold_moments[j + 1]);
    SCOPED_TRACE(j);
    EXPECT_TRUE(steps[j].usable);
    EXPECT_NEAR(steps[j].raw_integral, want.raw_integral, 1e-9);
    EXPECT_NEAR(steps[j].weight_integral_s, want.weight_integral_s, 1e-9);
    EXPECT_NEAR(steps[j].time_moment_s2, want.time_moment_s2, 1e-6);
    EXPECT_NEAR(steps[j].weight_sq_integral_s, want.weight_sq_integral_s, 1e-9);
  }
}

// The thesis with the perturbed calibration (the simulator draws bias, sensitivity and gyro
// offset and scale errors, and leaves delta at the truth): the calibration in force at the end
// must be closer to the truth than the stored one wherever the stored one is off by more than
// the refinement's own resolution on 5–6 holds over ≈ 70° (§11: bias and sensitivity trade on
// so small a spread; measured posterior sd 0.3–0.4 % for the gyro scale, 0.1–0.2° for delta).
// Measured: gyro scale error 0.83 / 0.82 / 0.59 % → 0.00 / 0.12 / 0.08 %, delta 0.10 / 0.09 /
// 0.01° off after refinement (0 stored).
TEST(StreamingRefinement, RecoversThePerturbedGyroScaleAndKeepsDelta) {
  for (std::uint64_t seed : {13, 17, 19}) {
    SCOPED_TRACE(seed);
    const auto sim = testing::SimulateScenario("thesis", seed, /*ideal=*/false, std::nullopt);
    auto runner = RunOn(sim, sim.perturbed_calibration, EngineKind::kRls);
    ASSERT_GE(runner->calibration_updates(), 1);
    const Calibration& in_force = runner->calibration_in_force();
    const Calibration& truth = sim.true_calibration;
    const Calibration& stored = sim.perturbed_calibration;
    auto scale_err = [&](const Calibration& c) {
      return std::abs(c.gyro->sensitivity_per_rad_s / truth.gyro->sensitivity_per_rad_s - 1.0);
    };
    auto delta_err = [&](const Calibration& c) {
      return std::abs(c.accelerometers[1]->delta_rad - truth.accelerometers[1]->delta_rad);
    };
    std::printf(
        "seed %llu: gyro scale error %.4f -> %.4f, delta error %.3f -> %.3f deg, %d updates\n",
        static_cast<unsigned long long>(seed), scale_err(stored), scale_err(in_force),
        delta_err(stored) * 180 / M_PI, delta_err(in_force) * 180 / M_PI,
        runner->calibration_updates());
    // Resolution floors: 0.4 % for the scale, 0.2° for delta (the posterior sds above).
    EXPECT_LT(scale_err(in_force), std::max(0.5 * scale_err(stored), 4e-3));
    EXPECT_LT(delta_err(in_force), std::max(0.5 * delta_err(stored), 0.2 * M_PI / 180.0));
    // The report of what moved: the refinement in force, in the result.
    auto run = runner->Finish();
    ASSERT_TRUE(run.ok());
    ASSERT_TRUE(run->summary.refinement.has_value());
    EXPECT_TRUE(run->summary.refinement->summary.accepted);
    EXPECT_EQ(run->result.extra.at("calibration_updates").get<int>(),
              runner->calibration_updates());
  }
}

// The point of it (positioning-math.md §10: 6–40 % without refinement on the seed's hardware):
// the streaming least squares with the perturbed calibration, refined in-session against not,
// on three seeds outside the accuracy bench's 1–5. Measured worst over the three distances:
// seed 13 0.76 % (2.72 % without), 17 0.35 % (2.44 %), 19 0.24 % (1.11 %). Bounds: 1 % (the
// issue's bound for the best engine on the other scenarios; on the thesis the best engine,
// batch-ls, refines jointly with the motion and meets 0.5 %), and at most half the unrefined
// error.
TEST(StreamingRefinement, RlsWithThePerturbedCalibrationWithinOnePercentWhenRefined) {
  for (std::uint64_t seed : {13, 17, 19}) {
    SCOPED_TRACE(seed);
    const auto sim = testing::SimulateScenario("thesis", seed, /*ideal=*/false, std::nullopt);
    EngineRunOptions off;
    off.refine_calibration = false;
    auto refined = RunOn(sim, sim.perturbed_calibration, EngineKind::kRls)->Finish();
    auto plain = RunOn(sim, sim.perturbed_calibration, EngineKind::kRls, off)->Finish();
    ASSERT_TRUE(refined.ok() && plain.ok());
    const double e_refined = WorstRelativeError(refined->result, sim.truth);
    const double e_plain = WorstRelativeError(plain->result, sim.truth);
    std::printf("seed %llu: rls worst %.4f refined, %.4f not; %s\n",
                static_cast<unsigned long long>(seed), e_refined, e_plain,
                refined->summary.message.c_str());
    EXPECT_LT(e_refined, 0.01);
    EXPECT_LT(e_refined, 0.5 * e_plain);
    EXPECT_EQ(plain->summary.calibration_updates, 0);
    EXPECT_FALSE(plain->result.extra.contains("calibration_updates"));
  }
}

}  // namespace
}  // namespace accelpos::positioning
