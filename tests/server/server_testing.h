#pragma once
// Shared fixtures of the server tests: temporary database files and the simulated recordings
// they stream.
#include <cstdint>
#include <string>

#include "core/sim/simulator.h"

namespace accelpos::server_testing {

// A fresh database path under the system temp folder (one folder per process), removed first.
std::string TempDbPath(const std::string& name);

// The `thesis` scenario for (seed, duration), simulated once per process and kept.
const sim::SimulationOutput& CachedThesis(std::uint64_t seed, double duration_s);

}  // namespace accelpos::server_testing
