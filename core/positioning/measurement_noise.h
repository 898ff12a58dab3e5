#pragma once
// The measurement-noise covariance R of the two EKFs (positioning-math.md §5: the covariance
// of [dx, dy, sx − gx, sy − gy, omega_gyro] in a static period), validated and regularised
// once for both engines.
#include "core/common/eigen_types.h"
#include "core/common/status.h"

namespace accelpos::positioning {

// R must be finite and R + r_floor·I positive definite; messages start with `engine`.
Status ValidateMeasurementNoise(const Mat5& r, double r_floor, const char* engine);
// (R + Rᵀ)/2 + r_floor·I: the symmetric, floored R the filters use.
Mat5 RegularisedMeasurementNoise(const Mat5& r, double r_floor);
// W = L⁻¹ for R = L Lᵀ (Cholesky; R regularised, so positive definite): W y has unit,
// uncorrelated noise, so the EKFs can take the five measurements one scalar at a time
// (SequentialJosephUpdate, ekf_seed.h). Lower triangular.
Mat5 WhiteningOf(const Mat5& r);
// One sample's R: the filter's R plus the sample's calibration variance on the d and s channels
// (EngineSample::calibration_variance, (m/s²)²), and its whitening. False, with the outputs
// untouched, when the sample carries none: the filter keeps its own R and cached whitening.
bool SampleMeasurementNoise(const Mat5& r, const Vec4& calibration_variance, Mat5* r_sample,
                            Mat5* whitening);

}  // namespace accelpos::positioning
