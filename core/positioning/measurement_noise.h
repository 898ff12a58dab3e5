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

}  // namespace accelpos::positioning
