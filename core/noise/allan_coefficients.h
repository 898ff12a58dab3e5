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
//    the measured value, then (iteratively reweighted) the fitted model's. Two terms the
//    five-term model lacks can be fitted with it, because a real gyro record has them and the
//    high-edf short-τ points otherwise drag N (see IeeeNnlsOptions):
//     - the white rate noise's band limit (a one-pole sensor filter, point-sampled: the
//       sampled noise is AR(1) with φ = exp(−2π f_c τ0)). Its exact overlapping AVAR is
//         σ²(m) = N²/τ · [1 − φ(1−φᵐ)(3−φᵐ) / (m(1−φ²))],   τ = m τ0,
//       (the block sums' variance and adjacent covariance of an AR(1)), → N²/τ for
//       m ≫ 1/(1−φ); N² = σ_x² τ0 (1+φ)/(1−φ) is the sampled process's low-frequency
//       density. With an 80 Hz pole at 500 Hz the bracket is 0.29, 0.47, 0.68 at m = 1, 2, 4:
//       the plain N²/τ term reads N 20–35 % low on the simulator's gyro_static (the
//       points m = 1, 2, 4 carry the most edf).
//     - sinusoids of known frequency f (the Welch peak finder's): A² sin⁴(πfτ)/(m sin(πfτ0))²,
//       the exact overlapping AVAR of A sin(2πf t) sampled at τ0 (→ A² sin⁴(πfτ)/(πfτ)² of
//       §8 as τ0 → 0), linear in A².
//    The iteration is Fisher scoring for the χ² likelihood of the AVAR estimates; each
//    point's edf is that of the term the model says dominates there (not the measured
//    slope's type, which at the long-τ end can claim ~N/2 edf).

#include <cstdint>
#include <string>
#include <vector>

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

struct SinusoidTerm {
  double frequency_hz = 0.0;
  bool present = false;          // NNLS kept the term (A > 0)
  double amplitude_rad_s = 0.0;  // A of A sin(2πft), the rate unit
};

struct IeeeFit {
  // Order Q, N, B, K, R.
  CoefficientEstimate q, n, b, k, r;
  // NNLS only. The white noise's one-pole corner (0: not modelled or not detected) and its
  // interval (the linearised covariance, as for the coefficients); the sinusoid terms in
  // the order of IeeeNnlsOptions::sinusoid_hz; the sample interval the terms use.
  double white_noise_corner_hz = 0.0;
  double white_noise_corner_lo_hz = 0.0, white_noise_corner_hi_hz = 0.0;
  std::vector<SinusoidTerm> sinusoids;
  double tau0_s = 0.0;
  IeeeNoiseCoefficients Coefficients() const;
  IeeeFitSummary summary;
};

// The fitted model's AVAR at cluster size m (the five terms, the band limit and the
// sinusoids), (rad/s)²; equals IeeeModelAvar(fit.Coefficients(), m τ0) without the extensions.
double FittedModelAvar(const IeeeFit& fit, int64_t m);

struct SlopeLineOptions {
  double slope_tolerance = 0.1;  // |local slope − nominal| accepted for a line's range
  double local_slope_half_width_decades = 0.3;
  double confidence = 0.683;
  Status Validate() const;
};
// Interval of each read-off: the χ² interval of the fit-range point with the most edf
// (conservative: it ignores the other points, which are strongly correlated anyway).
Result<IeeeFit> FitIeeeSlopeLines(const AllanResult& allan, const SlopeLineOptions& options);

enum class WhiteNoiseBandLimit {
  kNone,      // the plain N²/τ term (the textbook IEEE 952 fit)
  kFixed,     // a one-pole corner given in white_noise_corner_hz (e.g. the datasheet's)
  kEstimate,  // the corner profiled: φ on a grid, then golden section, min deviance (default)
};

struct IeeeNnlsOptions {
  double confidence = 0.683;
  int reweight_passes = 3;  // passes weighted by the fitted model's σ² (0: measured σ² only)
  WhiteNoiseBandLimit band_limit = WhiteNoiseBandLimit::kEstimate;
  double white_noise_corner_hz = 0.0;  // kFixed only; must be > 0
  // kEstimate: the band limit is kept only if it lowers the deviance by this much. The
  // corner (and the Q term it frees) is ~2 parameters: χ²₂ has its 0.999 quantile at 13.8;
  // 25 leaves a factor ~2 for the correlation of neighbouring AVAR points, which inflates the
  // deviance (white noise: drops 0–5 on octave and dense grids; gyro_static: ~2·10⁴).
  double band_limit_min_deviance_drop = 25.0;
  // Periodic components to model (Hz, each in (0, 1/(2τ0))), e.g. the Welch peak finder's.
  std::vector<double> sinusoid_hz;
  Status Validate() const;
};
// Interval: linearised covariance of the active squared coefficients (and of φ when it is
// estimated), (JᵀWJ)⁻¹, mapped through the square root. Neighbouring AVAR points are
// correlated (strongly on dense grids), so the interval is somewhat optimistic; on the
// octave grid the seed-to-seed spread of N on gyro_static is within it (allan_band_limit_test).
Result<IeeeFit> FitIeeeNnls(const AllanResult& allan, const IeeeNnlsOptions& options);

}  // namespace accelpos::noise
