#include "core/noise/normality.h"

#include <algorithm>
#include <cmath>

#include <fmt/core.h>

#include "core/noise/chi2.h"

namespace accelpos::noise {
namespace {
Status CheckFinite(std::span<const double> x, size_t min_n) {
  if (x.size() < min_n)
    return InvalidArgument(fmt::format("need ≥ {} values, got {}", min_n, x.size()));
  for (size_t i = 0; i < x.size(); ++i) {
    if (!std::isfinite(x[i])) return InvalidArgument(fmt::format("value {} is not finite", i));
  }
  return Status::Ok();
}
}  // namespace

Result<JarqueBeraResult> JarqueBera(std::span<const double> x) {
  ACCELPOS_RETURN_IF_ERROR(CheckFinite(x, 3));
  const double n = static_cast<double>(x.size());
  long double s = 0;
  for (double v : x) s += v;
  const double mean = static_cast<double>(s / static_cast<long double>(x.size()));
  double m2 = 0, m3 = 0, m4 = 0;
  for (double v : x) {
    const double d = v - mean, d2 = d * d;
    m2 += d2;
    m3 += d2 * d;
    m4 += d2 * d2;
  }
  m2 /= n;
  m3 /= n;
  m4 /= n;
  if (!(m2 > 0)) return InvalidArgument("Jarque-Bera: the values are constant");
  JarqueBeraResult r;
  r.skewness = m3 / std::pow(m2, 1.5);
  r.kurtosis = m4 / (m2 * m2);
  r.statistic =
      n / 6.0 * (r.skewness * r.skewness + 0.25 * (r.kurtosis - 3.0) * (r.kurtosis - 3.0));
  r.p_value = Chi2Sf(r.statistic, 2.0);
  return r;
}

Result<NormalProbabilityPlot> NormalProbabilityPlotData(std::span<const double> x,
                                                        PlottingPositions positions) {
  ACCELPOS_RETURN_IF_ERROR(CheckFinite(x, 2));
  NormalProbabilityPlot plot;
  plot.sorted.assign(x.begin(), x.end());
  std::sort(plot.sorted.begin(), plot.sorted.end());
  const size_t n = plot.sorted.size();
  const double nd = static_cast<double>(n);
  plot.theoretical.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const double rank = static_cast<double>(i + 1);
    double p;
    if (positions == PlottingPositions::kBlom) {
      p = (rank - 0.375) / (nd + 0.25);
    } else {
      const double last = std::pow(0.5, 1.0 / nd);
      p = i == 0 ? 1.0 - last : (i + 1 == n ? last : (rank - 0.3175) / (nd + 0.365));
    }
    plot.theoretical[i] = NormalQuantile(p);
  }
  double mx = 0, my = 0;
  for (size_t i = 0; i < n; ++i) {
    mx += plot.theoretical[i];
    my += plot.sorted[i];
  }
  mx /= nd;
  my /= nd;
  double sxx = 0, sxy = 0, syy = 0;
  for (size_t i = 0; i < n; ++i) {
    const double dx = plot.theoretical[i] - mx, dy = plot.sorted[i] - my;
    sxx += dx * dx;
    sxy += dx * dy;
    syy += dy * dy;
  }
  plot.slope = sxy / sxx;
  plot.intercept = my - plot.slope * mx;
  plot.correlation = syy > 0 ? sxy / std::sqrt(sxx * syy) : 0.0;
  return plot;
}

}  // namespace accelpos::noise
