#pragma once
// Shared helpers of the filter tests: simulator runs and truth look-ups.
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/calibration.h"
#include "core/sim/simulator.h"

namespace accelpos::filter::testing {

struct Hold {
  double t0_s = 0.0, t1_s = 0.0;
};

// The simulation of a named scenario (aborts the test on failure via ADD_FAILURE in the .cc).
sim::SimulationOutput RunScenario(const std::string& name, std::uint64_t seed, RawUnits units,
                                  std::optional<double> duration_s = std::nullopt);
// The ARMA(2,1) HF noise model of the filter tests: AR (0.5, −0.2), MA 0.3, σ² 1e-4 (rad/s)².
ArmaModel Arma21();
// truth.json motion segments of kind "hold".
std::vector<Hold> TrueHolds(const nlohmann::json& truth);

}  // namespace accelpos::filter::testing
