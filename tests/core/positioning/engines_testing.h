#pragma once
// Engine inputs straight from the simulator's kinematics (no sensor, no smoother): the exact
// omega, alpha, psi and specific forces of positioning-math.md §1, optionally with white
// Gaussian noise of known standard deviations added (so R is known exactly).
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/eigen_types.h"
#include "core/common/positioning_result.h"
#include "core/positioning/engine_sample.h"
#include "core/sim/simulator.h"

namespace accelpos::positioning::testing {

struct ExactInputs {
  std::vector<EngineSample> samples;
  nlohmann::json truth;
  Vec2 l_true = Vec2::Zero();
  Vec2 r_true = Vec2::Zero();
  double dt_s = 0.0;
};

struct ExactInputOptions {
  std::string scenario = "thesis";
  std::uint64_t seed = 1;
  double duration_s = 40.0;
  double rate_hz = 1000.0;
  double sigma_accel_mps2 = 0.0;  // per axis, per accelerometer, white
  double sigma_gyro_rad_s = 0.0;  // on omega_gyro_rad_s only
  std::uint64_t noise_seed = 1;
  std::optional<std::vector<sim::AccelPlacement>> placements;
};

ExactInputs MakeExactInputs(const ExactInputOptions& options);

// A named scenario through the whole simulator (sensor model unless ideal); duration_s:
// nullopt draws it from the scenario's range (scenarios.md). A failure fails the test.
sim::SimulationOutput SimulateScenario(const std::string& scenario, std::uint64_t seed, bool ideal,
                                       std::optional<double> duration_s = std::nullopt);

// The largest relative error of |A1A2|, |O A1|, |O A2| against a simulator truth.json
// (positioning-math.md §12's accuracy measure).
double WorstRelativeError(const PositioningResult& result, const nlohmann::json& truth);

// The R of the white noise above, for the five EKF channels (d, s − g, gyro).
Mat5 WhiteNoiseR(double sigma_accel_mps2, double sigma_gyro_rad_s);

}  // namespace accelpos::positioning::testing
