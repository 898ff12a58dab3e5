#include "core/noise/runs.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <fmt/core.h>

#include "core/noise/chi2.h"

namespace accelpos::noise {
namespace {

Status CheckSignificance(double a) {
  if (!(a > 0.0 && a < 1.0)) {
    return InvalidArgument(fmt::format("significance must be in (0, 1), got {}", a));
  }
  return Status::Ok();
}

// numpy.median: mean of the two middle values for even n.
double Median(std::span<const double> x) {
  std::vector<double> v(x.begin(), x.end());
  const size_t h = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(h), v.end());
  const double upper = v[h];
  if (v.size() % 2 == 1) return upper;
  const double lower = *std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(h));
  return 0.5 * (lower + upper);
}

}  // namespace

Status RunsTestOptions::Validate() const {
  if (cutoff == RunsCutoff::kValue && !std::isfinite(cutoff_value)) {
    return InvalidArgument("cutoff_value must be finite");
  }
  return CheckSignificance(significance);
}

Status StationarityOptions::Validate() const {
  if (group_size < 1)
    return InvalidArgument(fmt::format("group_size must be ≥ 1, got {}", group_size));
  return CheckSignificance(significance);
}

Result<RunsTestResult> RunsTest(std::span<const double> x, const RunsTestOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (x.size() < 2)
    return InvalidArgument(fmt::format("runs test: need ≥ 2 values, got {}", x.size()));
  for (size_t i = 0; i < x.size(); ++i) {
    if (!std::isfinite(x[i]))
      return InvalidArgument(fmt::format("runs test: value {} is not finite", i));
  }
  RunsTestResult r;
  r.n = static_cast<int64_t>(x.size());
  switch (options.cutoff) {
    case RunsCutoff::kMedian:
      r.cutoff = Median(x);
      break;
    case RunsCutoff::kMean: {
      long double s = 0;
      for (double v : x) s += v;
      r.cutoff = static_cast<double>(s / static_cast<long double>(x.size()));
      break;
    }
    case RunsCutoff::kValue:
      r.cutoff = options.cutoff_value;
      break;
  }
  bool prev = false;
  for (size_t i = 0; i < x.size(); ++i) {
    const bool plus = x[i] >= r.cutoff;
    r.n_plus += plus ? 1 : 0;
    if (i == 0 || plus != prev) ++r.runs;
    prev = plus;
  }
  r.n_minus = r.n - r.n_plus;
  if (r.n_plus == 0 || r.n_minus == 0) {
    return FailedPrecondition(
        fmt::format("runs test: all {} values on one side of the cutoff {}", r.n, r.cutoff));
  }
  const double n = static_cast<double>(r.n);
  const double npn = static_cast<double>(r.n_plus) * static_cast<double>(r.n_minus);
  r.mu_r = 2.0 * npn / n + 1.0;
  r.sigma_r = std::sqrt(2.0 * npn * (2.0 * npn - n) / (n * n) / (n - 1.0));
  double d = static_cast<double>(r.runs) - r.mu_r;
  if (options.correction && r.n < 50) {
    // statsmodels 0.13 Runs.runs_test, verbatim branch structure.
    if (d > 0.5)
      d -= 0.5;
    else if (d < 0.5)
      d += 0.5;
    else
      d = 0.0;
  }
  r.kappa = d / r.sigma_r;
  r.p_value = 2.0 * NormalSf(std::abs(r.kappa));
  const double z = NormalQuantile(1.0 - 0.5 * options.significance);
  r.lower_bound = r.mu_r - z * r.sigma_r;
  r.upper_bound = r.mu_r + z * r.sigma_r;
  r.accepted = std::abs(r.kappa) <= z;
  r.message = fmt::format("r = {} runs, mu = {:.4g}, sigma = {:.4g}, kappa = {:.4g}, p = {:.4g}",
                          r.runs, r.mu_r, r.sigma_r, r.kappa, r.p_value);
  return r;
}

Result<StationarityResult> StationarityRunsTest(std::span<const double> x,
                                                const StationarityOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  const size_t g = static_cast<size_t>(options.group_size);
  const size_t groups = x.size() / g;
  if (groups < 2) {
    return InvalidArgument(
        fmt::format("stationarity: {} samples make fewer than 2 groups of {}", x.size(), g));
  }
  StationarityResult out;
  out.group_rms.resize(groups);
  for (size_t k = 0; k < groups; ++k) {
    double s = 0.0;
    for (size_t i = k * g; i < (k + 1) * g; ++i) {
      if (!std::isfinite(x[i])) return InvalidArgument(fmt::format("sample {} is not finite", i));
      s += x[i] * x[i];
    }
    out.group_rms[k] = std::sqrt(s / static_cast<double>(g));
  }
  RunsTestOptions ro;
  ro.cutoff = RunsCutoff::kMedian;
  ro.correction = false;
  ro.significance = options.significance;
  ACCELPOS_ASSIGN_OR_RETURN(out.runs, RunsTest(out.group_rms, ro));
  return out;
}

}  // namespace accelpos::noise
