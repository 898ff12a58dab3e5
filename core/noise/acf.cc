#include "core/noise/acf.h"

#include <cmath>

#include <fmt/core.h>

namespace accelpos::noise {

Result<std::vector<double>> Autocovariance(std::span<const double> x, int nlags, bool adjusted) {
  const size_t n = x.size();
  if (nlags < 0 || static_cast<size_t>(nlags) >= n) {
    return InvalidArgument(fmt::format("nlags must be in [0, {}), got {}", n, nlags));
  }
  long double s = 0;
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(x[i])) return InvalidArgument(fmt::format("sample {} is not finite", i));
    s += x[i];
  }
  const double mean = static_cast<double>(s / static_cast<long double>(n));
  std::vector<double> d(n);
  for (size_t i = 0; i < n; ++i) d[i] = x[i] - mean;
  std::vector<double> g(static_cast<size_t>(nlags) + 1);
  for (size_t k = 0; k <= static_cast<size_t>(nlags); ++k) {
    double acc = 0.0;
    for (size_t t = 0; t + k < n; ++t) acc += d[t] * d[t + k];
    g[k] = acc / static_cast<double>(adjusted ? n - k : n);
  }
  return g;
}

Result<std::vector<double>> Acf(std::span<const double> x, int nlags) {
  ACCELPOS_ASSIGN_OR_RETURN(std::vector<double> g, Autocovariance(x, nlags, false));
  if (!(g[0] > 0)) return InvalidArgument("acf: the series is constant");
  const double g0 = g[0];
  for (double& v : g) v /= g0;
  return g;
}

DurbinLevinsonResult DurbinLevinson(std::span<const double> gamma, int p) {
  DurbinLevinsonResult r;
  r.phi.assign(static_cast<size_t>(p), 0.0);
  r.pacf.assign(static_cast<size_t>(p), 0.0);
  std::vector<double> prev(static_cast<size_t>(p), 0.0);
  double v = gamma[0];
  for (int k = 1; k <= p; ++k) {
    double num = gamma[static_cast<size_t>(k)];
    for (int j = 1; j < k; ++j)
      num -= prev[static_cast<size_t>(j - 1)] * gamma[static_cast<size_t>(k - j)];
    const double kk = num / v;
    r.phi[static_cast<size_t>(k - 1)] = kk;
    for (int j = 1; j < k; ++j) {
      r.phi[static_cast<size_t>(j - 1)] =
          prev[static_cast<size_t>(j - 1)] - kk * prev[static_cast<size_t>(k - j - 1)];
    }
    r.pacf[static_cast<size_t>(k - 1)] = kk;
    if (!(std::abs(kk) < 1.0)) r.ok = false;
    v *= (1.0 - kk * kk);
    prev = r.phi;
  }
  r.sigma2 = v;
  return r;
}

Result<std::vector<double>> Pacf(std::span<const double> x, int nlags, PacfMethod method) {
  if (nlags < 1 || static_cast<size_t>(nlags) >= x.size() / 2) {
    return InvalidArgument(
        fmt::format("pacf: nlags must be in [1, {}), got {}", x.size() / 2, nlags));
  }
  ACCELPOS_ASSIGN_OR_RETURN(std::vector<double> g,
                            Autocovariance(x, nlags, method == PacfMethod::kYuleWalkerAdjusted));
  if (!(g[0] > 0)) return InvalidArgument("pacf: the series is constant");
  const DurbinLevinsonResult dl = DurbinLevinson(g, nlags);
  std::vector<double> out(static_cast<size_t>(nlags) + 1);
  out[0] = 1.0;
  for (int k = 1; k <= nlags; ++k)
    out[static_cast<size_t>(k)] = dl.pacf[static_cast<size_t>(k - 1)];
  return out;
}

}  // namespace accelpos::noise
