#pragma once
// IEEE Std 952 noise coefficients from an Allan deviation curve (positioning-math.md §8):
//   σ²(τ) = 3Q²/τ² + N²/τ + (2 ln2/π) B² + K² τ/3 + R² τ²/2.
// For a gyro rate in rad/s and τ in s the units are in the field names. Two methods:
//  * slope-line read-offs: a line of the nominal slope (−1, −1/2, +1/2, +1) is fitted in
//    log–log (intercept only, weighted by edf) over the points whose local slope is within
//    `slope_tolerance` of the nominal one, and read at τ = √3 (Q), 1 (N), 3 (K), √2 (R);
//    B = min ADEV / sqrt(2 ln2/π) (= min/0.664) over the points of near-zero slope.
//  * a joint weighted NNLS fit of the five squared coefficients on σ², weights
//    1/sd(σ²_i) with sd = σ²_i·sqrt(2/edf_i) (χ² variance of an AVAR estimate), σ²_i first
//    the measured value, then (iteratively reweighted) the fitted model's.

#include <string>

#include "core/common/status.h"
#include "core/noise/allan.h"

namespace accelpos::noise {

struct IeeeNoiseCoefficients {
  double quantization_q_rad = 0.0;                   // Q
  double angle_random_walk_n_rad_per_sqrt_s = 0.0;   // N, rad/s/√Hz = rad/√s
  double bias_instability_b_rad_s = 0.0;             // B
  double rate_random_walk_k_rad_per_s_sqrt_s = 0.0;  // K, rad/s²/√Hz = rad/s^1.5
  double rate_ramp_r_rad_s2 = 0.0;                   // R
};

// The model's Allan variance at τ, (rad/s)².
double IeeeModelAvar(const IeeeNoiseCoefficients& c, double tau_s);

struct CoefficientEstimate {
  bool present = false;  // a region of the nominal slope was found / NNLS term active
  double value = 0.0;
  double lo = 0.0;  // confidence interval (see the method's comment)
  double hi = 0.0;
  int n_points = 0;  // ADEV points used
  double tau_min_s = 0.0, tau_max_s = 0.0;
};

struct IeeeFitSummary {
  bool ok = false;
  std::string method;
  double chi2 = 0.0;  // NNLS: weighted residual sum of squares
  int dof = 0;
  std::string message;
};

struct IeeeFit {
  // Order Q, N, B, K, R.
  CoefficientEstimate q, n, b, k, r;
  IeeeNoiseCoefficients Coefficients() const;
  IeeeFitSummary summary;
};

struct SlopeLineOptions {
  double slope_tolerance = 0.1;  // |local slope − nominal| accepted for a line's range
  double local_slope_half_width_decades = 0.3;
  double confidence = 0.683;
  Status Validate() const;
};
// Interval of each read-off: the χ² interval of the fit-range point with the most edf
// (conservative: it ignores the other points, which are strongly correlated anyway).
Result<IeeeFit> FitIeeeSlopeLines(const AllanResult& allan, const SlopeLineOptions& options);

struct IeeeNnlsOptions {
  double confidence = 0.683;
  int reweight_passes = 3;  // passes weighted by the fitted model's σ² (0: measured σ² only)
  Status Validate() const;
};
// Interval: linearised covariance of the active squared coefficients, (AᵀWA)⁻¹, mapped
// through the square root; optimistic because neighbouring AVAR points are correlated.
Result<IeeeFit> FitIeeeNnls(const AllanResult& allan, const IeeeNnlsOptions& options);

}  // namespace accelpos::noise
