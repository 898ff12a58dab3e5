#pragma once
// Shared helpers for the simulator tests.

#include <cstdint>
#include <vector>

#include "core/common/recording.h"
#include "core/sim/simulator.h"

namespace accelpos::sim::testing {

// FNV-1a over the bytes of every present channel of every sample (NaN channels excluded).
std::uint64_t HashSamples(Simulator& sim);
std::uint64_t HashRecording(const Recording& recording);

// Collects a simulator's samples (tests only: short scenarios).
std::vector<Sample> Collect(Simulator& sim);

}  // namespace accelpos::sim::testing
