// The convergence history (core/session/estimate_history.h) and SolveWithMethod's use of it.
#include "core/session/estimate_history.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>

#include "core/session/solve_methods.h"
#include "core/sim/simulator.h"

namespace accelpos::session {
namespace {

using positioning::ConvergenceState;
using positioning::EngineKind;

EstimateEvent Event(EngineKind engine, double t_s, ConvergenceState state) {
  EstimateEvent e;
  e.engine = engine;
  e.t_s = t_s;
  e.state = state;
  e.estimate.l_in_a1 = Vec2(0.3, 0.1);
  e.estimate.r_in_a1 = Vec2(0.1, 0.2);
  return e;
}

TEST(EstimateHistory, ThinsByDataTimeKeepsStateChangesAndTheLastEstimate) {
  EstimateHistory h(EstimateHistoryOptions{1.0});
  // rls every 0.25 s from 0 to 3.5 s, converging -> converged at 1.5 s; ekf-aug interleaved.
  for (int i = 0; i <= 14; ++i) {
    const double t = 0.25 * i;
    h.OnEstimate(Event(EngineKind::kRls, t,
                       t < 1.5 ? ConvergenceState::kConverging : ConvergenceState::kConverged));
    if (i % 2 == 0)
      h.OnEstimate(Event(EngineKind::kEkfAugmented, t, ConvergenceState::kConverging));
  }
  ConvergenceEvent c;
  c.engine = EngineKind::kRls;
  c.t_s = 1.4;
  c.from = ConvergenceState::kConverging;
  c.to = ConvergenceState::kConverged;
  h.OnConvergence(c);
  h.Finish();
  std::map<EngineKind, std::vector<double>> times;
  for (const auto& e : h.estimates()) times[e.engine].push_back(e.t_s);
  // rls: 0, 1 (period), 1.5 (state change), 2.5, 3.5 (period from 1.5); the last (3.5) is on
  // the grid already, so Finish adds nothing.
  EXPECT_EQ(times[EngineKind::kRls], (std::vector<double>{0.0, 1.0, 1.5, 2.5, 3.5}));
  // ekf-aug every 0.5 s from 0 to 3.5: 0, 1, 2, 3, and its last one, 3.5, from Finish.
  EXPECT_EQ(times[EngineKind::kEkfAugmented], (std::vector<double>{0.0, 1.0, 2.0, 3.0, 3.5}));
  ASSERT_EQ(h.changes().size(), 1u);
  EXPECT_EQ(h.changes()[0].to, ConvergenceState::kConverged);
  EXPECT_FALSE(EstimateHistoryOptions{0.0}.Validate().ok());
  EXPECT_FALSE(EstimateHistoryOptions{std::nan("")}.Validate().ok());
}

TEST(EstimateHistory, ResultOfEstimateIsTheFormatsShape) {
  EstimateEvent e = Event(EngineKind::kEkfAugmented, 12.5, ConvergenceState::kConverged);
  e.distances.sigma_a1_a2 = 0.002;
  const PositioningResult r = ResultOfEstimate(e);
  EXPECT_EQ(r.method, "ekf-aug");
  EXPECT_TRUE(r.converged);
  // joint = l/2 − r (positioning_result.h): (0.05, −0.15).
  constexpr double kExact = 1e-15;
  EXPECT_NEAR(r.joint_in_a1.x(), 0.05, kExact);
  EXPECT_NEAR(r.joint_in_a1.y(), -0.15, kExact);
  EXPECT_NEAR(r.distance_a1_a2_m, std::hypot(0.3, 0.1), kExact);
  EXPECT_EQ(r.sigma.distance_a1_a2_m, 0.002);
  EXPECT_EQ(r.extra.at("t_s").get<double>(), 12.5);
  EXPECT_EQ(r.extra.at("state").get<std::string>(), "converged");
}

// A streaming engine's history through SolveWithMethod ends on the final result and holds
// the convergence changes; a batch engine has none.
TEST(EstimateHistory, SolveWithMethodKeepsTheStreamingEnginesHistory) {
  sim::ScenarioOptions so;
  so.name = "thesis";
  so.seed = 11;
  so.duration_s = 40.0;
  auto sim = sim::Simulate(so);
  ASSERT_TRUE(sim.ok()) << sim.status().ToString();
  SolveMethodOptions options;
  options.history_every_s = 2.0;
  auto rls = SolveWithMethod(sim->recording, sim->true_calibration, "rls", options);
  ASSERT_TRUE(rls.ok()) << rls.status().ToString();
  ASSERT_FALSE(rls->history.empty());
  EXPECT_FALSE(rls->convergence.empty());
  // Thinned: at most one per 2 s of data plus the state changes and the last one.
  EXPECT_LE(rls->history.size(), 40 / 2 + rls->convergence.size() + 2);
  for (std::size_t i = 1; i < rls->history.size(); ++i) {
    EXPECT_GT(rls->history[i].t_s, rls->history[i - 1].t_s);
  }
  // The last estimate is the engine's final one.
  const PositioningResult last = ResultOfEstimate(rls->history.back());
  constexpr double kSameEstimate = 1e-12;  // the same numbers through DeriveFromLR
  EXPECT_NEAR(last.distance_a1_a2_m, rls->result.distance_a1_a2_m, kSameEstimate);
  auto none = SolveWithMethod(sim->recording, sim->true_calibration, "rls", {});
  ASSERT_TRUE(none.ok());
  EXPECT_TRUE(none->history.empty());
  EXPECT_EQ(none->result, rls->result);  // the sink does not change the run
  auto batch = SolveWithMethod(sim->recording, sim->true_calibration, "batch-ls", options);
  ASSERT_TRUE(batch.ok()) << batch.status().ToString();
  EXPECT_TRUE(batch->history.empty());
  options.history_every_s = -1.0;
  EXPECT_FALSE(SolveWithMethod(sim->recording, sim->true_calibration, "rls", options).ok());
}

}  // namespace
}  // namespace accelpos::session
