// The offline driver on simulated recordings: sensors, smoother, alignment, convergence.
#include "core/positioning/engine_runner.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <optional>

#include "core/sim/simulator.h"
#include "tests/core/positioning/engines_testing.h"

namespace accelpos::positioning {
namespace {

using testing::WorstRelativeError;

// The target: the seed's EKF and analytic engines within 3 % on the thesis with the
// true calibration (datasheet noise, 14-bit ADC, sensor filters).
constexpr double kThesisTrueCalibrationTolerance = 0.03;

// Fixed seed 5, 90 s, full sensor model. Measured worst errors: analytic 1.51 %, ekf 1.32 %,
// ekf-aug 0.14 % (0.54 %, 0.65 %, 0.11 % before the in-session refinement, which moves even the
// true calibration by its resolution on few holds; 22 %, 53 %, 47 % before the static-hold
// re-anchoring of psi and the EKFs' least-squares warm start, engine_runner.h, ekf_seed.h). The
// bound is the 3 %.
TEST(EngineRunner, NoisyThesisWithTrueCalibrationWithinThreePercent) {
  const auto sim = testing::SimulateScenario("thesis", 5, /*ideal=*/false, 90.0);
  for (EngineKind kind : {EngineKind::kAnalytic, EngineKind::kEkf, EngineKind::kEkfAugmented}) {
    SCOPED_TRACE(EngineKindName(kind));
    EngineRunOptions ro;
    auto run = RunEngineOnRecording(sim.recording, sim.true_calibration, kind, ro);
    ASSERT_TRUE(run.ok()) << run.status().ToString();
    const double worst = WorstRelativeError(run->result, sim.truth);
    std::printf("%s: worst %.4f; %s; conv %d after %.1f\n", EngineKindName(kind), worst,
                run->summary.message.c_str(), run->result.converged,
                run->result.converged_after_s.value_or(-1));
    EXPECT_LT(worst, kThesisTrueCalibrationTolerance);
  }
}

// Slow and crane-like swings (scenarios.md slow: 0.1–0.5 Hz, peak 20 °/s; long_arm: 1.5–3 m,
// 0.08–0.3 Hz), full sensor model, true calibration, fixed seed 7. Before the warm start by
// motion time and the adapted q_jerk (ekf_seed.h) the augmented EKF ended 57 % and 84 % short
// (worst of the accuracy bench's 5 seeds); measured here 0.65 % and 0.33 % (0.89 % and
// 0.18 % before the in-session refinement) (worst of the three distances). Bounds: the
// issue's 2 % for slow, its 1 % for the others.
TEST(EngineRunner, AugmentedEkfOnSlowAndCraneLikeSwingsWithTrueCalibration) {
  for (auto [scenario, tolerance] : {std::pair{"slow", 0.02}, std::pair{"long_arm", 0.01}}) {
    SCOPED_TRACE(scenario);
    const auto sim = testing::SimulateScenario(scenario, 7, /*ideal=*/false, std::nullopt);
    auto run = RunEngineOnRecording(sim.recording, sim.true_calibration, EngineKind::kEkfAugmented,
                                    EngineRunOptions{});
    ASSERT_TRUE(run.ok()) << run.status().ToString();
    const double worst = WorstRelativeError(run->result, sim.truth);
    std::printf("%s: worst %.4f; %s\n", scenario, worst, run->summary.message.c_str());
    EXPECT_LT(worst, tolerance);
    EXPECT_TRUE(run->result.converged);
  }
}

// Sensors quieter than their ADC step read one code throughout the initial static period, so
// §5's R (its scatter) is ≈ 0 on those channels although the step's error, LSB²/12 per axis, is
// there as soon as the link moves (positioning-math.md §10). Thesis seed 24 without noise (ADC,
// filters and drifts kept): the augmented EKF ended −95 % / +100 % off before R took the step
// into account (engine_runner.cc QuantisationVariance). Bound: the 3 % for the thesis.
TEST(EngineRunner, AugmentedEkfWithSensorsQuieterThanTheAdcStep) {
  sim::ScenarioOptions options;
  options.name = "thesis";
  options.seed = 24;
  auto drawn = sim::BuildScenario(options);
  ASSERT_TRUE(drawn.ok()) << drawn.status().ToString();
  options.imperfections = drawn->imperfections;
  options.imperfections->noise = false;
  auto sim = sim::Simulate(options);
  ASSERT_TRUE(sim.ok()) << sim.status().ToString();
  auto run = RunEngineOnRecording(sim->recording, sim->true_calibration, EngineKind::kEkfAugmented,
                                  EngineRunOptions{});
  ASSERT_TRUE(run.ok()) << run.status().ToString();
  const double worst = WorstRelativeError(run->result, sim->truth);
  std::printf("worst %.4f; %s\n", worst, run->summary.message.c_str());
  EXPECT_LT(worst, kThesisTrueCalibrationTolerance);
}

// The calibration's uncertainty as the seed EKF's measurement noise away from the last hold
// (EngineRunOptions::calibration_noise): slow seed 7 with only the accelerometer biases
// perturbed (the true calibration otherwise), whose 104° move of 16 s before the third hold
// carries 0.2 m/s² of bias leak in s against a 0.03 m/s² centripetal signal. Measured: worst
// +5.0 % without, +2.0 % with. Bound: 3 %, the for the seed EKF (here on a harder
// scenario than the thesis it names); the run without must stay above it, or the case no longer
// shows what the noise is for.
TEST(EngineRunner, CalibrationNoiseKeepsTheSeedEkfThroughASlowMoveWithBiasedAccelerometers) {
  const auto sim = testing::SimulateScenario("slow", 7, /*ideal=*/false, std::nullopt);
  Calibration biased = sim.true_calibration;
  for (int k = 0; k < 2; ++k) {
    biased.accelerometers[k]->bias = sim.perturbed_calibration.accelerometers[k]->bias;
  }
  double worst[2] = {0.0, 0.0};
  for (const bool noise : {false, true}) {
    EngineRunOptions options;
    options.calibration_noise = noise;
    auto run = RunEngineOnRecording(sim.recording, biased, EngineKind::kEkf, options);
    ASSERT_TRUE(run.ok()) << run.status().ToString();
    worst[noise] = WorstRelativeError(run->result, sim.truth);
    std::printf("calibration noise %d: worst %.4f; %s\n", noise, worst[noise],
                run->summary.message.c_str());
  }
  EXPECT_LT(worst[1], 0.03);
  EXPECT_GT(worst[0], 0.03);
}

// Until its warm start, neither EKF moves its distances (EkfWarmStartOptions::
// hold_distances_until_ready). static_heavy seed 9 moves in short bursts: the first (≈ 2 s) is
// too short for the warm start, which comes in the next one (16.7 s); the run ends at 36 s,
// before the first calibration update (38.9 s), with the perturbed calibration. Measured: the
// augmented EKF, linearised at l = 0 through the first burst, collapsed there (|A1A2| −96 %,
// sd 0.03 %), its free psi absorbed the mismatch, and it ended +50 % off on |O A1|; held, 1.3 %.
// Bounds: 3 % (the seed's EKF target; the perturbed calibration is not yet refined) and 20 %.
TEST(EngineRunner, EkfDistancesWaitForTheWarmStartThroughAShortBurst) {
  const auto sim = testing::SimulateScenario("static_heavy", 9, /*ideal=*/false, 36.0);
  double worst[2] = {0.0, 0.0};
  for (const bool hold : {false, true}) {
    EngineRunOptions options;
    options.ekf_aug.warm_start.hold_distances_until_ready = hold;
    auto run = RunEngineOnRecording(sim.recording, sim.perturbed_calibration,
                                    EngineKind::kEkfAugmented, options);
    ASSERT_TRUE(run.ok()) << run.status().ToString();
    worst[hold] = WorstRelativeError(run->result, sim.truth);
    std::printf("ekf-aug, distances held until the warm start %d: worst %.4f; %s\n", hold,
                worst[hold], run->summary.message.c_str());
  }
  EXPECT_LT(worst[1], 0.03);
  EXPECT_GT(worst[0], 0.2);
}

// A recording that ends before the warm start: no EKF estimate, and the message says what the
// warm start needs (thesis seed 1 cut at 16 s: E = 17.5, under 10 s of motion). Before the
// distances waited for it, both EKFs reported l with the wrong sign, 27–35 % short.
TEST(EngineRunner, EkfWithoutWarmStartHasNoEstimate) {
  const auto sim = testing::SimulateScenario("thesis", 1, /*ideal=*/false, 16.0);
  for (EngineKind kind : {EngineKind::kEkf, EngineKind::kEkfAugmented}) {
    SCOPED_TRACE(EngineKindName(kind));
    auto run = RunEngineOnRecording(sim.recording, sim.true_calibration, kind, EngineRunOptions{});
    ASSERT_FALSE(run.ok());
    EXPECT_EQ(run.status().code(), StatusCode::kFailedPrecondition);
    EXPECT_NE(run.status().message().find("warm start needs E >= 20"), std::string::npos)
        << run.status().message();
  }
}

// The rls path gets the static holds' corrections too (its own gravity angle re-anchored at each
// hold, the pooled gyro offset residue, the accelerometers' static residue): tilted seed 7 with
// the perturbed calibration, full sensor model. Measured worst error 0.13 % with the in-session
// refinement, 0.52 % with the corrections alone (1.68 % before them;
// the accuracy bench's worst of 5 seeds went 6.99 → 1.50 % on tilted, 2.94 → 1.62 % on the
// thesis). Bound: the 1 % for tilted.
TEST(EngineRunner, RlsUsesTheHoldCorrectionsWithAPerturbedCalibration) {
  const auto sim = testing::SimulateScenario("tilted", 7, /*ideal=*/false, std::nullopt);
  auto run = RunEngineOnRecording(sim.recording, sim.perturbed_calibration, EngineKind::kRls,
                                  EngineRunOptions{});
  ASSERT_TRUE(run.ok()) << run.status().ToString();
  const double worst = WorstRelativeError(run->result, sim.truth);
  std::printf("rls tilted perturbed: worst %.4f; %s\n", worst, run->summary.message.c_str());
  EXPECT_LT(worst, 0.01);
  EXPECT_GT(run->summary.holds_used, 2);
}

// Ideal recording through the whole pipeline (conversion, streaming SG, delay, psi).
// analytic: the pairs use SG(omega)², whose droop at twice the swing frequency biases the
// geometry (measured 1.0e-5), so 1e-4. ekf-aug: exact up to the tiny R floor (measured
// 1.8e-9), so the brief's 1e-6. The seed EKF takes psi from the SG-smoothed gyro, whose
// droop leaves a residual that the floored R (1e-10) turns into a huge NIS: its slip test
// fires falsely on ideal data, so it runs here without slip detection.
constexpr double kIdealAnalyticTolerance = 1e-4;
constexpr double kIdealEkfAugTolerance = 1e-6;
constexpr double kIdealEkfTolerance = 1e-3;

void ExpectIdealThesisRecovered(std::initializer_list<std::pair<EngineKind, double>> cases) {
  const auto sim = testing::SimulateScenario("thesis", 11, /*ideal=*/true, 40.0);
  for (auto [kind, tolerance] : cases) {
    SCOPED_TRACE(EngineKindName(kind));
    EngineRunOptions options;
    options.detect_slips = kind != EngineKind::kEkf;
    auto run = RunEngineOnRecording(sim.recording, sim.true_calibration, kind, options);
    ASSERT_TRUE(run.ok()) << run.status().ToString();
    std::printf("%s: ideal worst %.3g; %s\n", EngineKindName(kind),
                WorstRelativeError(run->result, sim.truth), run->summary.message.c_str());
    EXPECT_LT(WorstRelativeError(run->result, sim.truth), tolerance);
    EXPECT_TRUE(run->result.converged);
    ASSERT_TRUE(run->result.converged_after_s.has_value());
    EXPECT_LT(*run->result.converged_after_s, 40.0);
    EXPECT_EQ(run->summary.state, ConvergenceState::kConverged);
  }
}

TEST(EngineRunner, IdealThesisRecoversTheGeometryAndConverges) {
  ExpectIdealThesisRecovered({{EngineKind::kAnalytic, kIdealAnalyticTolerance},
                              {EngineKind::kEkfAugmented, kIdealEkfAugTolerance}});
}

// The seed EKF on ideal data (without slip detection, see above): measured 2.4e-4 and converged
// once psi is re-anchored at the holds (it ended "converging" before).
TEST(EngineRunner, IdealThesisSeedEkfConverges) {
  ExpectIdealThesisRecovered({{EngineKind::kEkf, kIdealEkfTolerance}});
}

TEST(EngineRunner, ResultDoesNotDependOnBatching) {
  const auto sim = testing::SimulateScenario("thesis", 3, /*ideal=*/false, 20.0);
  ChannelSet ch = sim.recording.header.channels;
  auto run_batched = [&](size_t batch) {
    auto runner = EngineRunner::Create(sim.true_calibration, sim.recording.header.units, ch, 1e-3,
                                       EngineKind::kEkfAugmented);
    EXPECT_TRUE(runner.ok());
    const auto& s = sim.recording.samples;
    for (size_t i = 0; i < s.size(); i += batch) {
      EXPECT_TRUE((*runner)->PushSamples(&s[i], std::min(batch, s.size() - i)).ok());
    }
    return (*runner)->Finish();
  };
  auto a = run_batched(1), b = run_batched(977);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->result, b->result);  // bit-identical: estimates are taken by sample count
}

TEST(EngineRunner, WaitsForAStaticPeriod) {
  // Drop the initial static hold: the recording starts moving, so no anchor is found within
  // the motion (the scenario's holds are shorter than... the runner keeps waiting) or it
  // anchors at a later hold; either way a recording of pure motion must not claim alignment.
  auto sim = testing::SimulateScenario("thesis", 3, /*ideal=*/false, 20.0);
  std::vector<Sample> moving;
  for (const Sample& s : sim.recording.samples) {
    if (s.t_s > 5.0 && s.t_s < 7.0) moving.push_back(s);
  }
  sim.recording.samples = moving;
  auto run = RunEngineOnRecording(sim.recording, sim.true_calibration, EngineKind::kEkf);
  EXPECT_FALSE(run.ok());
}

}  // namespace
}  // namespace accelpos::positioning
