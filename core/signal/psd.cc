#include "core/signal/psd.h"

#include <algorithm>
#include <cmath>
#include <complex>

#include <fmt/core.h>

#include "core/signal/fft.h"

namespace accelpos::signal {
namespace {
constexpr double kPi = 3.14159265358979323846;

Eigen::VectorXd MakeWindow(WelchWindow type, int n) {
  Eigen::VectorXd w(n);
  for (int k = 0; k < n; ++k) {
    // Periodic Hann (SciPy fftbins=True): the symmetric window of n + 1 points, truncated.
    w(k) = type == WelchWindow::kHann ? 0.5 - 0.5 * std::cos(2.0 * kPi * k / n) : 1.0;
  }
  return w;
}

double Median(std::vector<double> v) {
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid), v.end());
  const double upper = v[mid];
  if (v.size() % 2 == 1) return upper;
  return 0.5 * (upper + *std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid)));
}
}  // namespace

Status WelchOptions::Validate() const {
  if (!(sample_rate_hz > 0.0) || !std::isfinite(sample_rate_hz)) {
    return InvalidArgument(fmt::format("sample_rate_hz: must be > 0, got {}", sample_rate_hz));
  }
  if (nperseg < 2) return InvalidArgument(fmt::format("nperseg: must be >= 2, got {}", nperseg));
  if (effective_noverlap() >= nperseg) {
    return InvalidArgument(
        fmt::format("noverlap: must be < nperseg ({}), got {}", nperseg, noverlap));
  }
  return Status::Ok();
}

Result<WelchResult> Welch(const Eigen::Ref<const Eigen::VectorXd>& x, const WelchOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  const int nperseg = options.nperseg;
  const Eigen::Index n = x.size();
  if (n < nperseg) {
    return InvalidArgument(fmt::format("x: {} samples, fewer than nperseg {}", n, nperseg));
  }
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!std::isfinite(x(i))) return InvalidArgument(fmt::format("x: sample {} is not finite", i));
  }
  ACCELPOS_ASSIGN_OR_RETURN(const Fft fft, Fft::Create(nperseg));
  const Eigen::VectorXd w = MakeWindow(options.window, nperseg);
  const double fs = options.sample_rate_hz;
  const double scale = options.scaling == PsdScaling::kDensity ? 1.0 / (fs * w.squaredNorm())
                                                               : 1.0 / (w.sum() * w.sum());
  const int step = nperseg - options.effective_noverlap();
  const Eigen::Index segments = (n - options.effective_noverlap()) / step;
  const int bins = nperseg / 2 + 1;

  WelchResult out;
  out.scaling = options.scaling;
  out.psd = Eigen::VectorXd::Zero(bins);
  std::vector<std::complex<double>> buf(nperseg);
  for (Eigen::Index s = 0; s < segments; ++s) {
    const auto seg = x.segment(s * step, nperseg);
    const double mean = options.detrend == WelchDetrend::kConstant ? seg.mean() : 0.0;
    for (int k = 0; k < nperseg; ++k) buf[k] = (seg(k) - mean) * w(k);
    fft.Forward(buf.data(), buf.data());
    for (int k = 0; k < bins; ++k) out.psd(k) += std::norm(buf[k]);
  }
  out.psd *= scale / static_cast<double>(segments);
  // One-sided: fold negative frequencies, except DC and (n even) Nyquist.
  const int last_doubled = nperseg % 2 == 0 ? bins - 2 : bins - 1;
  out.psd.segment(1, last_doubled).array() *= 2.0;
  out.freq_hz = Eigen::VectorXd::LinSpaced(bins, 0.0, (bins - 1) * fs / nperseg);

  auto& sum = out.summary;
  sum.num_segments = static_cast<int>(segments);
  sum.resolution_hz = fs / nperseg;
  sum.enbw_hz = fs * w.squaredNorm() / (w.sum() * w.sum());
  sum.bluestein = fft.uses_bluestein();
  sum.message = fmt::format("{} segments of {}, resolution {:.6g} Hz, ENBW {:.6g} Hz", segments,
                            nperseg, sum.resolution_hz, sum.enbw_hz);
  return out;
}

