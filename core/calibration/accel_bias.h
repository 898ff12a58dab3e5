#pragma once
// Accelerometer zero-g bias from the 8-orientation, two-face procedure (positioning-math.md
// §7; seed Chapter 4). The sensor lies flat on a table in 8 orientations 45° apart, then
// upside down: 16 holds per place, the first 8 face up, the next 8 face down (the order of
// the procedure: in-plane readings cannot tell the faces apart). On a table tilted by a
// small angle each in-plane axis reads O + A cos(phi − phi0) + c·az; each face is fitted
// separately and the bias is the mean of the two faces' offsets (the c·az term, ≈ ±1 % of S,
// changes sign with the face and cancels).
//
// Two estimators per axis and face: the seed's mean of peak and valley, and the least-squares
// fit of O + a cos phi + b sin phi with phi the nominal orientation j·45° (orientation errors
// of ±0.5° move the fitted O by < A·0.5°·... i.e. nanovolts for A ~ 1 mV). The fit's
// amplitude sqrt(a² + b²), read through |S_ii|, gives the table tilt.

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/calibration/holds.h"
#include "core/common/eigen_types.h"
#include "core/common/status.h"

namespace accelpos::calibration {

struct AccelBiasOptions {
  int orientations = 8;  // per face
  // |S_ii| (raw units per g) to express the fitted amplitude as a tilt; 0.145 V/g nominal.
  double abs_sensitivity_per_g = 0.145;
  double adc_step = 0.0;  // raw units (LSB); enters sigma as LSB/sqrt(12) per hold
  Status Validate() const;
};

struct FaceFit {
  Vec2 offset_fit = Vec2::Zero();          // O per axis, least squares
  Vec2 offset_peak_valley = Vec2::Zero();  // (max + min) / 2 per axis
  Vec2 amplitude = Vec2::Zero();           // A per axis, raw units
  Vec2 phase_rad = Vec2::Zero();           // phi0 per axis
  Vec2 residual_rms = Vec2::Zero();        // fit residual, raw units
};

struct AccelBiasResult {
  int accel_index = 0;
  FaceFit up, down;
  Vec2 bias_fit = Vec2::Zero();           // mean of the faces (the reported bias)
  Vec2 bias_peak_valley = Vec2::Zero();   // the seed's estimator
  Vec2 bias_face_up_only = Vec2::Zero();  // for comparison: biased by c·az
  Vec2 bias_sigma = Vec2::Zero();
  double tilt_rad = 0.0;              // table tilt revealed by the fitted amplitudes
  double face_difference_norm = 0.0;  // |O_up − O_down|: 2·c·az plus noise
  std::int64_t samples = 0;
  std::vector<std::string> warnings;
  nlohmann::json Details() const;
};

// `holds`: exactly 2·orientations holds in procedure order (first face up).
Result<AccelBiasResult> EstimateAccelBias8Orient(const std::vector<Hold>& holds, int accel_index,
                                                 const AccelBiasOptions& options);

}  // namespace accelpos::calibration
