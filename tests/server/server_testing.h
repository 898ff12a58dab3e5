#pragma once
// Shared fixtures of the server tests: temporary database files and the simulated recordings
// they stream.
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "accelpos/v1/positioning.pb.h"
#include "core/common/calibration.h"
#include "core/common/recording.h"
#include "core/sim/simulator.h"

namespace accelpos::server_testing {

// A fresh database path under the system temp folder (one folder per process), removed first.
std::string TempDbPath(const std::string& name);

// The `thesis` scenario for (seed, duration), simulated once per process and kept.
const sim::SimulationOutput& CachedThesis(std::uint64_t seed, double duration_s);

// A gateway's SessionOpen for volts at 1 kHz with the rls engine, creating the sensor set;
// the calibration inline when given (else the server must have one stored), the server's
// default estimate rate when estimate_every is 0.
v1::GatewayMessage GatewayOpen(const std::string& sensor_set, const Calibration* calibration,
                               std::uint32_t estimate_every = 0);

// Batch `seq` holding samples [begin, begin + n) of `samples` (clipped at the end).
v1::GatewayMessage GatewayBatch(const std::vector<Sample>& samples, std::uint64_t seq,
                                std::size_t begin, std::size_t n);

v1::GatewayMessage GatewayClose();

}  // namespace accelpos::server_testing
