#pragma once
// Gyro sensitivity against an encoder (positioning-math.md §6, seed Eq. 3-3, 3-6).
//
// Encoder moves: every static–rotate–static move gives S = Σ (V − O(t)) dt / Δθ_encoder,
// the sum running from the middle of one hold to the middle of the next and O(t) the
// fresh offsets of the two holds interpolated linearly (so a stale offset does not enter).
// Reported: mean and spread (sample std) as ±% of the mean, like the seed (34 tests, ±2.12 %).
//
// Sweeps (no holds, e.g. a motor sweeping back and forth): over consecutive windows of
// window_s, regress the encoder increment on the gyro integral and the window length,
//   Δθ_enc = a·∫V dt + b·T  ⇔  V = O + S·omega with S = 1/a, O = −b/a,
// i.e. the offset is estimated jointly. Stability: the same regression on each fifth.

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/calibration/holds.h"
#include "core/common/recording.h"
#include "core/common/status.h"

namespace accelpos::calibration {

struct EncoderMovesOptions {
  HoldOptions holds;
  double min_rotation_rad = 0.5;  // smaller encoder steps are not moves (refused, reason given)
  // A sample with |V − O| >= saturation_raw is saturated and its move refused (<= 0: off).
  double saturation_raw = 0.0;
  int min_moves = 1;
  Status Validate() const;
};

struct EncoderMove {
  int first_hold = 0;
  double t_begin_s = 0.0, t_end_s = 0.0;
  double encoder_angle_rad = 0.0;
  double sensitivity_per_rad_s = 0.0;  // raw units per rad/s
  bool accepted = false;
  std::string reason;
};

struct GyroSensitivityResult {
  std::string method;  // "encoder-moves" or "encoder-sweep-regression"
  double sensitivity_per_rad_s = 0.0;
  double sensitivity_sigma = 0.0;  // standard error of the mean (moves) / of the fit
  double spread_percent = 0.0;     // moves: std/mean; sweeps: std of the fifths / mean
  double offset = 0.0;             // sweeps: the jointly estimated offset (raw units)
  std::int64_t samples = 0;
  std::vector<EncoderMove> moves;
  std::vector<double> fifths;  // sweeps: sensitivity per fifth of the recording
  double max_fifth_deviation_percent = 0.0;
  double residual_rms_rad = 0.0;  // sweeps: rms of Δθ_enc − fit
  int windows = 0;
  std::vector<std::string> warnings;
  nlohmann::json Details() const;
};

Result<GyroSensitivityResult> EstimateGyroSensitivityFromMoves(const std::vector<Sample>& samples,
                                                               const ChannelSet& channels,
                                                               const EncoderMovesOptions& options);

struct SweepRegressionOptions {
  double window_s = 0.5;
  // Windows whose encoder increment is below this are dropped (no information on S).
  double min_window_angle_rad = 0.0;
  double saturation_raw = 0.0;  // windows with a saturated sample are dropped (<= 0: off)
  int min_windows = 20;
  Status Validate() const;
};

Result<GyroSensitivityResult> EstimateGyroSensitivityFromSweeps(
    const std::vector<Sample>& samples, const ChannelSet& channels,
    const SweepRegressionOptions& options);

}  // namespace accelpos::calibration
