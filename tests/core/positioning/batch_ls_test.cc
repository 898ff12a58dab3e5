#include "core/positioning/batch_ls.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/sim/simulator.h"
#include "tests/core/positioning/engines_testing.h"

namespace accelpos::positioning {
namespace {

// Ideal data: the equations of §3 hold exactly; what remains is the smoother's and the
// central difference's discretisation (≈ 1e-5 relative at 1 kHz), so 1e-4 relative.
constexpr double kIdealRelativeTolerance = 1e-4;
// Datasheet noise with the TRUE calibration, 60 s of the thesis motion: the reported sigma of
// each distance is ≈ 1–2 mm (0.2–0.3 %); 0.5 % is about 2.5 sigma on the worst distance.
constexpr double kNoisyRelativeTolerance = 5e-3;

void ExpectDistancesNear(const PositioningResult& r, const nlohmann::json& truth,
                         double relative_tolerance) {
  for (const auto& [key, estimate] : {std::pair{"distance_a1_a2_m", r.distance_a1_a2_m},
                                      std::pair{"distance_joint_a1_m", r.distance_joint_a1_m},
                                      std::pair{"distance_joint_a2_m", r.distance_joint_a2_m}}) {
    const double t = truth[key].get<double>();
    EXPECT_NEAR(estimate, t, relative_tolerance * t) << key;
  }
}

TEST(BatchLs, RecoversTheGeometryOnIdealData) {
  for (const char* scenario : {"thesis", "short_arm", "tilted"}) {
    SCOPED_TRACE(scenario);
    const auto sim = testing::SimulateScenario(scenario, 11, /*ideal=*/true, 40.0);
    auto solved = SolveBatchLs(sim.recording, sim.true_calibration);
    ASSERT_TRUE(solved.ok()) << solved.status().ToString();
    ExpectDistancesNear(solved->result, sim.truth, kIdealRelativeTolerance);
    const Vec2 l_true(sim.truth["l"][0].get<double>(), sim.truth["l"][1].get<double>());
    EXPECT_LT((solved->result.l_in_a1 - l_true).norm(), kIdealRelativeTolerance * l_true.norm());
  }
}

TEST(BatchLs, NoisyThesisWithTrueCalibrationIsWithinHalfAPercent) {
  const auto sim = testing::SimulateScenario("thesis", 5, /*ideal=*/false, 60.0);
  auto solved = SolveBatchLs(sim.recording, sim.true_calibration);
  ASSERT_TRUE(solved.ok()) << solved.status().ToString();
  ExpectDistancesNear(solved->result, sim.truth, kNoisyRelativeTolerance);
  // The reported uncertainty is honest enough to be useful: non-zero and below 1 %.
  ASSERT_TRUE(solved->result.sigma.distance_a1_a2_m.has_value());
  EXPECT_GT(*solved->result.sigma.distance_a1_a2_m, 0.0);
  EXPECT_LT(*solved->result.sigma.distance_a1_a2_m, 0.01 * solved->result.distance_a1_a2_m);
  EXPECT_GT(solved->summary.excitation, 0.0);
}

TEST(BatchLs, RefusesRecordingsItCannotUse) {
  auto sim = testing::SimulateScenario("thesis", 1, /*ideal=*/true, 20.0);
  // No a2 column.
  Recording one = sim.recording;
  one.header.channels.accel[1] = false;
  auto missing = SolveBatchLs(one, sim.true_calibration);
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("a2"), std::string::npos) << missing.status().message();
  // Only the initial static hold: no excitation.
  Recording still = sim.recording;
  still.samples.resize(2000);
  auto quiet = SolveBatchLs(still, sim.true_calibration);
  ASSERT_FALSE(quiet.ok());
  EXPECT_EQ(quiet.status().code(), StatusCode::kFailedPrecondition);
  BatchLsOptions bad;
  bad.huber_k = 0.0;
  EXPECT_EQ(SolveBatchLs(sim.recording, sim.true_calibration, bad).status().code(),
            StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace accelpos::positioning
