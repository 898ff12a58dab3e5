#include "core/signal/static_detector.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>

namespace accelpos::signal {
namespace {

constexpr int kGyro = 0;
constexpr int kEncoder = 1;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

void Unpack(const Sample& s, std::array<double, StreamingStaticDetector::kChannels>* v) {
  (*v)[kGyro] = s.gyro;
  (*v)[kEncoder] = s.encoder_rad;
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    (*v)[2 + 2 * k] = s.accel[k].x();
    (*v)[3 + 2 * k] = s.accel[k].y();
  }
}

bool Finite(double x) { return std::isfinite(x); }

}  // namespace

int StaticDetectorOptions::window_samples() const {
  return static_cast<int>(std::lround(window_s * sample_rate_hz));
}

Status StaticDetectorOptions::Validate() const {
  if (!(sample_rate_hz > 0.0 && Finite(sample_rate_hz))) {
    return InvalidArgument("sample_rate_hz: must be > 0");
  }
  if (!(window_s > 0.0) || window_samples() < 3) {
    return InvalidArgument("window_s: must span at least 3 samples");
  }
  if (!use_accel && !use_gyro) return InvalidArgument("use_accel/use_gyro: enable at least one");
  if (accel_index < 0 || accel_index >= kMaxAccelerometers) {
    return InvalidArgument("accel_index: must be in [0, 8)");
  }
  if (!Finite(accel_noise_variance) || !Finite(gyro_noise_variance)) {
    return InvalidArgument("accel_noise_variance/gyro_noise_variance: must be finite");
  }
  const bool measure =
      (use_accel && accel_noise_variance <= 0.0) || (use_gyro && gyro_noise_variance <= 0.0);
  if (measure && !(noise_estimation_s >= window_s)) {
    return InvalidArgument("noise_estimation_s: must be >= window_s when a variance is measured");
  }
  if (!(accel_adc_step >= 0.0) || !(gyro_adc_step >= 0.0)) {
    return InvalidArgument("accel_adc_step/gyro_adc_step: must be >= 0");
  }
  if (!(enter_factor > 0.0)) return InvalidArgument("enter_factor: must be > 0");
  if (!(exit_factor >= enter_factor))
    return InvalidArgument("exit_factor: must be >= enter_factor");
  if (!(gyro_mean_threshold >= 0.0) || (gyro_mean_threshold > 0.0 && !use_gyro)) {
    return InvalidArgument("gyro_mean_threshold: must be >= 0 (and needs use_gyro)");
  }
  if (!(min_duration_s >= 0.0)) return InvalidArgument("min_duration_s: must be >= 0");
  return Status::Ok();
}

Result<StreamingStaticDetector> StreamingStaticDetector::Create(
    const StaticDetectorOptions& options, const ChannelSet& channels) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (options.use_gyro && !channels.gyro) {
    return FailedPrecondition("use_gyro: the recording has no 'gyro' column");
  }
  if (options.use_accel && !channels.accel[options.accel_index]) {
    return FailedPrecondition(fmt::format("accel_index: the recording has no '{}x' column",
                                          AccelName(options.accel_index)));
  }
  StreamingStaticDetector d;
  d.options_ = options;
  d.channels_ = channels;
  d.window_ = options.window_samples();
  d.accel_x_ = 2 + 2 * options.accel_index;
  d.accel_y_ = d.accel_x_ + 1;
  d.ring_.assign(d.window_, {});
  d.ring_t_.assign(d.window_, 0.0);
  const bool measure = (options.use_accel && options.accel_noise_variance <= 0.0) ||
                       (options.use_gyro && options.gyro_noise_variance <= 0.0);
  d.noise_target_ =
      measure ? std::max<std::int64_t>(
                    d.window_, std::llround(options.noise_estimation_s * options.sample_rate_hz))
              : 0;
  d.summary_.window_samples = d.window_;
  d.summary_.noise_measured = measure;
  return d;
}

void StreamingStaticDetector::RecomputeWindowSums() {
  const int n = static_cast<int>(std::min<std::int64_t>(count_, window_));
  const int oldest = count_ >= window_ ? write_ : 0;
  shift_ = ring_[oldest];
  sum_.fill(0.0);
  sum_sq_.fill(0.0);
  for (int i = 0; i < n; ++i) {
    const auto& v = ring_[i];
    for (int c = 0; c < kChannels; ++c) {
      const double d = v[c] - shift_[c];
      sum_[c] += d;
      sum_sq_[c] += d * d;
    }
  }
  since_recompute_ = 0;
}

