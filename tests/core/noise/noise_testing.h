#pragma once
// Shared fixtures of the noise tests: a deterministic Gaussian sampler (Box–Muller on
// std::mt19937_64, independent of core/sim), an ARMA simulator and the reference JSON
// written by scripts/reference/noise_reference.py.

#include <cstdint>
#include <random>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/calibration.h"

namespace accelpos::noise::testing {

class GaussianSampler {
 public:
  explicit GaussianSampler(uint64_t seed) : gen_(seed) {}
  double Next();  // N(0, 1)

 private:
  std::mt19937_64 gen_;
  bool has_spare_ = false;
  double spare_ = 0.0;
};

std::vector<double> WhiteNoise(size_t n, double sigma, uint64_t seed);
// x_n = Σ a_i x_{n−i} + e_n + Σ b_j e_{n−j}, e ~ N(0, σ²), after a burn-in of 1000 samples.
std::vector<double> SimulateArma(const ArmaModel& model, size_t n, uint64_t seed);

// tests/data/reference/noise.json.
const nlohmann::json& NoiseReference();
std::vector<double> JsonVector(const nlohmann::json& j);

}  // namespace accelpos::noise::testing
