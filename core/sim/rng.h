#pragma once
// The simulator's random numbers, independent of the standard library's distributions
// (scenarios.md: std::normal_distribution's output differs between implementations).
// The engine is std::mt19937_64, whose output sequence the C++ standard specifies; the
// uniform and Gaussian transforms below are ours, so a seed gives the same numbers with any
// conforming library. Header-only: the per-sample path inlines it.

#include <cmath>
#include <cstdint>
#include <random>

namespace accelpos::sim {

// SplitMix64 finaliser (Steele, Lea, Flood 2014): derives independent stream seeds from one
// user seed, so the motion, the noise and the perturbed calibration use separate streams and
// changing one (e.g. the accelerometer count) does not change the others.
inline std::uint64_t SplitMix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

// Stream tags for SimRng::ForStream.
enum class RngStream : std::uint64_t {
  kGeometry = 1,
  kSensors = 2,
  kMotion = 3,
  kNoise = 4,
  kPerturbation = 5,
};

class SimRng {
 public:
  explicit SimRng(std::uint64_t seed) : engine_(seed) {}
  static SimRng ForStream(std::uint64_t seed, RngStream stream) {
    return SimRng(SplitMix64(seed ^ SplitMix64(static_cast<std::uint64_t>(stream))));
  }

  std::uint64_t NextU64() { return engine_(); }

  // Uniform on [0, 1) with 53 random bits (the top bits of one 64-bit draw).
  double Uniform01() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform01(); }
  // Uniform integer in [lo, hi]; the modulo bias (< 2^-50 for small ranges) is irrelevant.
  int UniformInt(int lo, int hi) {
    const std::uint64_t span = static_cast<std::uint64_t>(hi - lo) + 1;
    return lo + static_cast<int>(engine_() % span);
  }
  // +1 or -1 with equal probability.
  double Sign() { return (engine_() >> 63) != 0 ? 1.0 : -1.0; }
  // Log-uniform on [lo, hi], lo > 0.
  double LogUniform(double lo, double hi) { return std::exp(Uniform(std::log(lo), std::log(hi))); }

  // Standard normal by Marsaglia's polar method (two variates per accepted pair; the spare
  // is kept). Acceptance probability pi/4.
  double Gaussian() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u, v, s;
    do {
      u = 2.0 * Uniform01() - 1.0;
      v = 2.0 * Uniform01() - 1.0;
      s = u * u + v * v;
    } while (s >= 1.0 || s == 0.0);
    const double m = std::sqrt(-2.0 * std::log(s) / s);
    spare_ = v * m;
    has_spare_ = true;
    return u * m;
  }

 private:
  std::mt19937_64 engine_;
  double spare_ = 0.0;
  bool has_spare_ = false;
};

}  // namespace accelpos::sim