double StreamingStaticDetector::WindowVariance(int c) const {
  const double n = window_;
  const double v = (sum_sq_[c] - sum_[c] * sum_[c] / n) / (n - 1.0);
  return std::max(v, 0.0);
}

void StreamingStaticDetector::OpenPeriod() {
  // The period begins W/2 samples after the oldest sample of the quiet window: the tail of a
  // motion may still be in the window's first half (a quintic's rate ∝ distance² averages to
  // a third of its start), the mirror of the end's back-off.
  open_ = true;
  const int keep = window_ - window_ / 2;
  period_begin_ = count_ - keep;
  const int first_slot = (write_ + window_ / 2) % window_;
  period_t_begin_ = ring_t_[first_slot];
  period_shift_ = ring_[first_slot];
  period_sum_.fill(0.0);
  for (int i = 0; i < keep; ++i) {
    const auto& v = ring_[(first_slot + i) % window_];
    for (int c = 0; c < kChannels; ++c) period_sum_[c] += v[c] - period_shift_[c];
  }
  period_count_ = keep;
}

bool StreamingStaticDetector::ClosePeriod(std::int64_t end_index, StaticPeriod* completed) {
  open_ = false;
  last_end_ = end_index;
  // Remove the samples after end_index (the newest count_ − 1 − end_index, all in the ring).
  const std::int64_t drop = count_ - 1 - end_index;
  std::array<double, kChannels> sum = period_sum_;
  for (std::int64_t i = 0; i < drop; ++i) {
    const int slot = static_cast<int>(((write_ - 1 - i) % window_ + window_) % window_);
    for (int c = 0; c < kChannels; ++c) sum[c] -= ring_[slot][c] - period_shift_[c];
  }
  const std::int64_t n = period_count_ - drop;
  if (n < 1) return false;
  const int end_slot = static_cast<int>(((write_ - 1 - drop) % window_ + window_) % window_);
  StaticPeriod p;
  p.begin_index = period_begin_;
  p.end_index = end_index;
  p.t_begin_s = period_t_begin_;
  p.t_end_s = ring_t_[end_slot];
  if (p.duration_s() < options_.min_duration_s) {
    ++summary_.rejected_short;
    return false;
  }
  const double inv_n = 1.0 / static_cast<double>(n);
  auto mean = [&](int c, bool present) {
    return present ? period_shift_[c] + sum[c] * inv_n : kNaN;
  };
  p.mean_gyro = mean(kGyro, channels_.gyro);
  p.mean_encoder_rad = mean(kEncoder, channels_.encoder);
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    p.mean_accel[k] =
        Vec2(mean(2 + 2 * k, channels_.accel[k]), mean(3 + 2 * k, channels_.accel[k]));
  }
  ++summary_.periods;
  have_reference_ = channels_.gyro;
  reference_gyro_ = p.mean_gyro;
  *completed = p;
  return true;
}

