#pragma once
// Dual-position accelerometer sensitivities (positioning-math.md §7, seed Chapter 4), online:
// every new static hold pairs with every previous one. For holds i < j with reading
// directions theta and theta + Dtheta in the sensor's frame, Dtheta = −(psi_j − psi_i), the
// link angle step from the gyro (§2: the reading turns against the link).
//   D = [V_i − O, V_j − O],  G = [[cos θ, cos(θ+Δ)], [sin θ, sin(θ+Δ)]],  S = D G⁻¹,
//   tan θ = (D12 − D11 cos Δ − D21 sin Δ) / (D21 cos Δ − D22 − D11 sin Δ)  (S symmetric),
// the root (θ or θ + π) whose diagonal signs match the nominal sensitivity. Pairs with
// |sin Δ| < min_abs_sin are skipped (G nearly singular).
//
// Outlier rule (stated): a pair is rejected when its Sxx, Syy or Sxy lies more than
// outlier_mad_factor robust standard deviations (1.4826·MAD) from the median of the usable
// pairs; the MAD is floored at mad_floor_relative·|median diagonal| so identical pairs do not
// reject on rounding.

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/eigen_types.h"
#include "core/common/status.h"

namespace accelpos::calibration {

struct DualPositionOptions {
  Vec2 bias = Vec2::Zero();                              // O, raw units (starting calibration)
  Mat2 nominal_sensitivity = -0.145 * Mat2::Identity();  // only its diagonal signs are used
  double min_abs_sin = 0.5;
  double outlier_mad_factor = 3.5;
  double mad_floor_relative = 1e-4;
  Status Validate() const;
};

struct DualPositionPair {
  int first = 0, second = 0;  // hold indices
  double d_theta_rad = 0.0;   // −(psi_second − psi_first)
  double theta_rad = 0.0;     // reading direction at the first hold
  Mat2 sensitivity = Mat2::Zero();
  double asymmetry = 0.0;  // |S12 − S21| before symmetrising (a check of the root)
  bool usable = false;     // |sin Δ| large enough
  bool outlier = false;
  std::string reason;
};

struct DualPositionEstimate {
  Mat2 sensitivity = Mat2::Zero();     // mean of the accepted pairs (symmetric)
  Vec3 spread_percent = Vec3::Zero();  // std / |mean| of Sxx, Syy and (Sxy relative to |Sxx|)
  Vec3 sigma = Vec3::Zero();           // standard error of the mean of Sxx, Syy, Sxy
  int pairs_accepted = 0, pairs_skipped = 0, pairs_outliers = 0;
};

// The pair formula on its own.
Result<DualPositionPair> DualPositionFromPair(const Vec2& v1, const Vec2& v2, double d_theta_rad,
                                              const DualPositionOptions& options);

class DualPositionEstimator {
 public:
  static Result<DualPositionEstimator> Create(const DualPositionOptions& options);
  // A static hold ended: its mean reading (raw) and the gyro's link angle (rad, any origin).
  Status AddHold(const Vec2& mean_raw, double link_angle_rad);
  // Mean over the usable pairs after the outlier rule; FailedPrecondition without any.
  Result<DualPositionEstimate> Estimate();
  const std::vector<DualPositionPair>& pairs() const { return pairs_; }
  int holds() const { return static_cast<int>(readings_.size()); }
  nlohmann::json PairsJson() const;

 private:
  DualPositionEstimator() = default;
  DualPositionOptions options_;
  std::vector<Vec2> readings_;
  std::vector<double> angles_;
  std::vector<DualPositionPair> pairs_;
};

}  // namespace accelpos::calibration
