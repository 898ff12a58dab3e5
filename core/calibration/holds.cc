#include "core/calibration/holds.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

namespace accelpos::calibration {

Status HoldOptions::Validate() const {
  if (!(edge_trim_s >= 0.0)) return InvalidArgument("edge_trim_s: must be >= 0");
  if (!(min_duration_s > 0.0)) return InvalidArgument("min_duration_s: must be > 0");
  return Status::Ok();
}

Result<double> SampleRateHz(const std::vector<Sample>& samples) {
  if (samples.size() < 2) return InvalidArgument("recording: fewer than 2 samples");
  const double span = samples.back().t_s - samples.front().t_s;
  if (!(span > 0.0)) return InvalidArgument("recording: time stamps do not increase");
  return static_cast<double>(samples.size() - 1) / span;
}

std::pair<std::int64_t, std::int64_t> IndexRange(const std::vector<Sample>& samples, double t0_s,
                                                 double t1_s) {
  std::int64_t b = 0, e = static_cast<std::int64_t>(samples.size()) - 1;
  while (b <= e && samples[static_cast<std::size_t>(b)].t_s < t0_s) ++b;
  while (e >= b && samples[static_cast<std::size_t>(e)].t_s > t1_s) --e;
  return {b, e};
}

namespace {

Hold Statistics(const std::vector<Sample>& samples, const ChannelSet& channels, std::int64_t b,
                std::int64_t e) {
  Hold h;
  h.begin_index = b;
  h.end_index = e;
  h.t_begin_s = samples[static_cast<std::size_t>(b)].t_s;
  h.t_end_s = samples[static_cast<std::size_t>(e)].t_s;
  h.samples = e - b + 1;
  const double n = static_cast<double>(h.samples);
  // Shifted sums (shift = first sample) keep the variance exact for volt-level means.
  const Sample& s0 = samples[static_cast<std::size_t>(b)];
  double g = 0, g2 = 0, enc = 0;
  std::array<Vec2, kMaxAccelerometers> a{}, a2{};
  for (auto& v : a) v.setZero();
  for (auto& v : a2) v.setZero();
  for (std::int64_t i = b; i <= e; ++i) {
    const Sample& s = samples[static_cast<std::size_t>(i)];
    if (channels.gyro) {
      g += s.gyro - s0.gyro;
      g2 += (s.gyro - s0.gyro) * (s.gyro - s0.gyro);
    }
    if (channels.encoder) enc += s.encoder_rad;
    for (int k = 0; k < kMaxAccelerometers; ++k) {
      if (!channels.accel[k]) continue;
      const Vec2 d = s.accel[k] - s0.accel[k];
      a[k] += d;
      a2[k] += d.cwiseProduct(d);
    }
  }
  h.mean_gyro = channels.gyro ? s0.gyro + g / n : Sample::kAbsent;
  h.var_gyro = channels.gyro && n > 1 ? (g2 - g * g / n) / (n - 1) : 0.0;
  h.mean_encoder_rad = channels.encoder ? enc / n : Sample::kAbsent;
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (!channels.accel[k]) {
      h.mean_accel[k].setConstant(Sample::kAbsent);
      h.var_accel[k].setZero();
      continue;
    }
    h.mean_accel[k] = s0.accel[k] + a[k] / n;
    h.var_accel[k] =
        n > 1 ? ((a2[k] - a[k].cwiseProduct(a[k]) / n) / (n - 1)).eval() : Vec2::Zero().eval();
  }
  // Lag-1 autocorrelation of the first accelerometer's x axis (else of the gyro).
  int k0 = -1;
  for (int k = 0; k < kMaxAccelerometers && k0 < 0; ++k) {
    if (channels.accel[k]) k0 = k;
  }
  double num = 0.0, den = 0.0;
  const double mean = k0 >= 0 ? h.mean_accel[k0].x() : h.mean_gyro;
  for (std::int64_t i = b; i <= e; ++i) {
    const Sample& s = samples[static_cast<std::size_t>(i)];
    const double x = (k0 >= 0 ? s.accel[k0].x() : s.gyro) - mean;
    den += x * x;
    if (i > b) {
      const Sample& p = samples[static_cast<std::size_t>(i - 1)];
      num += x * ((k0 >= 0 ? p.accel[k0].x() : p.gyro) - mean);
    }
  }
  double rho = den > 0.0 ? num / den : 0.0;
  rho = std::clamp(rho, 0.0, 0.999);
  h.accel_effective_samples = std::max(1.0, n * (1.0 - rho) / (1.0 + rho));
  if (channels.gyro) {
    double gnum = 0.0, gden = 0.0;
    for (std::int64_t i = b; i <= e; ++i) {
      const double x = samples[static_cast<std::size_t>(i)].gyro - h.mean_gyro;
      gden += x * x;
      if (i > b) gnum += x * (samples[static_cast<std::size_t>(i - 1)].gyro - h.mean_gyro);
    }
    const double grho = std::clamp(gden > 0.0 ? gnum / gden : 0.0, 0.0, 0.999);
    h.gyro_effective_samples = std::max(1.0, n * (1.0 - grho) / (1.0 + grho));
  }
  h.gyro_angle_rad = Sample::kAbsent;
  return h;
}

// See HoldOptions::refine_with_gyro.
void RefineWithGyro(const std::vector<Sample>& samples, std::int64_t w, const HoldOptions& options,
                    std::int64_t* b, std::int64_t* e) {
  const std::int64_t n = *e - *b + 1;
  const std::int64_t core_b = *b + n / 4, core_e = *e - n / 4;
  if (core_e - core_b + 1 < 5 * w) return;  // too short to measure the window noise
  const double shift = samples[static_cast<std::size_t>(*b)].gyro;
  std::vector<double> prefix(static_cast<std::size_t>(n + 1), 0.0);
  for (std::int64_t i = 0; i < n; ++i) {
    prefix[static_cast<std::size_t>(i + 1)] = prefix[static_cast<std::size_t>(i)] +
                                              samples[static_cast<std::size_t>(*b + i)].gyro -
                                              shift;
  }
  auto mean = [&](std::int64_t from, std::int64_t count) {  // absolute index, samples
    const auto lo = static_cast<std::size_t>(from - *b), hi = lo + static_cast<std::size_t>(count);
    return (prefix[hi] - prefix[lo]) / static_cast<double>(count);
  };
  const double m = mean(core_b, core_e - core_b + 1);
  double ss = 0.0;
  int windows = 0;
  for (std::int64_t i = core_b; i + w - 1 <= core_e; i += w, ++windows) {
    ss += (mean(i, w) - m) * (mean(i, w) - m);
  }
  const double sigma = std::sqrt(ss / std::max(1, windows - 1));
  const double limit = options.refine_sigmas * std::max(sigma, 1e-12);
  std::int64_t new_e = *e, new_b = *b;
  for (std::int64_t i = core_e + 1; i + w - 1 <= *e; ++i) {
    if (std::abs(mean(i, w) - m) > limit) {
      new_e = i;  // the window starting here already moved
      break;
    }
  }
  for (std::int64_t i = core_b - 1; i - w + 1 >= *b; --i) {
    if (std::abs(mean(i - w + 1, w) - m) > limit) {
      new_b = i;
      break;
    }
  }
  *b = new_b;
  *e = new_e;
}

}  // namespace