bool StreamingStaticDetector::Push(const Sample& sample, StaticPeriod* completed) {
  std::array<double, kChannels> v;
  Unpack(sample, &v);
  last_t_ = sample.t_s;
  ++summary_.samples;

  // Slide the window: remove the sample leaving it, add the new one.
  if (count_ == 0) shift_ = v;
  if (count_ >= window_) {
    const auto& old = ring_[write_];
    for (int c = 0; c < kChannels; ++c) {
      const double d = old[c] - shift_[c];
      sum_[c] -= d;
      sum_sq_[c] -= d * d;
    }
  }
  for (int c = 0; c < kChannels; ++c) {
    const double d = v[c] - shift_[c];
    sum_[c] += d;
    sum_sq_[c] += d * d;
  }
  ring_[write_] = v;
  ring_t_[write_] = sample.t_s;
  write_ = write_ + 1 == window_ ? 0 : write_ + 1;
  ++count_;
  if (++since_recompute_ >= window_ && count_ >= window_) RecomputeWindowSums();

  if (open_) {
    for (int c = 0; c < kChannels; ++c) period_sum_[c] += v[c] - period_shift_[c];
    ++period_count_;
  }

  if (!noise_ready_) {
    if (count_ <= noise_target_) {
      // Welford on the tested channels; the estimation period is assumed static, so it is
      // also the start of the first period.
      const std::array<double, 3> x = {v[accel_x_], v[accel_y_], v[kGyro]};
      const double n = static_cast<double>(count_);
      for (int c = 0; c < 3; ++c) {
        const double delta = x[c] - welford_mean_[c];
        welford_mean_[c] += delta / n;
        welford_m2_[c] += delta * (x[c] - welford_mean_[c]);
      }
      if (count_ == 1) {
        period_shift_ = v;
        period_sum_.fill(0.0);
        period_count_ = 1;
        period_begin_ = 0;
        period_t_begin_ = sample.t_s;
      } else {
        for (int c = 0; c < kChannels; ++c) period_sum_[c] += v[c] - period_shift_[c];
        ++period_count_;
      }
      if (count_ < noise_target_) return false;
    }
    const double n1 = std::max<double>(1.0, static_cast<double>(noise_target_ - 1));
    double accel_var = options_.accel_noise_variance;
    double gyro_var = options_.gyro_noise_variance;
    if (options_.use_accel && accel_var <= 0.0) accel_var = (welford_m2_[0] + welford_m2_[1]) / n1;
    if (options_.use_gyro && gyro_var <= 0.0) gyro_var = welford_m2_[2] / n1;
    accel_var = std::max(accel_var, 2.0 * 0.25 * options_.accel_adc_step * options_.accel_adc_step);
    gyro_var = std::max(gyro_var, 0.25 * options_.gyro_adc_step * options_.gyro_adc_step);
    summary_.accel_noise_variance = accel_var;
    summary_.gyro_noise_variance = gyro_var;
    accel_threshold_enter_ = options_.enter_factor * accel_var;
    accel_threshold_exit_ = options_.exit_factor * accel_var;
    gyro_threshold_enter_ = options_.enter_factor * gyro_var;
    gyro_threshold_exit_ = options_.exit_factor * gyro_var;
    noise_ready_ = true;
    if (noise_target_ > 0) {
      open_ = true;  // the estimation period is the first static period
      return false;
    }
  }
  if (count_ < window_) return false;

  const double accel_var =
      options_.use_accel ? WindowVariance(accel_x_) + WindowVariance(accel_y_) : 0.0;
  const double gyro_var = options_.use_gyro ? WindowVariance(kGyro) : 0.0;
  const bool mean_test = options_.gyro_mean_threshold > 0.0;
  const double window_mean_gyro = shift_[kGyro] + sum_[kGyro] / window_;
  if (open_) {
    const double period_mean_gyro =
        period_shift_[kGyro] + period_sum_[kGyro] / static_cast<double>(period_count_);
    const bool moving =
        (options_.use_accel && accel_var > accel_threshold_exit_) ||
        (options_.use_gyro && gyro_var > gyro_threshold_exit_) ||
        (mean_test && std::abs(window_mean_gyro - period_mean_gyro) > options_.gyro_mean_threshold);
    if (moving) {
      const std::int64_t end = count_ - 1 - window_ / 2;
      return ClosePeriod(std::max<std::int64_t>(end, period_begin_ - 1), completed);
    }
    return false;
  }
  const bool quiet = (!options_.use_accel || accel_var < accel_threshold_enter_) &&
                     (!options_.use_gyro || gyro_var < gyro_threshold_enter_) &&
                     (!mean_test || !have_reference_ ||
                      std::abs(window_mean_gyro - reference_gyro_) < options_.gyro_mean_threshold);
  if (quiet && count_ - window_ > last_end_) OpenPeriod();
  return false;
}

bool StreamingStaticDetector::Finish(StaticPeriod* completed) {
  if (!open_ && !(!noise_ready_ && count_ > 0 && noise_target_ > 0)) return false;
  if (!noise_ready_) {
    // Data shorter than the estimation period: all of it counts as one static period.
    summary_.message = "recording shorter than noise_estimation_s: taken as static";
  }
  return ClosePeriod(count_ - 1, completed);
}

Result<StaticDetectionResult> DetectStaticPeriods(const std::vector<Sample>& samples,
                                                  const ChannelSet& channels,
                                                  const StaticDetectorOptions& options) {
  ACCELPOS_ASSIGN_OR_RETURN(StreamingStaticDetector detector,
                            StreamingStaticDetector::Create(options, channels));
  StaticDetectionResult result;
  StaticPeriod period;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    const Sample& s = samples[i];
    if ((options.use_gyro && !std::isfinite(s.gyro)) ||
        (options.use_accel && !s.accel[options.accel_index].allFinite())) {
      return InvalidArgument(fmt::format("sample {}: tested channel not finite", i));
    }
    if (detector.Push(s, &period)) result.periods.push_back(period);
  }
  if (detector.Finish(&period)) result.periods.push_back(period);
  result.summary = detector.summary();
  if (result.summary.message.empty()) {
    result.summary.message = fmt::format("{} static periods ({} too short)", result.summary.periods,
                                         result.summary.rejected_short);
  }
  return result;
}

}  // namespace accelpos::signal
