#pragma once
// Static-period detector (positioning-math.md §6: "variance of an accelerometer signal in a
// sliding window below a threshold marks static periods; average the gyro there for a fresh
// offset").
//
// Test statistics, over a sliding window of W samples: the accelerometer's variance
// var(ax) + var(ay) of one sensor (the trace of its 2x2 covariance: invariant to the sensor's
// orientation, valid in raw or SI units) and the gyro's variance. Running shifted sums per
// channel, O(1) per sample; every W samples the window sums are recomputed from the ring
// buffer so that rounding cannot accumulate (numerically safe for hour-long recordings).
//
// Thresholds are multiples of the static noise variance: given (datasheet), or measured on
// the first `noise_estimation_s` of the data, which must be static (every scenario and the
// seed's procedure start with a 2.5-4 s hold). The noise variance is floored at the ADC's
// worst-case quantisation variance (step²/4: a constant sitting on a code edge with little
// noise reads two codes half the time each), because with 14-bit sampling the accelerometer
// noise (~0.3 mV rms) is below one step (1.22 mV) and its apparent variance depends on where
// the reading falls between codes, i.e. on the link angle of the hold.
//
// Hysteresis: a period opens when both variances fall below enter_factor × noise and closes
// when either rises above exit_factor × noise. Boundaries (choice, symmetric): a period begins
// W/2 samples after the start of the first quiet window (a motion's tail may linger in the
// window's first half) and ends W/2 samples before the sample whose window first exceeded
// the exit threshold (the onset lies somewhere in that window). Periods shorter
// than min_duration_s are dropped. Streaming emits a period when it ends; the batch function
// runs the same code over a whole recording.

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "core/common/eigen_types.h"
#include "core/common/recording.h"
#include "core/common/status.h"

namespace accelpos::signal {

struct StaticDetectorOptions {
  double sample_rate_hz = 1000.0;
  double window_s = 0.25;
  bool use_accel = true;  // test the accelerometer's variance
  int accel_index = 0;    // which accelerometer (0 = a1)
  bool use_gyro = true;   // test the gyro's variance
  // Static noise variances in the input units² (accel: var(x) + var(y)). <= 0: measured on
  // the first noise_estimation_s of data.
  double accel_noise_variance = 0.0;
  double gyro_noise_variance = 0.0;
  double noise_estimation_s = 1.0;
  // ADC steps in the input units (0: no floor). The noise variance is floored at step²/4 per
  // axis.
  double accel_adc_step = 0.0;
  double gyro_adc_step = 0.0;
  // Window variances of white noise scatter by ~sqrt(2/dof); with W = 250 samples of
  // 50-80 Hz band-limited noise (dof ~ 30-40), 3× is > 5 sigma above the mean.
  double enter_factor = 3.0;
  double exit_factor = 6.0;  // > enter_factor (hysteresis)
  double min_duration_s = 0.5;
  // Mean-shift test of the gyro (input units, 0: off): static also needs the window's gyro
  // mean within this of the reference offset (the open period's running mean; between
  // periods, the last period's mean). The variance alone reacts late to the gentle onset of
  // a minimum-jerk move (rate ∝ t²: ~1/9 of the move's duration); the mean reacts at a
  // rate of a few σ of the window mean. Choose ≈ 5 × density/sqrt(2·window_s) plus the
  // periodic error's amplitude.
  double gyro_mean_threshold = 0.0;

  int window_samples() const;
  Status Validate() const;
};

struct StaticPeriod {
  std::int64_t begin_index = 0;  // inclusive
  std::int64_t end_index = 0;    // inclusive
  double t_begin_s = 0.0;
  double t_end_s = 0.0;
  std::int64_t samples() const { return end_index - begin_index + 1; }
  double duration_s() const { return t_end_s - t_begin_s; }
  // Means over the period, input units (NaN for absent channels).
  double mean_gyro = 0.0;  // gyro raw: a fresh offset (the link is still)
  double mean_encoder_rad = 0.0;
  std::array<Vec2, kMaxAccelerometers> mean_accel{};
};

struct StaticDetectorSummary {
  int window_samples = 0;
  double accel_noise_variance = 0.0;  // after the floor
  double gyro_noise_variance = 0.0;
  bool noise_measured = false;  // from the data (not given)
  std::int64_t samples = 0;
  int periods = 0;
  int rejected_short = 0;  // closed periods shorter than min_duration_s
  std::string message;
};

// Streaming detector. Push() costs O(1) amortised and never allocates.
class StreamingStaticDetector {
 public:
  // `channels`: which Sample fields are present (the means of absent ones are NaN).
  static Result<StreamingStaticDetector> Create(const StaticDetectorOptions& options,
                                                const ChannelSet& channels);

  // True when a static period ended with this sample (written to *completed). Samples must
  // arrive in time order; absent channels may hold NaN.
  bool Push(const Sample& sample, StaticPeriod* completed);
  // Closes an open period at the last sample pushed (end of data). True when one was emitted.
  bool Finish(StaticPeriod* completed);
  bool in_static() const { return open_; }
  // Thresholds are valid once the noise estimation is over.
  bool noise_ready() const { return noise_ready_; }
  const StaticDetectorSummary& summary() const { return summary_; }

  // Channel layout of the ring: gyro, encoder, then x/y of each accelerometer.
  static constexpr int kChannels = 2 + 2 * kMaxAccelerometers;

 private:
  StreamingStaticDetector() = default;
  void RecomputeWindowSums();
  void OpenPeriod();
  bool ClosePeriod(std::int64_t end_index, StaticPeriod* completed);
  double WindowVariance(int channel) const;

  StaticDetectorOptions options_;
  ChannelSet channels_;
  int window_ = 0;
  int accel_x_ = 0, accel_y_ = 0;                    // ring channels of the tested accelerometer
  std::vector<std::array<double, kChannels>> ring_;  // window_ samples
  std::vector<double> ring_t_;                       // times of the ring's samples
  int write_ = 0;
  std::int64_t count_ = 0;
  int since_recompute_ = 0;
  std::array<double, kChannels> shift_{};   // reference values of the shifted sums
  std::array<double, kChannels> sum_{};     // window Σ(x − shift)
  std::array<double, kChannels> sum_sq_{};  // window Σ(x − shift)²
  // Noise estimation (Welford on the first samples).
  bool noise_ready_ = false;
  std::int64_t noise_target_ = 0;
  std::array<double, 3> welford_mean_{}, welford_m2_{};
  double accel_threshold_enter_ = 0.0, accel_threshold_exit_ = 0.0;
  double gyro_threshold_enter_ = 0.0, gyro_threshold_exit_ = 0.0;
  // The open period.
  bool open_ = false;
  std::int64_t period_begin_ = 0;
  double period_t_begin_ = 0.0;
  std::array<double, kChannels> period_shift_{};
  std::array<double, kChannels> period_sum_{};
  std::int64_t period_count_ = 0;
  std::int64_t last_end_ = -1;
  bool have_reference_ = false;
  double reference_gyro_ =
      0.0;  // last period's mean gyro  // end of the last closed period (periods never overlap)
  // Times of the last window_/2 + 1 samples' are in ring_t_; the last sample's time:
  double last_t_ = 0.0;
  StaticDetectorSummary summary_;
};

struct StaticDetectionResult {
  std::vector<StaticPeriod> periods;
  StaticDetectorSummary summary;
};

// Whole recording (the streaming detector over every sample, then Finish()).
Result<StaticDetectionResult> DetectStaticPeriods(const std::vector<Sample>& samples,
                                                  const ChannelSet& channels,
                                                  const StaticDetectorOptions& options);

}  // namespace accelpos::signal
