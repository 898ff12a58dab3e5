#include "core/noise/allan.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include <fmt/core.h>

#include "core/noise/chi2.h"

namespace accelpos::noise {

const char* PowerLawNoiseName(PowerLawNoise type) {
  switch (type) {
    case PowerLawNoise::kWhitePm:
      return "white_pm";
    case PowerLawNoise::kFlickerPm:
      return "flicker_pm";
    case PowerLawNoise::kWhiteFm:
      return "white_fm";
    case PowerLawNoise::kFlickerFm:
      return "flicker_fm";
    case PowerLawNoise::kRandomWalkFm:
      return "random_walk_fm";
  }
  return "unknown";
}

Status AllanOptions::Validate() const {
  if (!(tau0_s > 0.0) || !std::isfinite(tau0_s)) {
    return InvalidArgument(fmt::format("tau0_s must be positive and finite, got {}", tau0_s));
  }
  if (grid == TauGrid::kLogSpaced && (points_per_decade < 1 || points_per_decade > 1000)) {
    return InvalidArgument(
        fmt::format("points_per_decade must be in [1, 1000], got {}", points_per_decade));
  }
  if (!(confidence > 0.0 && confidence < 1.0)) {
    return InvalidArgument(fmt::format("confidence must be in (0, 1), got {}", confidence));
  }
  return Status::Ok();
}

Status CheckRateSamples(std::span<const double> rate) {
  if (rate.size() < 3) {
    return InvalidArgument(fmt::format("rate: need at least 3 samples, got {}", rate.size()));
  }
  for (size_t i = 0; i < rate.size(); ++i) {
    if (!std::isfinite(rate[i])) {
      return InvalidArgument(fmt::format(
          "rate sample {} is {} (gaps must be filled or the series split before Allan analysis)", i,
          rate[i]));
    }
  }
  return Status::Ok();
}

Result<CumulativeRate> BuildCumulativeRate(std::span<const double> rate) {
  ACCELPOS_RETURN_IF_ERROR(CheckRateSamples(rate));
  long double sum = 0.0L;
  for (double w : rate) sum += w;
  CumulativeRate c;
  const long double mean = sum / static_cast<long double>(rate.size());
  c.mean = static_cast<double>(mean);
  c.theta.resize(rate.size() + 1);
  long double acc = 0.0L;
  c.theta[0] = 0.0;
  for (size_t i = 0; i < rate.size(); ++i) {
    acc += static_cast<long double>(rate[i]) - mean;
    c.theta[i + 1] = static_cast<double>(acc);
  }
  return c;
}

namespace {

// Σ_{k<count} (t[k+2m] − 2t[k+m] + t[k])², four independent accumulators (ILP; a sum of
// positive terms is well conditioned: relative error ~ sqrt(count)·eps).
double SumSquaredSecondDifferences(const double* t, int64_t m, int64_t count) {
  const double* t1 = t + m;
  const double* t2 = t + 2 * m;
  double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
  int64_t k = 0;
  for (; k + 4 <= count; k += 4) {
    const double d0 = t2[k] - 2.0 * t1[k] + t[k];
    const double d1 = t2[k + 1] - 2.0 * t1[k + 1] + t[k + 1];
    const double d2 = t2[k + 2] - 2.0 * t1[k + 2] + t[k + 2];
    const double d3 = t2[k + 3] - 2.0 * t1[k + 3] + t[k + 3];
    s0 += d0 * d0;
    s1 += d1 * d1;
    s2 += d2 * d2;
    s3 += d3 * d3;
  }
  for (; k < count; ++k) {
    const double d = t2[k] - 2.0 * t1[k] + t[k];
    s0 += d * d;
  }
  return (s0 + s1) + (s2 + s3);
}

// Block of k per pass and the largest m sharing it: a block touches theta[k0, k0 + B + 2m),
// ≤ 8192 + 2·16384 doubles = 320 KB, which stays in L2 while every small m sweeps it.
constexpr int64_t kBlock = 8192;
constexpr int64_t kCacheBlockedMaxM = 16384;

}  // namespace

double OverlappingAvar(const CumulativeRate& c, int64_t m) {
  const int64_t n = c.n();
  const int64_t count = n - 2 * m + 1;
  if (m < 1 || count < 1) return std::numeric_limits<double>::quiet_NaN();
  const double md = static_cast<double>(m);
  return SumSquaredSecondDifferences(c.theta.data(), m, count) /
         (2.0 * md * md * static_cast<double>(count));
}

void OverlappingAvarMany(const CumulativeRate& c, std::span<const int64_t> ms,
                         std::span<double> avar) {
  const int64_t n = c.n();
  const double* t = c.theta.data();
  std::vector<size_t> small;  // indices into ms blocked together
  for (size_t i = 0; i < ms.size(); ++i) {
    const int64_t m = ms[i];
    if (m < 1 || n - 2 * m + 1 < 1) {
      avar[i] = std::numeric_limits<double>::quiet_NaN();
    } else if (m <= kCacheBlockedMaxM) {
      small.push_back(i);
    } else {
      avar[i] = OverlappingAvar(c, m);
    }
  }
  if (small.empty()) return;
  std::vector<double> sums(small.size(), 0.0);
  for (int64_t k0 = 0; k0 < n; k0 += kBlock) {
    for (size_t j = 0; j < small.size(); ++j) {
      const int64_t m = ms[small[j]];
      const int64_t count = n - 2 * m + 1;
      if (k0 >= count) continue;
      sums[j] += SumSquaredSecondDifferences(t + k0, m, std::min(kBlock, count - k0));
    }
  }
  for (size_t j = 0; j < small.size(); ++j) {
    const int64_t m = ms[small[j]];
    const double md = static_cast<double>(m);
    avar[small[j]] = sums[j] / (2.0 * md * md * static_cast<double>(n - 2 * m + 1));
  }
}

double NonOverlappingAvar(const CumulativeRate& c, int64_t m) {
  const int64_t k_clusters = m >= 1 ? c.n() / m : 0;
  if (k_clusters < 2) return std::numeric_limits<double>::quiet_NaN();
  double s = 0.0;
  for (int64_t j = 0; j + 1 < k_clusters; ++j) {
    const double d = c.theta[(j + 2) * m] - 2.0 * c.theta[(j + 1) * m] + c.theta[j * m];
    s += d * d;
  }
  const double md = static_cast<double>(m);
  return s / (2.0 * md * md * static_cast<double>(k_clusters - 1));
}

std::vector<int64_t> OctaveClusterSizes(int64_t max_m) {
  std::vector<int64_t> ms;
  for (int64_t m = 1; m <= max_m; m *= 2) ms.push_back(m);
  return ms;
}

std::vector<int64_t> LogSpacedClusterSizes(int64_t max_m, int points_per_decade) {
  std::vector<int64_t> ms;
  if (max_m < 1 || points_per_decade < 1) return ms;
  const double decades = std::log10(static_cast<double>(max_m));
  const int n_points = static_cast<int>(std::floor(decades * points_per_decade + 1e-9)) + 1;
  for (int i = 0; i < n_points; ++i) {
    const auto m = static_cast<int64_t>(
        std::llround(std::pow(10.0, static_cast<double>(i) / points_per_decade)));
    if (m <= max_m && (ms.empty() || m > ms.back())) ms.push_back(m);
  }
  return ms;
}

double OverlappingAvarEdf(int64_t n_phase, int64_t m_int, PowerLawNoise noise) {
  // NIST SP 1065 (W. J. Riley, 2008), §5.2.5, Table 5: simple approximations.
  const double n = static_cast<double>(n_phase), m = static_cast<double>(m_int);
  switch (noise) {
    case PowerLawNoise::kWhitePm:
      return (n + 1.0) * (n - 2.0 * m) / (2.0 * (n - m));
    case PowerLawNoise::kFlickerPm:
      return std::exp(
          std::sqrt(std::log((n - 1.0) / (2.0 * m)) * std::log((2.0 * m + 1.0) * (n - 1.0) / 4.0)));
    case PowerLawNoise::kWhiteFm:
      return (3.0 * (n - 1.0) / (2.0 * m) - 2.0 * (n - 2.0) / n) * (4.0 * m * m) /
             (4.0 * m * m + 5.0);
    case PowerLawNoise::kFlickerFm:
      // m = 1: 2(N−2)²/(2.3N−4.9) (SP 1065 Table 5; without the square it is < 1).
      return m_int == 1 ? 2.0 * (n - 2.0) * (n - 2.0) / (2.3 * n - 4.9)
                        : 5.0 * n * n / (4.0 * m * (n + 3.0 * m));
    case PowerLawNoise::kRandomWalkFm:
      return (n - 2.0) / m * ((n - 1.0) * (n - 1.0) - 3.0 * m * (n - 1.0) + 4.0 * m * m) /
             ((n - 3.0) * (n - 3.0));
  }
  return 1.0;
}

PowerLawNoise NoiseFromAdevSlope(double slope) {
  if (slope < -0.75) return PowerLawNoise::kWhitePm;
  if (slope < -0.25) return PowerLawNoise::kWhiteFm;
  if (slope < 0.25) return PowerLawNoise::kFlickerFm;
  return PowerLawNoise::kRandomWalkFm;
}

std::vector<double> LocalAdevSlopes(const std::vector<AllanPoint>& points,
                                    double half_width_decades) {
  const size_t n = points.size();
  std::vector<double> slopes(n, 0.0);
  if (n < 2) return slopes;
  std::vector<double> lx(n), ly(n);
  for (size_t i = 0; i < n; ++i) {
    lx[i] = std::log10(points[i].tau_s);
    ly[i] = std::log10(std::max(points[i].adev, 1e-300));
  }
  for (size_t i = 0; i < n; ++i) {
    size_t lo = i, hi = i;
    while (lo > 0 && (lx[i] - lx[lo - 1] <= half_width_decades || i - lo < 1)) --lo;
    while (hi + 1 < n && (lx[hi + 1] - lx[i] <= half_width_decades || hi - i < 1)) ++hi;
    double sx = 0, sy = 0, sxx = 0, sxy = 0;
    const double cnt = static_cast<double>(hi - lo + 1);
    for (size_t j = lo; j <= hi; ++j) {
      sx += lx[j];
      sy += ly[j];
    }
    const double mx = sx / cnt, my = sy / cnt;
    for (size_t j = lo; j <= hi; ++j) {
      sxx += (lx[j] - mx) * (lx[j] - mx);
      sxy += (lx[j] - mx) * (ly[j] - my);
    }
    slopes[i] = sxx > 0 ? sxy / sxx : 0.0;
  }
  return slopes;
}

Result<AllanResult> ComputeAllan(std::span<const double> rate, const AllanOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_ASSIGN_OR_RETURN(CumulativeRate c, BuildCumulativeRate(rate));
  const int64_t n = c.n();
  const int64_t max_m = n / 2;
  const std::vector<int64_t> ms = options.grid == TauGrid::kOctave
                                      ? OctaveClusterSizes(max_m)
                                      : LogSpacedClusterSizes(max_m, options.points_per_decade);
  AllanResult result;
  result.summary.n_samples = n;
  result.summary.mean = c.mean;
  result.summary.estimator = options.estimator;
  const bool overlapping = options.estimator == AllanEstimator::kOverlapping;
  std::vector<double> avar(ms.size());
  if (overlapping) OverlappingAvarMany(c, ms, avar);
  for (size_t i = 0; i < ms.size(); ++i) {
    const int64_t m = ms[i];
    AllanPoint pt;
    pt.m = m;
    pt.tau_s = static_cast<double>(m) * options.tau0_s;
    pt.avar = overlapping ? avar[i] : NonOverlappingAvar(c, m);
    pt.adev = std::sqrt(pt.avar);
    const int64_t k_clusters = n / m;
    pt.n_terms = overlapping ? n - 2 * m + 1 : k_clusters - 1;
    pt.relative_error_simple = 1.0 / std::sqrt(2.0 * static_cast<double>(k_clusters - 1));
    result.points.push_back(pt);
  }
  const std::vector<double> slopes = LocalAdevSlopes(result.points);
  const double alpha = 1.0 - options.confidence;
  for (size_t i = 0; i < result.points.size(); ++i) {
    AllanPoint& pt = result.points[i];
    if (overlapping) {
      pt.noise = options.noise.value_or(NoiseFromAdevSlope(slopes[i]));
      // The approximations go below 1 (or negative) where they no longer apply (m → N/2).
      pt.edf = std::max(1.0, OverlappingAvarEdf(n + 1, pt.m, pt.noise));
    } else {
      pt.edf = static_cast<double>(n / pt.m - 1);
    }
    const double chi_hi = Chi2Quantile(1.0 - 0.5 * alpha, pt.edf);
    const double chi_lo = Chi2Quantile(0.5 * alpha, pt.edf);
    pt.adev_lo = std::sqrt(pt.avar * pt.edf / chi_hi);
    pt.adev_hi = std::sqrt(pt.avar * pt.edf / chi_lo);
  }
  result.summary.message =
      fmt::format("{} {} points on {} samples", overlapping ? "overlapping" : "non-overlapping",
                  result.points.size(), n);
  return result;
}

Result<int64_t> RequiredSamplesForError(double target_relative_error, int64_t m) {
  if (!(target_relative_error > 0.0 && target_relative_error < 1.0)) {
    return InvalidArgument(
        fmt::format("target_relative_error must be in (0, 1), got {}", target_relative_error));
  }
  if (m < 1) return InvalidArgument(fmt::format("cluster size m must be ≥ 1, got {}", m));
  const double k_min = 1.0 + 1.0 / (2.0 * target_relative_error * target_relative_error);
  // The 1e-9 slack keeps an exact bound (10 % → 51) from rounding up to 52.
  const auto k = static_cast<int64_t>(std::ceil(k_min - 1e-9));
  return m * std::max<int64_t>(k, 2);
}

Status SinusoidDetectionOptions::Validate() const {
  if (!(tau0_s > 0.0) || !std::isfinite(tau0_s)) {
    return InvalidArgument(fmt::format("tau0_s must be positive and finite, got {}", tau0_s));
  }
  if (points_per_decade < 4) {
    return InvalidArgument(fmt::format("points_per_decade must be ≥ 4, got {}", points_per_decade));
  }
  if (!(max_valley_ratio > 0.0 && max_valley_ratio < 1.0)) {
    return InvalidArgument(
        fmt::format("max_valley_ratio must be in (0, 1), got {}", max_valley_ratio));
  }
  return Status::Ok();
}

Result<SinusoidDetection> DetectSinusoidFromAllanValley(std::span<const double> rate,
                                                        const SinusoidDetectionOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_ASSIGN_OR_RETURN(CumulativeRate c, BuildCumulativeRate(rate));
  // Up to N/4 so that a valley still has several overlapping clusters behind it.
  const std::vector<int64_t> ms = LogSpacedClusterSizes(c.n() / 4, options.points_per_decade);
  SinusoidDetection det;
  std::vector<double> avar(ms.size());
  for (size_t i = 0; i < ms.size(); ++i) avar[i] = OverlappingAvar(c, ms[i]);
  // Depth is judged against the local maxima on both sides: the highest point since the
  // previous local minimum, which must be an interior bump (so the valley where a falling
  // white-noise curve meets the rising sinusoid term is not taken), and the highest within
  // one decade after. Statistical wiggles of a noise ADEV are far shallower than the ratio.
  size_t last_min = 0;
  for (size_t i = 1; i + 1 < ms.size(); ++i) {
    if (!(avar[i] < avar[i - 1] && avar[i] <= avar[i + 1])) continue;
    size_t peak_index = last_min;
    for (size_t j = last_min; j < i; ++j) {
      if (avar[j] > avar[peak_index]) peak_index = j;
    }
    const double prev_peak = avar[peak_index];
    const bool interior_bump = peak_index > 0 && avar[peak_index] > avar[peak_index - 1];
    double next_peak = 0.0;
    const size_t end = std::min(ms.size(), i + 1 + static_cast<size_t>(options.points_per_decade));
    for (size_t j = i + 1; j < end; ++j) next_peak = std::max(next_peak, avar[j]);
    last_min = i;
    if (!interior_bump) continue;
    const double peak = std::min(prev_peak, next_peak);
    const double ratio = std::sqrt(avar[i] / peak);
    if (!(ratio <= options.max_valley_ratio)) continue;
    // Refine on every integer m between the neighbours: ternary search assumes one minimum
    // in that bracket (true for the sinusoid's valley, whose width is ~1/f).
    int64_t lo = ms[i - 1], hi = ms[i + 1];
    while (hi - lo > 2) {
      const int64_t m1 = lo + (hi - lo) / 3, m2 = hi - (hi - lo) / 3;
      if (OverlappingAvar(c, m1) < OverlappingAvar(c, m2))
        hi = m2;
      else
        lo = m1;
    }
    int64_t best = lo;
    double best_v = OverlappingAvar(c, lo);
    for (int64_t m = lo + 1; m <= hi; ++m) {
      const double v = OverlappingAvar(c, m);
      if (v < best_v) {
        best_v = v;
        best = m;
      }
    }
    det.detected = true;
    det.tau_valley_s = static_cast<double>(best) * options.tau0_s;
    det.frequency_hz = 1.0 / det.tau_valley_s;
    det.valley_ratio = std::sqrt(best_v / peak);
    det.message =
        fmt::format("valley at tau = {} s (ADEV ratio {:.3g})", det.tau_valley_s, det.valley_ratio);
    return det;
  }
  det.message = "no ADEV valley deeper than max_valley_ratio";
  return det;
}

}  // namespace accelpos::noise