Result<std::vector<Hold>> HoldsFromRanges(
    const std::vector<Sample>& samples, const ChannelSet& channels,
    const std::vector<std::pair<std::int64_t, std::int64_t>>& ranges) {
  std::vector<Hold> out;
  const auto n = static_cast<std::int64_t>(samples.size());
  for (std::size_t i = 0; i < ranges.size(); ++i) {
    const auto [b, e] = ranges[i];
    if (b < 0 || e >= n || e < b) {
      return InvalidArgument(fmt::format("ranges[{}]: [{}, {}] outside the recording", i, b, e));
    }
    out.push_back(Statistics(samples, channels, b, e));
  }
  return out;
}

Result<std::vector<Hold>> FindHolds(const std::vector<Sample>& samples, const ChannelSet& channels,
                                    const HoldOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_ASSIGN_OR_RETURN(const double rate_hz, SampleRateHz(samples));
  signal::StaticDetectorOptions det = options.detector;
  det.sample_rate_hz = rate_hz;
  if (channels.AccelCount() == 0) det.use_accel = false;
  if (!channels.gyro) det.use_gyro = false;
  ACCELPOS_ASSIGN_OR_RETURN(auto detected, signal::DetectStaticPeriods(samples, channels, det));
  const auto trim = static_cast<std::int64_t>(std::llround(options.edge_trim_s * rate_hz));
  const auto min_n = static_cast<std::int64_t>(std::llround(options.min_duration_s * rate_hz));
  std::vector<std::pair<std::int64_t, std::int64_t>> ranges;
  const auto w = std::max<std::int64_t>(2, std::llround(options.refine_window_s * rate_hz));
  for (const auto& p : detected.periods) {
    std::int64_t b0 = p.begin_index, e0 = p.end_index;
    if (options.refine_with_gyro && channels.gyro) RefineWithGyro(samples, w, options, &b0, &e0);
    const std::int64_t b = b0 + trim, e = e0 - trim;
    if (e - b + 1 >= min_n) ranges.emplace_back(b, e);
  }
  return HoldsFromRanges(samples, channels, ranges);
}

