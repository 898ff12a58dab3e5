#include "core/report/recording_report.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <numbers>
#include <optional>

#include <fmt/format.h>

#include "core/calibration/holds.h"
#include "core/common/sensor_model.h"
#include "core/filter/complementary_filter.h"
#include "core/io/recording_csv.h"
#include "core/noise/allan.h"
#include "core/noise/allan_coefficients.h"
#include "core/noise/arma_fit.h"
#include "core/positioning/convergence.h"
#include "core/session/session_pipeline.h"
#include "core/session/solve_methods.h"
#include "core/signal/psd.h"

namespace accelpos::report {
namespace {

constexpr double kRadToDeg = 180.0 / std::numbers::pi;
constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
// Colours per engine / sensor (matplotlib's tab10, readable on white and in grey print).
constexpr const char* kPalette[] = {"#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e"};
const char* Colour(std::size_t i) { return kPalette[i % std::size(kPalette)]; }
// Welch: at least this many half-overlapped segments (7 averages) over the static hold, and
// segments of at least this many samples; the largest power of two that fits.
constexpr int kMinWelchSegments = 4;
constexpr int kMinWelchNperseg = 64;
// Allan deviation grid: 10 points per decade (log-spaced cluster sizes).
constexpr int kAllanPointsPerDecade = 10;
// sqrt(2 ln2 / π): the flicker floor of the ADEV in units of B (IEEE Std 952).
constexpr double kBiasInstabilityFactor = 0.6643;
// The analytic density: grid points, and how far beyond the 0.5 %/99.5 % quantiles (in
// bandwidths) it extends.
constexpr int kDensityGrid = 200;
constexpr double kDensityTailBandwidths = 3.0;
constexpr int kMinDensityPairs = 20;  // the engine's own "valid" threshold

AxisSpec Axis(std::string label, AxisScale scale = AxisScale::kLinear) {
  AxisSpec a;
  a.label = std::move(label);
  a.scale = scale;
  return a;
}

Series MakeSeries(std::string name, SeriesKind kind) {
  Series s;
  s.name = std::move(name);
  s.kind = kind;
  return s;
}

int Stride(std::size_t n, int max_points) {
  return std::max<int>(1, static_cast<int>((n + max_points - 1) / max_points));
}

std::string Sci(double v) { return fmt::format("{:.3g}", v); }

// Silverman-bandwidth Gaussian KDE at x.
double Kde(std::span<const double> values, double h, double x) {
  double sum = 0.0;
  for (double v : values) {
    const double z = (x - v) / h;
    sum += std::exp(-0.5 * z * z);
  }
  return sum / (static_cast<double>(values.size()) * h * std::sqrt(2.0 * std::numbers::pi));
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return kNan;
  const auto k = static_cast<std::size_t>(q * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

class TrackSink : public session::SessionSink {
 public:
  explicit TrackSink(const std::vector<positioning::EngineKind>& engines) {
    for (auto e : engines) {
      tracks_.emplace_back();
      tracks_.back().engine = positioning::EngineKindName(e);
      kinds_.push_back(e);
    }
  }
  void OnEstimate(const session::EstimateEvent& e) override {
    if (!e.estimate.valid) return;
    const auto it = std::find(kinds_.begin(), kinds_.end(), e.engine);
    if (it == kinds_.end()) return;
    ConvergenceTrack& t = tracks_[static_cast<std::size_t>(it - kinds_.begin())];
    t.t_s.push_back(e.t_s);
    const double v[kTrackQuantities] = {e.estimate.r_in_a1.x(), e.estimate.r_in_a1.y(),
                                        e.estimate.l_in_a1.x(), e.estimate.l_in_a1.y(),
                                        e.distances.a1_a2,      e.distances.joint_a1,
                                        e.distances.joint_a2};
    const double s[kTrackQuantities] = {std::sqrt(std::max(0.0, e.estimate.cov_rl(0, 0))),
                                        std::sqrt(std::max(0.0, e.estimate.cov_rl(1, 1))),
                                        std::sqrt(std::max(0.0, e.estimate.cov_rl(2, 2))),
                                        std::sqrt(std::max(0.0, e.estimate.cov_rl(3, 3))),
                                        e.distances.sigma_a1_a2,
                                        e.distances.sigma_joint_a1,
                                        e.distances.sigma_joint_a2};
    for (int q = 0; q < kTrackQuantities; ++q) {
      t.value[q].push_back(v[q]);
      t.sigma[q].push_back(s[q]);
    }
  }
  void OnConvergence(const session::ConvergenceEvent& e) override { changes_.push_back(e); }
  std::vector<ConvergenceTrack>& tracks() { return tracks_; }
  const std::vector<session::ConvergenceEvent>& changes() const { return changes_; }

 private:
  std::vector<ConvergenceTrack> tracks_;
  std::vector<positioning::EngineKind> kinds_;
  std::vector<session::ConvergenceEvent> changes_;
};

struct Inputs {
  const Recording& rec;
  const Calibration& cal;
  const RecordingReportOptions& options;
  SensorConverter conv;
  double rate_hz = 0.0;
  std::vector<calibration::Hold> holds;
  std::optional<std::size_t> longest;  // index into holds
  std::vector<double> omega_rad_s;     // calibrated gyro, every sample (empty without gyro)
};

void Note(std::vector<ReportItem>* items, std::string text) {
  ReportItem it;
  it.note = std::move(text);
  items->push_back(std::move(it));
}

void Heading(std::vector<ReportItem>* items, std::string text) {
  ReportItem it;
  it.heading = std::move(text);
  items->push_back(std::move(it));
}

void AddPlot(std::vector<ReportItem>* items, PlotSpec plot, std::string caption,
             std::string group = {}) {
  ReportItem it;
  it.plot = std::move(plot);
  it.caption = std::move(caption);
  it.group = std::move(group);
  items->push_back(std::move(it));
}

std::string HoldText(const calibration::Hold& h) {
  return fmt::format("the longest static period, [{:.2f}, {:.2f}] s ({} samples)", h.t_begin_s,
                     h.t_end_s, h.samples);
}

void GyroNoiseSection(const Inputs& in, std::vector<ReportItem>* items) {
  Heading(items, "Gyro noise (static period)");
  if (in.omega_rad_s.empty()) {
    Note(items, "No gyro column: the Allan deviation and the PSD are not drawn.");
    return;
  }
  if (!in.longest) {
    Note(items,
         "No static period was found in the recording (static detector, holds of at least 1 s "
         "after trimming): the gyro noise plots (Allan deviation, PSD) need one and are not "
         "drawn.");
    return;
  }
  const calibration::Hold& hold = in.holds[*in.longest];
  const std::span<const double> x(in.omega_rad_s.data() + hold.begin_index,
                                  static_cast<std::size_t>(hold.samples));
  const std::string where = HoldText(hold);

  // Allan deviation.
  noise::AllanOptions ao;
  ao.tau0_s = 1.0 / in.rate_hz;
  ao.grid = noise::TauGrid::kLogSpaced;
  ao.points_per_decade = kAllanPointsPerDecade;
  auto allan = noise::ComputeAllan(x, ao);
  if (!allan.ok()) {
    Note(items, "Allan deviation not drawn: " + allan.status().message());
  } else {
    PlotSpec p;
    p.id = "allan";
    p.title = "Allan deviation of the gyro";
    p.x = Axis("averaging time tau (s)", AxisScale::kLog10);
    p.y = Axis("Allan deviation (rad/s)", AxisScale::kLog10);
    Series pts = MakeSeries("overlapping ADEV", SeriesKind::kPoints);
    Series bars = MakeSeries(fmt::format("{:.1f} % chi2 interval", 100.0 * ao.confidence),
                             SeriesKind::kErrorBars);
    pts.color = bars.color = "#222";
    pts.width = 3.0;
    bars.width = 1.0;
    for (const auto& pt : allan->points) {
      pts.x.push_back(pt.tau_s);
      pts.y.push_back(pt.adev);
      bars.x.push_back(pt.tau_s);
      bars.y_lo.push_back(pt.adev_lo);
      bars.y_hi.push_back(pt.adev_hi);
    }
    p.series.push_back(std::move(bars));
    p.series.push_back(std::move(pts));
    const double t0 = allan->points.front().tau_s, t1 = allan->points.back().tau_s;
    auto grid = [&](auto f, const std::string& name, const char* colour, bool dashed) {
      Series s = MakeSeries(name, SeriesKind::kLine);
      s.color = colour;
      s.dashed = dashed;
      constexpr int kCurvePoints = 60;
      for (int i = 0; i < kCurvePoints; ++i) {
        const double tau = t0 * std::pow(t1 / t0, i / (kCurvePoints - 1.0));
        s.x.push_back(tau);
        s.y.push_back(f(tau));
      }
      p.series.push_back(std::move(s));
    };
    std::string caption = fmt::format(
        "Overlapping Allan deviation of the calibrated gyro over {} (the gyro noise plots use "
        "the longest static period of the recording). Error bars: {:.1f} % chi-square "
        "intervals (NIST SP 1065 equivalent degrees of freedom). ",
        where, 100.0 * ao.confidence);
    auto lines = noise::FitIeeeSlopeLines(*allan, noise::SlopeLineOptions{});
    if (lines.ok()) {
      const auto& f = *lines;
      if (f.q.present) {
        grid([&](double tau) { return std::sqrt(3.0) * f.q.value / tau; },
             "Q = " + Sci(f.q.value) + " rad (slope -1)", Colour(0), false);
      }
      if (f.n.present) {
        grid([&](double tau) { return f.n.value / std::sqrt(tau); },
             "N = " + Sci(f.n.value) + " rad/sqrt(s) (slope -1/2)", Colour(1), false);
      }
      if (f.b.present) {
        grid([&](double) { return kBiasInstabilityFactor * f.b.value; },
             "B = " + Sci(f.b.value) + " rad/s (flat)", Colour(2), false);
      }
      if (f.k.present) {
        grid([&](double tau) { return f.k.value * std::sqrt(tau / 3.0); },
             "K = " + Sci(f.k.value) + " rad/s^1.5 (slope +1/2)", Colour(3), false);
      }
      if (f.r.present) {
        grid([&](double tau) { return f.r.value * tau / std::sqrt(2.0); },
             "R = " + Sci(f.r.value) + " rad/s2 (slope +1)", Colour(4), false);
      }
      caption += "Coloured lines: IEEE Std 952 slope lines fitted where the local slope matches. ";
    }
    auto nnls = noise::FitIeeeNnls(*allan, noise::IeeeNnlsOptions{});
    if (nnls.ok()) {
      const noise::IeeeNoiseCoefficients c = nnls->Coefficients();
      grid([&](double tau) { return std::sqrt(noise::IeeeModelAvar(c, tau)); }, "NNLS model",
           "#777", true);
      caption += fmt::format(
          "Dashed: the joint NNLS fit, Q = {} rad, N = {} rad/sqrt(s), B = {} rad/s, K = {} "
          "rad/s^1.5, R = {} rad/s2.",
          Sci(c.quantization_q_rad), Sci(c.angle_random_walk_n_rad_per_sqrt_s),
          Sci(c.bias_instability_b_rad_s), Sci(c.rate_random_walk_k_rad_per_s_sqrt_s),
          Sci(c.rate_ramp_r_rad_s2));
    }
    AddPlot(items, std::move(p), caption);
  }

  // Welch PSD and its periodic components.
  int nperseg = kMinWelchNperseg;
  while (2 * nperseg <= static_cast<int>(x.size()) / kMinWelchSegments) nperseg *= 2;
  if (static_cast<int>(x.size()) < kMinWelchSegments * kMinWelchNperseg) {
    Note(items, fmt::format("PSD not drawn: {} static samples, need {}.", x.size(),
                            kMinWelchSegments * kMinWelchNperseg));
    return;
  }
  signal::WelchOptions wo;
  wo.sample_rate_hz = in.rate_hz;
  wo.nperseg = nperseg;
  const Eigen::Map<const Eigen::VectorXd> xv(x.data(), static_cast<Eigen::Index>(x.size()));
  auto psd = signal::Welch(xv, wo);
  if (!psd.ok()) {
    Note(items, "PSD not drawn: " + psd.status().message());
    return;
  }
  PlotSpec p;
  p.id = "psd";
  p.title = "Power spectral density of the gyro";
  p.x = Axis("frequency (Hz)", AxisScale::kLog10);
  p.y = Axis("PSD ((rad/s)^2/Hz)", AxisScale::kLog10);
  Series line = MakeSeries("Welch PSD", SeriesKind::kLine);
  for (Eigen::Index i = 1; i < psd->freq_hz.size(); ++i) {  // bin 0 (DC) has no log position
    line.x.push_back(psd->freq_hz(i));
    line.y.push_back(psd->psd(i));
  }
  p.series.push_back(std::move(line));
  std::string found;
  auto peaks = signal::FindPeriodicComponents(*psd, signal::PeakFinderOptions{});
  if (peaks.ok() && !peaks->components.empty()) {
    Series marks = MakeSeries("periodic component", SeriesKind::kMarkers);
    marks.color = Colour(1);
    marks.dashed = true;
    for (const auto& c : peaks->components) {
      marks.x.push_back(c.frequency_hz);
      p.labels.push_back(
          {c.frequency_hz, c.peak_psd,
           fmt::format("{:.2f} Hz, {:.3g} deg/s", c.frequency_hz, c.amplitude * kRadToDeg),
           Colour(1)});
      found += fmt::format("{}{:.3f} Hz (amplitude {:.3g} deg/s, {:.0f}x the local floor)",
                           found.empty() ? "" : "; ", c.frequency_hz, c.amplitude * kRadToDeg,
                           c.prominence);
    }
    p.series.push_back(std::move(marks));
  } else {
    // The hold is too short for the Welch resolution to separate a slow sinusoid from DC:
    // the first valley of the Allan deviation (§8) still locates it.
    noise::SinusoidDetectionOptions so;
    so.tau0_s = 1.0 / in.rate_hz;
    auto valley = noise::DetectSinusoidFromAllanValley(x, so);
    if (valley.ok() && valley->detected) {
      Series marks = MakeSeries("periodic component (Allan valley)", SeriesKind::kMarkers);
      marks.color = Colour(1);
      marks.dashed = true;
      marks.x.push_back(valley->frequency_hz);
      p.series.push_back(std::move(marks));
      found = fmt::format(
          "none above the PSD prominence threshold at this resolution; the first Allan "
          "deviation valley (tau = {:.3g} s, ratio {:.2f}) gives {:.3f} Hz (dashed)",
          valley->tau_valley_s, valley->valley_ratio, valley->frequency_hz);
    }
  }
  AddPlot(items, std::move(p),
          fmt::format("Welch PSD (Hann, {} samples per segment, {} segments, resolution {:.3g} "
                      "Hz) of the calibrated gyro over {}. Detected periodic components: {}.",
                      nperseg, psd->summary.num_segments, psd->summary.resolution_hz, where,
                      found.empty() ? "none above the prominence threshold" : found));
}  // namespace

void FilterSection(const Inputs& in, std::vector<ReportItem>* items) {
  Heading(items, "Raw and complementary-filtered gyro");
  if (in.omega_rad_s.empty()) {
    Note(items, "No gyro column: the filter plot is not drawn.");
    return;
  }
  const auto n = static_cast<Eigen::Index>(in.omega_rad_s.size());
  const Eigen::Map<const Eigen::VectorXd> omega(in.omega_rad_s.data(), n);
  filter::ComplementaryFilterOptions fo =
      in.cal.gyro ? filter::ComplementaryFilterOptions::FromCalibration(*in.cal.gyro, in.rate_hz)
                  : filter::ComplementaryFilterOptions{};
  fo.sample_rate_hz = in.rate_hz;
  if (fo.sg_window >= n) {
    Note(items,
         fmt::format("Filter plot not drawn: {} samples, the smoother needs {}.", n, fo.sg_window));
    return;
  }
  filter::OffsetSchedule offsets;
  for (const auto& h : in.holds) {
    offsets.emplace_back(h.begin_index, in.conv.OmegaRadPerS(h.mean_gyro, h.t_mid_s()));
  }
  fo.offset_correction = !offsets.empty();
  std::string model = "the calibration's ARMA noise model";
  if (!fo.arma && !in.holds.empty() && in.holds.front().samples > fo.sg_window) {
    // As `accelpos filter`: an ARMA(2,1) of the HF branch over the first hold.
    filter::ComplementaryFilterOptions split = fo;
    split.hf_method = filter::HfMethod::kPass;
    split.notch = false;
    split.offset_correction = false;
    const auto& h = in.holds.front();
    auto r = filter::ComplementaryFilterBatch(omega.segment(h.begin_index, h.samples), split);
    if (r.ok()) {
      std::vector<double> hf(r->hf_rad_s.data(), r->hf_rad_s.data() + r->hf_rad_s.size());
      auto fit = noise::FitArma(hf, 2, 1, noise::ArmaFitOptions{});
      if (fit.ok()) {
        fo.arma = fit->model;
        fo.hf_method = filter::HfMethod::kKalman;
        model = fmt::format("an ARMA(2,1) fitted on the first hold ({} samples)", h.samples);
      }
    }
  }
  if (!fo.arma) {
    fo.hf_method = filter::HfMethod::kPass;
    model = "no noise model (HF passed unfiltered)";
  }
  auto filtered = filter::ComplementaryFilterBatch(omega, fo, offsets);
  if (!filtered.ok()) {
    Note(items, "Filter plot not drawn: " + filtered.status().message());
    return;
  }
  // The window: from the end of the first hold (the first motion) on.
  std::int64_t first = in.holds.empty() ? 0 : in.holds.front().end_index;
  const auto len = std::min<std::int64_t>(
      n, static_cast<std::int64_t>(std::llround(in.options.filter_window_s * in.rate_hz)));
  first = std::clamp<std::int64_t>(first - len / 8, 0, n - len);
  const int stride = Stride(static_cast<std::size_t>(len), in.options.max_points_per_series);
  PlotSpec p;
  p.id = "gyro-filter";
  p.title = "Gyro: raw and complementary-filtered";
  p.x = Axis("t (s)");
  p.y = Axis("omega (deg/s)");
  Series raw = MakeSeries("raw (calibrated)", SeriesKind::kLine);
  raw.color = "#999";
  raw.width = 1.0;
  Series filt = MakeSeries("complementary filter", SeriesKind::kLine);
  filt.color = Colour(0);
  for (std::int64_t i = first; i < first + len; i += stride) {
    const double t = in.rec.samples[static_cast<std::size_t>(i)].t_s;
    raw.x.push_back(t);
    raw.y.push_back(in.omega_rad_s[static_cast<std::size_t>(i)] * kRadToDeg);
    filt.x.push_back(t);
    filt.y.push_back(filtered->omega_rad_s(i) * kRadToDeg);
  }
  p.series.push_back(std::move(raw));
  p.series.push_back(std::move(filt));
  AddPlot(items, std::move(p),
          fmt::format("{:.1f} s of the gyro from the first motion on: the calibrated raw rate and "
                      "the complementary filter's output (batch: Savitzky-Golay {}/{} low-pass, "
                      "band-stop {}, HF branch {} with {}; {} fresh offsets from the static "
                      "holds){}.",
                      static_cast<double>(len) / in.rate_hz, fo.sg_window, fo.sg_order,
                      fo.notch ? fmt::format("{:g} Hz", fo.notch_hz) : std::string("off"),
                      filter::HfMethodName(fo.hf_method), model, offsets.size(),
                      stride > 1 ? fmt::format(", every {}th sample drawn", stride) : ""));
}

void DensitySection(const Inputs& in, std::vector<ReportItem>* items) {
  Heading(items, "Analytic engine: density of the pair estimates");
  const ChannelSet& ch = in.rec.header.channels;
  if (!ch.gyro || !ch.accel[0] || !ch.accel[1]) {
    Note(items, "The analytic engine needs a1, a2 and the gyro: density not drawn.");
    return;
  }
  auto runner = positioning::EngineRunner::Create(in.cal, in.rec.header.units, ch, 1.0 / in.rate_hz,
                                                  positioning::EngineKind::kAnalytic);
  if (!runner.ok()) {
    Note(items, "Analytic engine not run: " + runner.status().message());
    return;
  }
  Status st = (*runner)->PushSamples(in.rec.samples.data(), in.rec.samples.size());
  auto fin = st.ok() ? (*runner)->Finish() : Result<positioning::EngineRunResult>(st);
  const positioning::AnalyticEngine* engine = (*runner)->analytic_engine();
  if (!fin.ok() || engine == nullptr) {
    Note(items, "Analytic engine failed: " +
                    (fin.ok() ? std::string("no engine") : fin.status().message()));
    return;
  }
  const auto& sum = engine->summary();
  if (engine->DensitySamples(0).size() < static_cast<std::size_t>(kMinDensityPairs)) {
    Note(items, fmt::format("Only {} accepted pairs (need {}): density not drawn.",
                            engine->DensitySamples(0).size(), kMinDensityPairs));
    return;
  }
  const PositioningResult& r = fin->result;
  const double chosen[4] = {r.r_in_a1.x(), r.r_in_a1.y(), r.l_in_a1.x(), r.l_in_a1.y()};
  for (int q = 0; q < 4; ++q) {
    const std::span<const float> stored = engine->DensitySamples(q);
    double h = sum.bandwidth[q];
    if (!(h > 0.0)) h = 1e-3;  // degenerate reservoir: a 1 mm kernel
    const std::vector<double> copy(stored.begin(), stored.end());
    const std::span<const double> v(copy);
    const double lo = Quantile(copy, 0.005) - kDensityTailBandwidths * h;
    const double hi = Quantile(copy, 0.995) + kDensityTailBandwidths * h;
    PlotSpec p;
    p.id = fmt::format("density-{}", TrackQuantityName(q));
    p.title = fmt::format("{} pair estimates", TrackQuantityName(q));
    p.width_px = 380;
    p.height_px = 260;
    p.x = Axis(fmt::format("{} (m)", TrackQuantityName(q)));
    p.y = Axis("density (1/m)");
    p.y.include_zero = true;
    Series kde = MakeSeries("KDE", SeriesKind::kLine);
    for (int i = 0; i < kDensityGrid; ++i) {
      const double x = lo + (hi - lo) * i / (kDensityGrid - 1.0);
      kde.x.push_back(x);
      kde.y.push_back(Kde(v, h, x));
    }
    Series mode = MakeSeries("chosen peak", SeriesKind::kMarkers);
    mode.color = Colour(1);
    mode.x.push_back(chosen[q]);
    p.labels.push_back(
        {chosen[q], Kde(v, h, chosen[q]), fmt::format("{:.4f} m", chosen[q]), Colour(1)});
    p.series.push_back(std::move(kde));
    p.series.push_back(std::move(mode));
    AddPlot(items, std::move(p),
            fmt::format("Gaussian KDE (Silverman bandwidth {:.3g} m) of the last {} accepted "
                        "two-moment pair estimates of {}; red: the mode the engine reports.",
                        h, v.size(), TrackQuantityName(q)),
            "density");
  }
  Note(items, fmt::format("Analytic engine: {} pairs tried, {} accepted; final {}.",
                          sum.pairs_tried, sum.pairs_accepted, fin->summary.message));
}

void ResidualSection(const Inputs& in, std::vector<ReportItem>* items) {
  Heading(items, "Accelerometer residuals |a| - g");
  const ChannelSet& ch = in.rec.header.channels;
  const std::size_t n = in.rec.samples.size();
  std::vector<char> is_static(n, 0);
  for (const auto& h : in.holds) {
    std::fill(is_static.begin() + h.begin_index, is_static.begin() + h.end_index + 1, 1);
  }
  const int stride = Stride(n, in.options.max_points_per_series);
  const double g = in.conv.gravity_mps2();
  PlotSpec p;
  p.id = "accel-residuals";
  p.title = "|a| - g over time";
  p.x = Axis("t (s)");
  p.y = Axis("|a| - g (m/s^2)");
  PlotSpec ps;
  ps.id = "accel-static-residuals";
  ps.title = "|a| - g per static hold (mean and standard deviation)";
  ps.x = Axis("t (s)");
  ps.y = Axis("|a| - g (m/s^2)");
  std::string means;
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (!ch.accel[k]) continue;
    Series motion = MakeSeries(fmt::format("a{} motion", k + 1), SeriesKind::kLine);
    Series still = MakeSeries(fmt::format("a{} static", k + 1), SeriesKind::kLine);
    motion.color = Colour(static_cast<std::size_t>(2 * k));
    still.color = Colour(static_cast<std::size_t>(2 * k + 2));
    motion.width = still.width = 1.0;
    for (std::size_t i = 0; i < n; i += static_cast<std::size_t>(stride)) {
      const Sample& s = in.rec.samples[i];
      const double res = in.conv.SpecificForceInSensor(k, s.accel[k]).norm() - g;
      motion.x.push_back(s.t_s);
      still.x.push_back(s.t_s);
      motion.y.push_back(is_static[i] ? kNan : res);
      still.y.push_back(is_static[i] ? res : kNan);
    }
    p.series.push_back(std::move(motion));
    p.series.push_back(std::move(still));
    Series pts = MakeSeries(fmt::format("a{}", k + 1), SeriesKind::kPoints);
    Series bars = MakeSeries("", SeriesKind::kErrorBars);
    pts.color = bars.color = Colour(static_cast<std::size_t>(2 * k));
    pts.width = 3.0;
    double rms = 0.0;
    for (const auto& h : in.holds) {
      double sum = 0.0, sum2 = 0.0;
      for (std::int64_t i = h.begin_index; i <= h.end_index; ++i) {
        const Sample& s = in.rec.samples[static_cast<std::size_t>(i)];
        const double res = in.conv.SpecificForceInSensor(k, s.accel[k]).norm() - g;
        sum += res;
        sum2 += res * res;
      }
      const double m = sum / static_cast<double>(h.samples);
      const double sd = std::sqrt(std::max(0.0, sum2 / static_cast<double>(h.samples) - m * m));
      // A small horizontal offset per sensor so that the error bars do not overlap.
      const double t = h.t_mid_s() + 0.15 * k;
      pts.x.push_back(t);
      pts.y.push_back(m);
      bars.x.push_back(t);
      bars.y_lo.push_back(m - sd);
      bars.y_hi.push_back(m + sd);
      rms += m * m;
    }
    if (!in.holds.empty()) {
      means += fmt::format("{}a{}: rms of the hold means {:.3g} m/s^2", means.empty() ? "" : "; ",
                           k + 1, std::sqrt(rms / static_cast<double>(in.holds.size())));
    }
    ps.series.push_back(std::move(bars));
    ps.series.push_back(std::move(pts));
  }
  if (p.series.empty()) {
    Note(items, "No accelerometer column: residuals not drawn.");
    return;
  }
  AddPlot(items, std::move(p),
          fmt::format("|a| - g of each calibrated accelerometer (its own axes), static samples "
                      "(the holds) and motion separately{}. In motion the residual is the link's "
                      "centripetal and tangential acceleration; in the holds it shows the "
                      "calibration error and the noise.",
                      stride > 1 ? fmt::format(", every {}th sample drawn", stride) : ""));
  if (in.holds.empty()) {
    Note(items, "No static hold: the per-hold residuals are not drawn.");
  } else {
    ps.y.include_zero = true;
    AddPlot(items, std::move(ps),
            fmt::format("Mean and standard deviation of |a| - g over each of the {} static "
                        "holds (a calibrated sensor at rest reads 1 g). {}.",
                        in.holds.size(), means));
  }
}

std::string PlusMinus(double v, const std::optional<double>& s) {
  return s ? fmt::format("{:.4f} ± {:.4f}", v, *s) : fmt::format("{:.4f}", v);
}

}  // namespace

Status RecordingReportOptions::Validate() const {
  if (engines.empty()) return InvalidArgument("report: engines: at least one engine");
  if (estimate_every_samples < 1) return InvalidArgument("report: estimate_every_samples < 1");
  if (!(filter_window_s > 0.0)) return InvalidArgument("report: filter_window_s must be > 0");
  if (max_points_per_series < 10) return InvalidArgument("report: max_points_per_series < 10");
  return Status::Ok();
}

const char* TrackQuantityName(int q) {
  static constexpr const char* kNames[kTrackQuantities] = {"rx",     "ry",    "lx",   "ly",
                                                           "|A1A2|", "|OA1|", "|OA2|"};
  return q >= 0 && q < kTrackQuantities ? kNames[q] : "?";
}

std::vector<ReportItem> ConvergenceItems(const std::vector<ConvergenceTrack>& tracks,
                                         const std::string& caption_suffix) {
  std::vector<ReportItem> items;
  static constexpr const char* kIds[kTrackQuantities] = {"rx",    "ry",       "lx",      "ly",
                                                         "a1-a2", "joint-a1", "joint-a2"};
  for (int q = 0; q < kTrackQuantities; ++q) {
    PlotSpec p;
    p.id = fmt::format("convergence-{}", kIds[q]);
    p.title = fmt::format("Convergence of {}", TrackQuantityName(q));
    p.x = Axis("t (s)");
    p.y = Axis(fmt::format("{} (m)", TrackQuantityName(q)));
    bool any_sigma = false;
    for (std::size_t e = 0; e < tracks.size(); ++e) {
      const ConvergenceTrack& t = tracks[e];
      if (t.t_s.empty()) continue;
      Series band = MakeSeries("", SeriesKind::kBand);
      band.color = Colour(e);
      band.opacity = 0.2;
      for (std::size_t i = 0; i < t.t_s.size(); ++i) {
        const double s = t.sigma[q][i];
        if (!std::isfinite(s)) continue;
        band.x.push_back(t.t_s[i]);
        band.y_lo.push_back(t.value[q][i] - s);
        band.y_hi.push_back(t.value[q][i] + s);
      }
      if (!band.x.empty()) {
        band.name = t.engine + " ±1σ";
        any_sigma = true;
        p.series.push_back(std::move(band));
      }
      Series line = MakeSeries(t.engine, SeriesKind::kLine);
      line.color = Colour(e);
      line.x = t.t_s;
      line.y = t.value[q];
      p.series.push_back(std::move(line));
    }
    ReportItem it;
    it.plot = std::move(p);
    it.caption = fmt::format("{} over the data time, per engine{}. {}", TrackQuantityName(q),
                             any_sigma ? ", with the ±1σ band of the engine's covariance" : "",
                             caption_suffix);
    items.push_back(std::move(it));
  }
  return items;
}

ReportItem LinkSketchItem(const PositioningResult& result, const std::string& caption) {
  const Vec2 o = result.joint_in_a1;
  const Vec2 a1 = Vec2::Zero();
  const Vec2 a2 = result.l_in_a1;
  PlotSpec p;
  p.id = "link-sketch";
  p.title = "The link: joint and sensors at their estimated positions";
  p.x = Axis("x in a1's axes (m)");
  p.y = Axis("y in a1's axes (m)");
  p.equal_aspect = true;
  p.height_px = 460;
  Series link = MakeSeries("link", SeriesKind::kLine);
  link.color = "#555";
  link.width = 6.0;
  link.opacity = 0.5;
  link.x = {o.x(), a1.x()};
  link.y = {o.y(), a1.y()};
  if (result.has_a2) {
    link.x.insert(link.x.end(), {kNan, o.x(), a2.x()});
    link.y.insert(link.y.end(), {kNan, o.y(), a2.y()});
  }
  p.series.push_back(std::move(link));
  if (result.has_a2) {
    Series base = MakeSeries("A1-A2", SeriesKind::kLine);
    base.color = "#555";
    base.dashed = true;
    base.x = {a1.x(), a2.x()};
    base.y = {a1.y(), a2.y()};
    p.series.push_back(std::move(base));
  }
  auto dot = [&](const std::string& name, const Vec2& v, const char* colour) {
    Series s = MakeSeries(name, SeriesKind::kPoints);
    s.color = colour;
    s.width = 6.0;
    s.x = {v.x()};
    s.y = {v.y()};
    p.series.push_back(std::move(s));
    p.labels.push_back(
        {v.x(), v.y(), fmt::format("{} ({:.3f}, {:.3f})", name, v.x(), v.y()), "#222"});
  };
  dot("joint O", o, "#222");
  dot("A1", a1, Colour(0));
  if (result.has_a2) dot("A2", a2, Colour(1));
  // Fixed bounds: the points plus a margin of 20 % of the larger extent (labels fit).
  double xmin = std::min({o.x(), a1.x(), result.has_a2 ? a2.x() : a1.x()});
  double xmax = std::max({o.x(), a1.x(), result.has_a2 ? a2.x() : a1.x()});
  double ymin = std::min({o.y(), a1.y(), result.has_a2 ? a2.y() : a1.y()});
  double ymax = std::max({o.y(), a1.y(), result.has_a2 ? a2.y() : a1.y()});
  const double margin = 0.2 * std::max({xmax - xmin, ymax - ymin, 0.05});
  p.x.min = xmin - margin;
  p.x.max = xmax + 2.0 * margin;  // room for the labels on the right
  p.y.min = ymin - margin;
  p.y.max = ymax + margin;
  ReportItem it;
  it.plot = std::move(p);
  it.caption = caption;
  return it;
}

std::vector<std::vector<std::string>> ResultsTable(const std::vector<PositioningResult>& results) {
  std::vector<std::vector<std::string>> t = {
      {"method", "converged", "|A1A2| (m)", "|O A1| (m)", "|O A2| (m)", "delta (deg)"}};
  for (const auto& r : results) {
    t.push_back({r.method,
                 r.converged ? (r.converged_after_s
                                    ? fmt::format("yes, after {:.1f} s", *r.converged_after_s)
                                    : std::string("yes"))
                             : std::string("no"),
                 r.has_a2 ? PlusMinus(r.distance_a1_a2_m, r.sigma.distance_a1_a2_m) : "-",
                 PlusMinus(r.distance_joint_a1_m, r.sigma.distance_joint_a1_m),
                 r.has_a2 ? PlusMinus(r.distance_joint_a2_m, r.sigma.distance_joint_a2_m) : "-",
                 r.delta_rad ? fmt::format("{:.2f}", *r.delta_rad * kRadToDeg) : "-"});
  }
  return t;
}

Result<ReportDocument> BuildRecordingReport(const Recording& recording,
                                            const Calibration& calibration,
                                            const RecordingReportOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  const ChannelSet& ch = recording.header.channels;
  ACCELPOS_ASSIGN_OR_RETURN(auto conv,
                            SensorConverter::Create(calibration, recording.header.units, ch));
  ACCELPOS_ASSIGN_OR_RETURN(auto tb, AnalyzeTimeBase(recording));
  Inputs in{recording, calibration, options, std::move(conv), tb.rate_hz, {}, {}, {}};
  const std::size_t n = recording.samples.size();
  if (ch.gyro) {
    in.omega_rad_s.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      in.omega_rad_s[i] = in.conv.OmegaRadPerS(recording.samples[i].gyro, recording.samples[i].t_s);
    }
  }
  ReportDocument doc;
  doc.title = "accelpos report" + (options.source_name.empty() ? "" : ": " + options.source_name);
  doc.header_lines.push_back(
      fmt::format("{} samples at {:.6g} Hz ({:.1f} s), units {}, sensor set '{}'.", n, tb.rate_hz,
                  n > 0 ? recording.samples.back().t_s - recording.samples.front().t_s : 0.0,
                  RawUnitsName(recording.header.units), recording.header.sensor_set));
  doc.header_lines.push_back("Calibration: " + (options.calibration_name.empty()
                                                    ? std::string("none (SI identity)")
                                                    : options.calibration_name));
  std::vector<ReportItem>& items = doc.items;

