#include "tests/core/filter/filter_testing.h"

#include <gtest/gtest.h>

namespace accelpos::filter::testing {

ArmaModel Arma21() {
  ArmaModel m;
  m.p = 2;
  m.q = 1;
  m.ar = {0.5, -0.2};
  m.ma = {0.3};
  m.sigma2 = 1e-4;
  return m;
}

sim::SimulationOutput RunScenario(const std::string& name, std::uint64_t seed, RawUnits units,
                                  std::optional<double> duration_s) {
  sim::ScenarioOptions o;
  o.name = name;
  o.seed = seed;
  o.units = units;
  o.duration_s = duration_s;
  auto out = sim::Simulate(o);
  if (!out.ok()) {
    ADD_FAILURE() << "Simulate(" << name << "): " << out.status().ToString();
    return {};
  }
  return std::move(out).value();
}

std::vector<Hold> TrueHolds(const nlohmann::json& truth) {
  std::vector<Hold> holds;
  for (const auto& s : truth.at("motion").at("segments")) {
    if (s.at("kind") == "hold") holds.push_back({s.at("t0_s"), s.at("t1_s")});
  }
  return holds;
}

}  // namespace accelpos::filter::testing