Status IntegrateGyroAngles(const std::vector<Sample>& samples, double sensitivity_per_rad_s,
                           std::vector<Hold>* holds) {
  if (!(std::abs(sensitivity_per_rad_s) > 0.0)) {
    return InvalidArgument("gyro sensitivity_per_rad_s: must be non-zero");
  }
  if (holds->empty()) return Status::Ok();
  (*holds)[0].gyro_angle_rad = 0.0;
  for (std::size_t j = 1; j < holds->size(); ++j) {
    const Hold& a = (*holds)[j - 1];
    Hold& h = (*holds)[j];
    const std::int64_t b = (a.begin_index + a.end_index) / 2, e = (h.begin_index + h.end_index) / 2;
    const double ta = a.t_mid_s(), tb = h.t_mid_s();
    double sum = 0.0;
    for (std::int64_t i = b; i < e; ++i) {
      const Sample& s0 = samples[static_cast<std::size_t>(i)];
      const Sample& s1 = samples[static_cast<std::size_t>(i + 1)];
      const double o0 = a.mean_gyro + (h.mean_gyro - a.mean_gyro) * (s0.t_s - ta) / (tb - ta);
      const double o1 = a.mean_gyro + (h.mean_gyro - a.mean_gyro) * (s1.t_s - ta) / (tb - ta);
      sum += 0.5 * ((s0.gyro - o0) + (s1.gyro - o1)) * (s1.t_s - s0.t_s);
    }
    h.gyro_angle_rad = a.gyro_angle_rad + sum / sensitivity_per_rad_s;
  }
  return Status::Ok();
}

nlohmann::json HoldsJson(const std::vector<Hold>& holds, const ChannelSet& channels) {
  nlohmann::json out = nlohmann::json::array();
  for (const Hold& h : holds) {
    nlohmann::json j = {{"t_begin_s", h.t_begin_s}, {"t_end_s", h.t_end_s}, {"samples", h.samples}};
    if (channels.gyro) j["mean_gyro"] = h.mean_gyro;
    if (std::isfinite(h.gyro_angle_rad)) j["gyro_angle_rad"] = h.gyro_angle_rad;
    if (channels.encoder) j["mean_encoder_rad"] = h.mean_encoder_rad;
    for (int k = 0; k < kMaxAccelerometers; ++k) {
      if (channels.accel[k]) j["mean_" + AccelName(k)] = {h.mean_accel[k].x(), h.mean_accel[k].y()};
    }
    out.push_back(std::move(j));
  }
  return out;
}

}  // namespace accelpos::calibration
