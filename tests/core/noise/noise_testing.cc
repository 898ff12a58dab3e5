#include "tests/core/noise/noise_testing.h"

#include <cmath>
#include <fstream>
#include <stdexcept>
#include <string>

namespace accelpos::noise::testing {

double GaussianSampler::Next() {
  if (has_spare_) {
    has_spare_ = false;
    return spare_;
  }
  // 53-bit uniforms in (0, 1]: the log never sees 0.
  const double u1 = (static_cast<double>(gen_() >> 11) + 1.0) * 0x1.0p-53;
  const double u2 = static_cast<double>(gen_() >> 11) * 0x1.0p-53;
  const double r = std::sqrt(-2.0 * std::log(u1));
  spare_ = r * std::sin(2.0 * M_PI * u2);
  has_spare_ = true;
  return r * std::cos(2.0 * M_PI * u2);
}

std::vector<double> WhiteNoise(size_t n, double sigma, uint64_t seed) {
  GaussianSampler g(seed);
  std::vector<double> x(n);
  for (double& v : x) v = sigma * g.Next();
  return x;
}

std::vector<double> SimulateArma(const ArmaModel& m, size_t n, uint64_t seed) {
  constexpr size_t kBurnIn = 1000;
  GaussianSampler g(seed);
  const double sigma = std::sqrt(m.sigma2);
  std::vector<double> x(n + kBurnIn, 0.0), e(n + kBurnIn, 0.0);
  for (size_t t = 0; t < x.size(); ++t) {
    e[t] = sigma * g.Next();
    double v = e[t];
    for (int i = 0; i < m.p; ++i) {
      if (t > static_cast<size_t>(i))
        v += m.ar[static_cast<size_t>(i)] * x[t - 1 - static_cast<size_t>(i)];
    }
    for (int j = 0; j < m.q; ++j) {
      if (t > static_cast<size_t>(j))
        v += m.ma[static_cast<size_t>(j)] * e[t - 1 - static_cast<size_t>(j)];
    }
    x[t] = v;
  }
  return {x.begin() + kBurnIn, x.end()};
}

const nlohmann::json& NoiseReference() {
  static const nlohmann::json j = [] {
    const std::string path = std::string(ACCELPOS_SOURCE_DIR) + "/tests/data/reference/noise.json";
    std::ifstream in(path);
    if (!in) throw std::runtime_error("cannot open " + path);
    return nlohmann::json::parse(in);
  }();
  return j;
}

std::vector<double> JsonVector(const nlohmann::json& j) { return j.get<std::vector<double>>(); }

}  // namespace accelpos::noise::testing
