#pragma once
// Integral correction of the gyro offset from cw/ccw pairs of equal angles
// (positioning-math.md §6, seed Eq. 3-4, 3-5):
//   dO = [Σ_cw (V − O) + Σ_ccw (V − O)] / (N + M),   O_accurate = O + dO,
// N, M the sample counts of the two rotations. Over a pair the rate integrates to
// θ − θ = 0, so every included sample contributes only the offset error: the sums may (and,
// choice, do) extend into the static holds on both sides, which makes the result insensitive
// to where exactly a rotation starts (missing 1 µrad of a rotation would bias dO by ~0.2 mV at
// 1 kHz with ~6000 samples).
//
// Segmentation: the static detector (core/signal/static_detector.h) finds the holds; rotation
// i runs from the middle of hold i to the middle of hold i + 1 (static_margin_fraction = 0.5).
// Consecutive rotations of opposite sign form a pair; with an encoder the two angles
// (difference of the encoder means of the holds) must agree within max_angle_mismatch_rad,
// otherwise within max_gyro_angle_mismatch_fraction of the gyro angles; other pairs are
// refused with a reason.

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/recording.h"
#include "core/common/status.h"
#include "core/signal/static_detector.h"

namespace accelpos::calibration {

struct IntegralCorrectionOptions {
  signal::StaticDetectorOptions static_detector;
  double offset = 0.0;                  // O, gyro raw units (at t = 0)
  double offset_drift_per_s = 0.0;      // O(t) = offset + drift·t (the stored model)
  double sensitivity_per_rad_s = 1.0;   // for the gyro angles only (reported, sign checks)
  double static_margin_fraction = 0.5;  // share of each neighbouring hold a rotation includes
  double min_rotation_rad = 0.1;        // smaller gyro angles are not rotations (skipped)
  // Encoder check: |θ_cw + θ_ccw| ≤ this. Default: two steps of a 10-bit encoder.
  double max_angle_mismatch_rad = 2.0 * 6.283185307179586 / 1024.0;
  // Without an encoder: |θ_cw + θ_ccw| ≤ fraction × max(|θ_cw|, |θ_ccw|) from the gyro.
  double max_gyro_angle_mismatch_fraction = 0.05;
  bool require_encoder = false;
  Status Validate() const;
};

struct RotationSegment {
  std::int64_t begin_index = 0, end_index = 0;  // inclusive
  double t_begin_s = 0.0, t_end_s = 0.0;
  std::int64_t samples = 0;
  double sum_v_minus_o = 0.0;      // Σ (V − O(t)), raw units
  double gyro_angle_rad = 0.0;     // Σ (V − O)/(S·rate)
  double encoder_angle_rad = 0.0;  // NaN without an encoder
};

struct IntegralCorrectionPair {
  int first = 0, second = 0;        // indices into rotations
  double d_offset = 0.0;            // Eq. 3-5, raw units
  double angle_mismatch_rad = 0.0;  // θ_first + θ_second (encoder, else gyro)
  bool accepted = false;
  std::string reason;  // why refused
};

struct IntegralCorrectionSummary {
  int static_periods = 0;
  int rotations = 0;
  int pairs_accepted = 0;
  int pairs_refused = 0;
  bool ok = false;  // at least one accepted pair
  std::string message;
};

struct IntegralCorrectionResult {
  std::vector<signal::StaticPeriod> static_periods;
  std::vector<RotationSegment> rotations;
  std::vector<IntegralCorrectionPair> pairs;  // accepted and refused
  double d_offset = 0.0;         // pooled over the accepted pairs: ΣΣ(V − O) / Σ(N + M)
  double offset_accurate = 0.0;  // O + dO
  double d_offset_spread = 0.0;  // sample standard deviation of the pairs' dO (0 for one)
  std::int64_t samples_used = 0;
  IntegralCorrectionSummary summary;
  // For Provenance::details: segments, angles, per-pair values.
  nlohmann::json Details() const;
};

// Eq. 3-5 on two given segments of raw gyro values with a constant offset.
double IntegralOffsetCorrection(const std::vector<double>& cw_raw,
                                const std::vector<double>& ccw_raw, double offset);

// FailedPrecondition when no pair is accepted (the result's reasons are in the message).
Result<IntegralCorrectionResult> ComputeIntegralCorrection(
    const std::vector<Sample>& samples, const ChannelSet& channels,
    const IntegralCorrectionOptions& options);

}  // namespace accelpos::calibration
