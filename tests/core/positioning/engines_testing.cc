#include "tests/core/positioning/engines_testing.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <utility>

#include <gtest/gtest.h>

namespace accelpos::positioning::testing {
namespace {
// Box–Muller on mt19937_64 (scenarios.md: not std::normal_distribution).
struct Gauss {
  std::mt19937_64 rng;
  double Next() {
    const double u1 = (static_cast<double>(rng() >> 11) + 0.5) * 0x1.0p-53;
    const double u2 = (static_cast<double>(rng() >> 11) + 0.5) * 0x1.0p-53;
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
  }
};
}  // namespace

ExactInputs MakeExactInputs(const ExactInputOptions& o) {
  sim::ScenarioOptions so;
  so.name = o.scenario;
  so.seed = o.seed;
  so.ideal = true;
  so.units = RawUnits::kSi;
  so.duration_s = o.duration_s;
  so.rate_hz = o.rate_hz;
  so.placements = o.placements;
  auto created = sim::Simulator::Create(so);
  EXPECT_TRUE(created.ok()) << created.status().ToString();
  ExactInputs out;
  if (!created.ok()) return out;
  sim::Simulator& sim = *created;
  out.truth = sim.truth();
  out.l_true = Vec2(out.truth["l"][0].get<double>(), out.truth["l"][1].get<double>());
  out.r_true = Vec2(out.truth["r"][0].get<double>(), out.truth["r"][1].get<double>());
  out.dt_s = 1.0 / o.rate_hz;
  Gauss noise{std::mt19937_64(o.noise_seed)};
  Sample raw;
  out.samples.reserve(sim.sample_count());
  while (sim.Next(&raw)) {
    const sim::MotionState m = sim.TrueMotion(raw.t_s);
    EngineSample s;
    s.t_s = raw.t_s;
    s.omega_rad_s = m.omega_rad_s;
    s.alpha_rad_s2 = m.alpha_rad_s2;
    s.omega_gyro_rad_s = m.omega_rad_s + o.sigma_gyro_rad_s * noise.Next();
    s.psi_rad = m.psi_rad;
    s.f1_in_a1 = sim.TrueSpecificForceInA1(0, m);
    s.f2_in_a1 = sim.TrueSpecificForceInA1(1, m);
    if (o.sigma_accel_mps2 > 0.0) {
      s.f1_in_a1 += o.sigma_accel_mps2 * Vec2(noise.Next(), noise.Next());
      s.f2_in_a1 += o.sigma_accel_mps2 * Vec2(noise.Next(), noise.Next());
    }
    s.is_static = m.omega_rad_s == 0.0 && m.alpha_rad_s2 == 0.0;
    out.samples.push_back(s);
  }
  return out;
}

Mat5 WhiteNoiseR(double sa, double sg) {
  // d = f2 − f1 and s = (f1 + f2)/2 of independent f1, f2: var(d) = 2σ², var(s) = σ²/2, and
  // cov(d, s) = (σ² − σ²)/2 = 0.
  Mat5 r = Mat5::Zero();
  r(0, 0) = r(1, 1) = 2.0 * sa * sa;
  r(2, 2) = r(3, 3) = 0.5 * sa * sa;
  r(4, 4) = sg * sg;
  return r;
}

sim::SimulationOutput SimulateScenario(const std::string& scenario, std::uint64_t seed, bool ideal,
                                       std::optional<double> duration_s) {
  sim::ScenarioOptions options;
  options.name = scenario;
  options.seed = seed;
  options.ideal = ideal;
  options.duration_s = duration_s;
  auto out = sim::Simulate(options);
  EXPECT_TRUE(out.ok()) << out.status().ToString();
  return out.ok() ? std::move(out).value() : sim::SimulationOutput{};
}

double WorstRelativeError(const PositioningResult& result, const nlohmann::json& truth) {
  double worst = 0.0;
  for (const auto& [key, estimate] :
       {std::pair{"distance_a1_a2_m", result.distance_a1_a2_m},
        std::pair{"distance_joint_a1_m", result.distance_joint_a1_m},
        std::pair{"distance_joint_a2_m", result.distance_joint_a2_m}}) {
    const double t = truth.at(key).get<double>();
    worst = std::max(worst, std::abs(estimate - t) / t);
  }
  return worst;
}

}  // namespace accelpos::positioning::testing