Status PeakFinderOptions::Validate() const {
  if (!(min_frequency_hz >= 0.0)) {
    return InvalidArgument(fmt::format("min_frequency_hz: must be >= 0, got {}", min_frequency_hz));
  }
  if (!(max_frequency_hz > min_frequency_hz)) {
    return InvalidArgument(
        fmt::format("max_frequency_hz: must exceed min_frequency_hz ({}), got {}", min_frequency_hz,
                    max_frequency_hz));
  }
  if (!(min_prominence > 1.0)) {
    return InvalidArgument(fmt::format("min_prominence: must be > 1, got {}", min_prominence));
  }
  if (lobe_half_width_bins < 1) {
    return InvalidArgument(
        fmt::format("lobe_half_width_bins: must be >= 1, got {}", lobe_half_width_bins));
  }
  if (floor_half_width_bins <= lobe_half_width_bins + 1) {
    return InvalidArgument(
        fmt::format("floor_half_width_bins: must exceed lobe_half_width_bins + 1 ({}), got {}",
                    lobe_half_width_bins + 1, floor_half_width_bins));
  }
  if (max_components < 1) {
    return InvalidArgument(fmt::format("max_components: must be >= 1, got {}", max_components));
  }
  return Status::Ok();
}

Result<PeakFinderResult> FindPeriodicComponents(const WelchResult& spectrum,
                                                const PeakFinderOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  const Eigen::Index bins = spectrum.psd.size();
  if (bins < 4 || spectrum.freq_hz.size() != bins) {
    return InvalidArgument(
        fmt::format("spectrum: needs >= 4 bins and matching freq_hz, got {}", bins));
  }
  const double df = spectrum.freq_hz(1) - spectrum.freq_hz(0);
  // Work in density: a 'spectrum'-scaled PSD is density × ENBW.
  const Eigen::VectorXd p = spectrum.scaling == PsdScaling::kDensity
                                ? spectrum.psd
                                : Eigen::VectorXd(spectrum.psd / spectrum.summary.enbw_hz);
  const int lobe = options.lobe_half_width_bins;
  PeakFinderResult out;
  std::vector<double> floor_bins;
  floor_bins.reserve(2 * options.floor_half_width_bins);
  for (Eigen::Index i = 1; i + 1 < bins; ++i) {
    const double f = spectrum.freq_hz(i);
    if (f < options.min_frequency_hz || f > options.max_frequency_hz) continue;
    if (!(p(i) > p(i - 1) && p(i) >= p(i + 1))) continue;
    ++out.candidates;
    floor_bins.clear();
    for (Eigen::Index j = std::max<Eigen::Index>(1, i - options.floor_half_width_bins);
         j <= std::min<Eigen::Index>(bins - 1, i + options.floor_half_width_bins); ++j) {
      if (std::abs(j - i) > lobe + 1) floor_bins.push_back(p(j));
    }
    if (floor_bins.empty()) continue;
    const double floor = Median(floor_bins);
    if (!(floor > 0.0) || p(i) / floor < options.min_prominence) continue;

    PeriodicComponent c;
    c.bin = static_cast<int>(i);
    c.peak_psd = p(i);
    c.floor_psd = floor;
    c.prominence = p(i) / floor;
    // Parabola through ln P at i−1, i, i+1 (a Hann lobe is close to a Gaussian, for which the
    // log-parabola is exact).
    const double a = std::log(p(i - 1)), b = std::log(p(i)), g = std::log(p(i + 1));
    const double denom = a - 2.0 * b + g;
    const double delta = denom < 0.0 ? 0.5 * (a - g) / denom : 0.0;
    c.frequency_hz = spectrum.freq_hz(i) + delta * df;
    double lobe_sum = 0.0;
    int lobe_bins = 0;
    for (Eigen::Index j = std::max<Eigen::Index>(0, i - lobe); j <= std::min(bins - 1, i + lobe);
         ++j) {
      lobe_sum += p(j);
      ++lobe_bins;
    }
    c.power = std::max(0.0, (lobe_sum - lobe_bins * floor) * df);
    c.amplitude = std::sqrt(2.0 * c.power);
    out.components.push_back(c);
  }
  std::sort(out.components.begin(), out.components.end(),
            [](const PeriodicComponent& x, const PeriodicComponent& y) {
              return x.prominence > y.prominence;
            });
  if (out.components.size() > static_cast<size_t>(options.max_components)) {
    out.components.resize(options.max_components);
  }
  out.message = fmt::format("{} candidate maxima, {} periodic components above prominence {}",
                            out.candidates, out.components.size(), options.min_prominence);
  return out;
}

}  // namespace accelpos::signal
