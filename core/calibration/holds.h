#pragma once
// Static holds shared by the calibration procedures (positioning-math.md §6, §7, §11): the
// static detector's periods (core/signal/static_detector.h), trimmed at both ends, with each
// channel's mean, per-axis variance and effective sample count, and the gyro's link angle
// at every hold integrated with *fresh offsets* (the offset between two holds is interpolated
// linearly between their gyro means, so a stale stored offset does not leak into the angles).

#include <array>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/eigen_types.h"
#include "core/common/recording.h"
#include "core/common/status.h"
#include "core/signal/static_detector.h"

namespace accelpos::calibration {

struct Hold {
  std::int64_t begin_index = 0, end_index = 0;  // inclusive, after trimming
  double t_begin_s = 0.0, t_end_s = 0.0;
  std::int64_t samples = 0;
  double mean_gyro = 0.0;         // raw units (a fresh gyro offset: the link is still)
  double var_gyro = 0.0;          // raw units²
  double mean_encoder_rad = 0.0;  // NaN without an encoder
  std::array<Vec2, kMaxAccelerometers> mean_accel{};  // raw units, each sensor's axes
  std::array<Vec2, kMaxAccelerometers> var_accel{};   // per-axis sample variance, raw²
  // Effective samples of the accelerometer mean (lag-1 autocorrelation rho of a1's x axis:
  // N (1 − rho) / (1 + rho), an AR(1) approximation of the sensors' 50 Hz low-pass).
  double accel_effective_samples = 0.0;
  // The same for the gyro's mean (its own lag-1 autocorrelation; the gyro's 80 Hz pole
  // differs from the accelerometers' 50 Hz one). 0 without a gyro.
  double gyro_effective_samples = 0.0;
  // Link angle from the gyro, rad, cumulative from the first hold (0 there); NaN until
  // IntegrateGyroAngles() ran.
  double gyro_angle_rad = 0.0;
  double t_mid_s() const { return 0.5 * (t_begin_s + t_end_s); }
};

struct HoldOptions {
  signal::StaticDetectorOptions detector;  // sample_rate_hz is set from the data
  double edge_trim_s = 0.1;     // dropped at both ends (the detector's boundaries are ±W/2)
  double min_duration_s = 1.0;  // after trimming
  // Mean-shift refinement (gyro present): the variance test misses the slow start and end of
  // a smooth move (a min-jerk rate grows like t²), so detected periods run up to ~1 s into
  // the motion. Each period is cut where a refine_window_s moving mean of the gyro leaves the
  // period core's mean by more than refine_sigmas standard deviations of such means (measured
  // in the core, the middle half of the period).
  bool refine_with_gyro = true;
  double refine_window_s = 0.1;
  double refine_sigmas = 5.0;
  Status Validate() const;
};

// Mean sample rate from the time stamps; InvalidArgument for < 2 samples or a bad time base.
Result<double> SampleRateHz(const std::vector<Sample>& samples);

// Static detector + trimming + statistics. An empty list is not an error (callers decide).
Result<std::vector<Hold>> FindHolds(const std::vector<Sample>& samples, const ChannelSet& channels,
                                    const HoldOptions& options);
// The statistics over given index ranges (inclusive), e.g. the simulator's truth segments.
Result<std::vector<Hold>> HoldsFromRanges(
    const std::vector<Sample>& samples, const ChannelSet& channels,
    const std::vector<std::pair<std::int64_t, std::int64_t>>& ranges);
// Index range of [t0_s, t1_s] (for truth segments in tests and tools).
std::pair<std::int64_t, std::int64_t> IndexRange(const std::vector<Sample>& samples, double t0_s,
                                                 double t1_s);

// Fills Hold::gyro_angle_rad: Σ (V − O(t)) dt / sensitivity between consecutive holds
// (trapezoid, from the middle of one hold to the middle of the next), O(t) linear between
// the two holds' gyro means.
Status IntegrateGyroAngles(const std::vector<Sample>& samples, double sensitivity_per_rad_s,
                           std::vector<Hold>* holds);

nlohmann::json HoldsJson(const std::vector<Hold>& holds, const ChannelSet& channels);

}  // namespace accelpos::calibration
