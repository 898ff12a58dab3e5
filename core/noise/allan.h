#pragma once
// Allan variance of a rate signal (gyro rate in rad/s), positioning-math.md §8.
//
// Both estimators are O(N) per averaging time via the cumulative sum of the demeaned rate,
// theta_k = Σ_{i<k} (ω_i − mean) (an angle in rate·samples): a cluster mean over m samples
// is (theta_{k+m} − theta_k)/m. The cumulative sum is accumulated in long double and stored
// in double; demeaning first keeps |theta| small (second differences are insensitive to the
// mean, which cancels exactly). Tested against a direct computation (allan_test.cc).
//
// Non-overlapping (seed):  σ²(τ) = 1/(2(K−1)) Σ_{j<K−1} (w̄_{j+1} − w̄_j)²,  K = ⌊N/m⌋.
// Overlapping (IEEE):      σ²(τ) = 1/(2 m² (N−2m+1)) Σ_{k=0}^{N−2m} (θ_{k+2m} − 2θ_{k+m} + θ_k)².
//
// Error bars: non-overlapping uses edf = K − 1 (so the relative error of the deviation is
// ≈ 1/sqrt(2(K−1)), §8); overlapping uses NIST SP 1065 (Riley) Table 5 "simple"
// equivalent-degrees-of-freedom approximations for the noise type, identified from the local
// log–log slope unless given. Intervals are χ²(edf) intervals.

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "core/common/status.h"

namespace accelpos::noise {

enum class AllanEstimator { kNonOverlapping, kOverlapping };

// Power-law noise types of SP 1065, named for an oscillator ("PM" = phase = our angle,
// "FM" = frequency = our rate). For a gyro: white PM ↔ quantisation (ADEV slope −1),
// white FM ↔ angle random walk (−1/2), flicker FM ↔ bias instability (0), random-walk FM ↔
// rate random walk (+1/2). Flicker PM (slope ≈ −1 as well) is only used when given.
enum class PowerLawNoise { kWhitePm, kFlickerPm, kWhiteFm, kFlickerFm, kRandomWalkFm };
const char* PowerLawNoiseName(PowerLawNoise type);

enum class TauGrid { kOctave, kLogSpaced };

struct AllanOptions {
  double tau0_s = 0.0;  // sample interval
  AllanEstimator estimator = AllanEstimator::kOverlapping;
  TauGrid grid = TauGrid::kOctave;
  int points_per_decade = 10;          // kLogSpaced only
  double confidence = 0.683;           // two-sided level of the χ² intervals (≈ 1σ)
  std::optional<PowerLawNoise> noise;  // unset: identified per τ from the local slope
  Status Validate() const;
};

struct AllanPoint {
  int64_t m = 0;                                  // cluster size in samples
  double tau_s = 0.0;                             // m·tau0
  double avar = 0.0;                              // (rate unit)²
  double adev = 0.0;                              // rate unit
  int64_t n_terms = 0;                            // squared differences summed
  double edf = 0.0;                               // equivalent degrees of freedom
  PowerLawNoise noise = PowerLawNoise::kWhiteFm;  // used for edf (overlapping only)
  double adev_lo = 0.0;                           // χ² interval at options.confidence
  double adev_hi = 0.0;
  double relative_error_simple = 0.0;  // 1/sqrt(2(K−1)), K = ⌊N/m⌋ (§8, seed Eq. 5-4)
};

struct AllanSummary {
  int64_t n_samples = 0;
  AllanEstimator estimator = AllanEstimator::kOverlapping;
  double mean = 0.0;  // removed before the cumulative sum (rate unit)
  std::string message;
};

struct AllanResult {
  std::vector<AllanPoint> points;  // increasing τ
  AllanSummary summary;
};

// Cumulative sum of the demeaned rate, reusable across τ.
struct CumulativeRate {
  std::vector<double> theta;  // N + 1 values, theta[0] = 0
  double mean = 0.0;
  int64_t n() const { return static_cast<int64_t>(theta.size()) - 1; }
};

// Refuses NaN/inf with the index of the first bad sample, and N < 3.
Status CheckRateSamples(std::span<const double> rate);
Result<CumulativeRate> BuildCumulativeRate(std::span<const double> rate);

// Allan variance at cluster size m (no τ0: the variance is of the rate itself).
// Overlapping needs 1 ≤ m ≤ N/2; non-overlapping 1 ≤ m ≤ N/2 as well (K ≥ 2).
double OverlappingAvar(const CumulativeRate& c, int64_t m);
double NonOverlappingAvar(const CumulativeRate& c, int64_t m);
// OverlappingAvar at every m of ms (any order; NaN where m is out of range), into avar.
// Memory-bound per τ when done one m at a time (each pass streams all of theta: 46 MB for
// 5.76 M samples); here the cluster sizes with 2m ≤ kCacheBlockedMaxM share one pass over
// theta in cache-sized blocks, each block read from memory once for all of them. The sums
// are per block, then added: the same terms as OverlappingAvar in a different order.
void OverlappingAvarMany(const CumulativeRate& c, std::span<const int64_t> ms,
                         std::span<double> avar);

// m = 1, 2, 4, ... ≤ max_m.
std::vector<int64_t> OctaveClusterSizes(int64_t max_m);
// Unique integers nearest to 10^(i/points_per_decade), 1 ≤ m ≤ max_m.
std::vector<int64_t> LogSpacedClusterSizes(int64_t max_m, int points_per_decade);

// SP 1065 Table 5 simple edf for the overlapping Allan variance; n_phase = N + 1 points.
double OverlappingAvarEdf(int64_t n_phase, int64_t m, PowerLawNoise noise);
// The noise type whose ADEV slope (−1, −1/2, 0, +1/2) is nearest; above +1/4 → RW FM.
PowerLawNoise NoiseFromAdevSlope(double slope);

// Least-squares slope of log ADEV against log τ over the points within ±half_width_decades
// of each point (at least its two neighbours), the "local slope" of §8.
std::vector<double> LocalAdevSlopes(const std::vector<AllanPoint>& points,
                                    double half_width_decades = 0.3);

Result<AllanResult> ComputeAllan(std::span<const double> rate, const AllanOptions& options);

// Samples needed so that the non-overlapping estimator at cluster size m has a relative
// (deviation) error ≤ target: 1/sqrt(2(K−1)) ≤ e ⇔ K ≥ 1 + 1/(2e²); returns m·K
// (10 % → K = 51, §8).
Result<int64_t> RequiredSamplesForError(double target_relative_error, int64_t m);

// First ADEV valley → sinusoid at f ≈ 1/τ_valley (§8). For ω = A sin(2πft) the Allan
// variance is A² sin⁴(πfτ)/(πfτ)², zero at τ = k/f, so the first valley is at exactly 1/f.
struct SinusoidDetectionOptions {
  double tau0_s = 0.0;
  int points_per_decade = 20;     // coarse search grid
  double max_valley_ratio = 0.7;  // valley ADEV / preceding peak ADEV must be below this
  Status Validate() const;
};
struct SinusoidDetection {
  bool detected = false;
  double frequency_hz = 0.0;
  double tau_valley_s = 0.0;
  double valley_ratio = 1.0;  // ADEV at valley / max ADEV at shorter τ
  std::string message;
};
Result<SinusoidDetection> DetectSinusoidFromAllanValley(std::span<const double> rate,
                                                        const SinusoidDetectionOptions& options);

}  // namespace accelpos::noise
