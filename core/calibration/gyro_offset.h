#pragma once
// Gyro offset by static averaging (positioning-math.md §6, seed Eq. 3-1), the Allan-based
// advice of how long a static recording must be for a given offset error, and fresh offsets
// (one per static period) giving the offset's drift over a recording.
//
// Advice: the error of a T-long average is about the Allan deviation at tau = T (exactly so
// for white noise; for flicker and random walk the ADEV is the standard measure of what
// averaging longer buys), so the required length is the smallest tau whose ADEV <= target.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/calibration/holds.h"
#include "core/common/recording.h"
#include "core/common/status.h"

namespace accelpos::calibration {

struct GyroOffsetOptions {
  HoldOptions holds;            // the static check
  double min_duration_s = 2.0;  // shorter recordings are refused
  // Share of the samples that must lie in static periods (a link that moved is refused).
  double min_static_fraction = 0.9;
  // Offset errors (raw units) for which the required averaging time is reported.
  std::vector<double> advice_targets = {1e-3, 3e-4, 1e-4};
  Status Validate() const;
};

struct AllanAdvice {
  double target = 0.0;               // raw units
  std::optional<double> required_s;  // none: not reachable within the recording
  double best_adev = 0.0;            // smallest ADEV seen, raw units
  double best_tau_s = 0.0;
};

struct GyroOffsetResult {
  double offset = 0.0;              // raw units (mean over the static samples)
  double offset_drift_per_s = 0.0;  // linear fit over the recording, raw units / s
  double offset_sigma = 0.0;        // ADEV at the recording's length (or std/sqrt(N))
  std::int64_t samples = 0;
  double duration_s = 0.0;
  std::vector<AllanAdvice> advice;
  std::vector<std::string> warnings;
  nlohmann::json Details() const;
};

// The whole recording must be static (FailedPrecondition otherwise, with the reason).
Result<GyroOffsetResult> EstimateGyroOffsetStatic(const std::vector<Sample>& samples,
                                                  const ChannelSet& channels,
                                                  const GyroOffsetOptions& options);

// One fresh offset per hold and the drift they show.
struct FreshOffsets {
  std::vector<double> t_s;     // hold middles
  std::vector<double> offset;  // raw units
  double offset_at_t0 = 0.0;   // weighted linear fit offset + drift * t
  double drift_per_s = 0.0;
  double spread = 0.0;  // standard deviation of the holds' offsets about the fit
};
Result<FreshOffsets> FreshOffsetsFromHolds(const std::vector<Hold>& holds);

}  // namespace accelpos::calibration
