#pragma once
// Shared helpers of the filter tests: simulator runs and truth look-ups.
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/sim/simulator.h"

namespace accelpos::filter::testing {

struct Hold {
  double t0_s = 0.0, t1_s = 0.0;
};

// The simulation of a named scenario (aborts the test on failure via ADD_FAILURE in the .cc).
sim::SimulationOutput RunScenario(const std::string& name, std::uint64_t seed, RawUnits units,
                                  std::optional<double> duration_s = std::nullopt);
// truth.json motion segments of kind "hold".
std::vector<Hold> TrueHolds(const nlohmann::json& truth);

}  // namespace accelpos::filter::testing