  // Static holds (needs a1 or the gyro for the detector).
  if (ch.accel[0] || ch.gyro) {
    calibration::HoldOptions ho;
    ho.detector.sample_rate_hz = tb.rate_hz;
    ho.detector.use_accel = ch.accel[0];
    ho.detector.use_gyro = ch.gyro;
    ho.refine_with_gyro = ch.gyro;
    auto holds = calibration::FindHolds(recording.samples, ch, ho);
    if (holds.ok()) {
      in.holds = std::move(*holds);
    } else {
      Note(&items, "Static detection failed: " + holds.status().message());
    }
  }
  for (std::size_t i = 0; i < in.holds.size(); ++i) {
    if (!in.longest || in.holds[i].samples > in.holds[*in.longest].samples) in.longest = i;
  }
  doc.header_lines.push_back(
      fmt::format("{} static holds detected{}.", in.holds.size(),
                  in.longest ? "; longest " + HoldText(in.holds[*in.longest]) : std::string()));

  // Positioning: the product's choice (as `accelpos solve`) and the streaming engines.
  std::vector<PositioningResult> results;
  std::optional<PositioningResult> sketch;
  std::string sketch_method;
  if (ch.accel[0] && ch.gyro) {
    const std::string trusted = session::TrustedMethod(recording);
    auto solved = session::SolveWithMethod(recording, calibration, trusted);
    if (solved.ok()) {
      results.push_back(solved->result);
      sketch = solved->result;
      sketch_method = trusted;
    } else {
      Note(&items, fmt::format("{} failed: {}", trusted, solved.status().message()));
    }
    session::SessionOptions so;
    so.engines = options.engines;
    so.estimate_every_samples = options.estimate_every_samples;
    TrackSink sink(options.engines);
    auto outcomes = session::RunSessionOnRecording(recording, calibration, so, &sink);
    Heading(&items, "Positioning");
    if (outcomes.ok()) {
      for (const auto& o : *outcomes) {
        if (o.status.ok()) {
          results.push_back(o.run.result);
          if (!sketch) {
            sketch = o.run.result;
            sketch_method = o.run.result.method;
          }
        } else {
          Note(&items,
               fmt::format("{}: {}", positioning::EngineKindName(o.engine), o.status.message()));
        }
      }
    } else {
      Note(&items, "Session pipeline failed: " + outcomes.status().message());
    }
    if (!results.empty()) {
      ReportItem table;
      table.table = ResultsTable(results);
      items.push_back(std::move(table));
    }
    std::string changes;
    for (const auto& c : sink.changes()) {
      if (c.to == positioning::ConvergenceState::kConverged) {
        changes += fmt::format("{}{} converged at t = {:.1f} s", changes.empty() ? "" : "; ",
                               positioning::EngineKindName(c.engine), c.t_s);
      }
    }
    const std::string suffix = fmt::format(
        "Streaming engines through the session pipeline (as a live server session), an "
        "estimate every {} samples{}.",
        options.estimate_every_samples, changes.empty() ? "" : "; " + changes);
    bool any = false;
    for (const auto& t : sink.tracks()) any = any || !t.t_s.empty();
    if (any) {
      for (auto& it : ConvergenceItems(sink.tracks(), suffix)) items.push_back(std::move(it));
    } else {
      Note(&items, "No streaming engine produced a valid estimate: convergence not drawn.");
    }
    if (sketch) {
      items.push_back(LinkSketchItem(
          *sketch, fmt::format("The link in a1's axes (origin A1): joint O at joint_in_a1 = "
                               "l/2 - r and A2 at l, from the {} result (the product's choice, "
                               "as `accelpos solve`).",
                               sketch_method)));
    }
  } else {
    Note(&items, "Positioning needs a1 and the gyro: convergence and link sketch not drawn.");
  }

  GyroNoiseSection(in, &items);
  FilterSection(in, &items);
  DensitySection(in, &items);
  ResidualSection(in, &items);
  return doc;
}

}  // namespace accelpos::report
