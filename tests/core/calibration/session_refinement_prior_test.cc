// The prior-dominated case of in-session refinement (positioning-math.md §11): few holds over
// a small range of angles cannot separate bias from sensitivity, so the posterior must stay
// at the prior, with its width, and the report must say so per parameter. Uses only the
// public header (session_refinement.h).
#include <cmath>
#include <cstddef>
#include <string>

#include <gtest/gtest.h>

#include "core/calibration/holds.h"
#include "core/calibration/session_refinement.h"
#include "core/sim/simulator.h"

namespace accelpos::calibration {
namespace {

const RefinedParameter* FindParameter(const SessionRefinementResult& r, const std::string& name) {
  for (const auto& p : r.parameters) {
    if (p.name == name) return &p;
  }
  return nullptr;
}

struct FirstHolds {
  sim::SimulationOutput sim;
  SessionRefinementInput input;
};

// The first `count` holds of a noisy thesis recording (seed 6), without gyro steps.
FirstHolds TakeFirstHolds(std::size_t count) {
  sim::ScenarioOptions o;
  o.name = "thesis";
  o.seed = 6;
  auto out = sim::Simulate(o);
  EXPECT_TRUE(out.ok()) << out.status().ToString();
  FirstHolds t{std::move(out).value(), {}};
  auto found = FindHolds(t.sim.recording.samples, t.sim.recording.header.channels, HoldOptions{});
  EXPECT_TRUE(found.ok());
  EXPECT_GE(found->size(), count);
  t.input.holds.assign(found->begin(), found->begin() + static_cast<std::ptrdiff_t>(count));
  return t;
}

// What the flag promises, for every flagged parameter: the definition (posterior σ >
// prior_dominated_ratio · prior σ) and that the estimate has not left the prior. A parameter
// the data barely inform moves by ≲ (σ_post/σ_prior)·σ_prior from its prior; 3 prior widths
// would be a run along a weak direction. Returns the number flagged.
int CheckPriorDominated(const SessionRefinementResult& r, const SessionRefinementOptions& o) {
  constexpr double kMaxPriorWidths = 3.0;
  int flagged = 0;
  for (const RefinedParameter& p : r.parameters) {
    if (!p.prior_dominated) continue;
    ++flagged;
    EXPECT_GT(p.posterior_sigma, o.prior_dominated_ratio * p.prior_sigma) << p.name;
    EXPECT_LE(std::abs(p.change()), kMaxPriorWidths * p.prior_sigma) << p.name;
  }
  // No steps: the gyro scale has no data at all and stays exactly at the prior.
  const RefinedParameter* s = FindParameter(r, "gyro.sensitivity_per_rad_s");
  EXPECT_NE(s, nullptr);
  if (s != nullptr) {
    EXPECT_TRUE(s->prior_dominated);
    EXPECT_NEAR(s->refined, s->prior, 1e-9 * std::abs(s->prior));
    EXPECT_NEAR(s->posterior_sigma, s->prior_sigma, 1e-9 * s->prior_sigma);
  }
  // The report carries the flag per parameter.
  EXPECT_NE(r.ReportJson().dump().find("\"prior_dominated\":true"), std::string::npos);
  return flagged;
}

TEST(SessionRefinementPrior, TwoHoldsSolvedAnywayStayAtThePrior) {
  // accept_weak: the posterior is returned even below min_holds; two gravity directions
  // cannot separate bias from sensitivity, so the sensitivities stay at their prior.
  const FirstHolds t = TakeFirstHolds(2);
  SessionRefinementOptions options;
  options.adc_lsb = 20.0 / 16384.0;
  options.accept_weak = true;
  auto r = RefineSession(t.input, t.sim.perturbed_calibration, options);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->summary.holds, 2);
  EXPECT_FALSE(r->summary.warnings.empty());
  for (const char* name :
       {"a1.sensitivity_xx", "a1.sensitivity_yy", "a2.sensitivity_xx", "a2.sensitivity_yy"}) {
    const RefinedParameter* p = FindParameter(*r, name);
    ASSERT_NE(p, nullptr) << name;
    EXPECT_TRUE(p->prior_dominated) << name << " " << p->posterior_sigma << " " << p->prior_sigma;
  }
  EXPECT_GE(CheckPriorDominated(*r, options), 4);  // the three above and the gyro scale
}

TEST(SessionRefinementPrior, ThreeHoldsFlagWhatTheyCannotDetermine) {
  const FirstHolds t = TakeFirstHolds(3);
  SessionRefinementOptions options;
  options.adc_lsb = 20.0 / 16384.0;
  auto r = RefineSession(t.input, t.sim.perturbed_calibration, options);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->summary.holds, 3);
  // Below §11's "≥ 5 holds over > 90°": a warning whatever the spread of the three.
  EXPECT_FALSE(r->summary.warnings.empty());
  if (r->summary.hold_angle_spread_rad < options.min_spread_rad) {
    // Below min_spread (30°): solved and reported, but the prior is returned unchanged.
    EXPECT_FALSE(r->summary.accepted);
    EXPECT_EQ(r->calibration, t.sim.perturbed_calibration);
  } else {
    EXPECT_TRUE(r->summary.accepted);
  }
  EXPECT_GE(CheckPriorDominated(*r, options), 1);
}

}  // namespace
}  // namespace accelpos::calibration
