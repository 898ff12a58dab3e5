#include "core/noise/noise_analysis.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <Eigen/Core>

namespace accelpos::noise {

Status NoiseAnalysisOptions::Validate() const {
  if (!(sample_rate_hz > 0.0) || !std::isfinite(sample_rate_hz)) {
    return InvalidArgument(
        fmt::format("sample_rate_hz must be positive and finite, got {}", sample_rate_hz));
  }
  AllanOptions a = allan;
  a.tau0_s = 1.0 / sample_rate_hz;
  ACCELPOS_RETURN_IF_ERROR(a.Validate());
  ACCELPOS_RETURN_IF_ERROR(ieee.Validate());
  ACCELPOS_RETURN_IF_ERROR(peaks.Validate());
  if (stationarity_tests) ACCELPOS_RETURN_IF_ERROR(runs.Validate());
  if (arma && max_arma_samples < 2) {
    return InvalidArgument(
        fmt::format("max_arma_samples must be at least 2, got {}", max_arma_samples));
  }
  return Status::Ok();
}

int NoiseAnalysisWelchSegment(std::size_t n) {
  int nperseg = 256;
  while (nperseg * 2 <= static_cast<int>(n) / 8 && nperseg < (1 << 14)) nperseg *= 2;
  return nperseg;
}

Result<NoiseAnalysisResult> AnalyzeNoise(std::span<const double> rate,
                                         const NoiseAnalysisOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_RETURN_IF_ERROR(CheckRateSamples(rate));
  NoiseAnalysisResult r;
  r.samples = rate.size();
  long double sum = 0.0L;
  for (double v : rate) sum += v;
  r.mean = static_cast<double>(sum / static_cast<long double>(rate.size()));
  std::vector<double> x(rate.size());
  for (std::size_t i = 0; i < rate.size(); ++i) x[i] = rate[i] - r.mean;
  std::vector<std::string> failed;

  signal::WelchOptions wo;
  wo.sample_rate_hz = options.sample_rate_hz;
  wo.nperseg = r.welch_nperseg = NoiseAnalysisWelchSegment(x.size());
  const Eigen::Map<const Eigen::VectorXd> xv(x.data(), static_cast<Eigen::Index>(x.size()));
  auto psd = signal::Welch(xv, wo);
  if (psd.ok()) {
    auto peaks = signal::FindPeriodicComponents(*psd, options.peaks);
    if (peaks.ok()) {
      r.periodic = std::move(peaks).value();
    } else {
      r.periodic_status = peaks.status();
    }
  } else {
    r.periodic_status = psd.status();
  }
  if (!r.periodic_status.ok()) failed.push_back("periodic components");

  AllanOptions ao = options.allan;
  ao.tau0_s = 1.0 / options.sample_rate_hz;
  ACCELPOS_ASSIGN_OR_RETURN(r.allan, ComputeAllan(x, ao));
  IeeeNnlsOptions io = options.ieee;
  if (options.model_periodic_in_allan) {
    for (const auto& c : r.periodic.components) io.sinusoid_hz.push_back(c.frequency_hz);
  }
  auto ieee = FitIeeeNnls(r.allan, io);
  if (ieee.ok()) {
    r.ieee = std::move(ieee).value();
  } else {
    r.ieee_status = ieee.status();
    failed.push_back("IEEE coefficients");
  }

  if (options.stationarity_tests) {
    auto runs = StationarityRunsTest(x, options.runs);
    if (runs.ok()) {
      r.runs = std::move(runs).value();
    } else {
      r.runs_status = runs.status();
      failed.push_back("runs test");
    }
    auto jb = JarqueBera(x);
    if (jb.ok()) {
      r.normality = *jb;
    } else {
      r.normality_status = jb.status();
      failed.push_back("Jarque-Bera");
    }
  } else {
    r.runs_status = r.normality_status = FailedPrecondition("stationarity tests not requested");
  }

  if (options.arma) {
    r.arma_samples = std::min(x.size(), options.max_arma_samples);
    auto sel = SelectArmaOrder(std::span<const double>(x.data(), r.arma_samples),
                               SeedCandidateOrders(), InformationCriterion::kAic, options.arma_fit);
    if (sel.ok() && !sel->fits.empty()) {
      r.arma = std::move(sel).value();
    } else {
      r.arma_status =
          sel.ok() ? FailedPrecondition("no ARMA candidate could be fitted") : sel.status();
      failed.push_back("ARMA");
    }
  } else {
    r.arma_status = FailedPrecondition("ARMA identification not requested");
  }
  r.summary.complete = failed.empty();
  r.summary.message =
      failed.empty() ? fmt::format("{} samples analysed", r.samples)
                     : fmt::format("{} samples; failed: {}", r.samples, fmt::join(failed, ", "));
  return r;
}

}  // namespace accelpos::noise
