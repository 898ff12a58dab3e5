#pragma once
// Runs tests (positioning-math.md §8, "Preconditioning of HF").
//
// RunsTest: a sequence against a cutoff. Matches statsmodels 0.13
// `sandbox.stats.runs.runstest_1samp(x, cutoff, correction)`: indicator x_i ≥ cutoff
// (ties count +), N+ = #indicators 1, N− = #0, r = number of runs,
//   mu_r = 2 N+ N− / N + 1,  sigma_r² = 2 N+ N− (2 N+ N− − N) / (N² (N − 1)),
// z = (r − mu_r)/sigma_r. statsmodels' continuity correction (SAS manual) applies only when
// `correction` and N < 50: r − mu_r is moved 0.5 towards zero (its code adds 0.5 for any
// difference below +0.5, reproduced). p-value two-sided normal.
//
// StationarityRunsTest: the seed's test, RMS of consecutive groups of `group_size` samples
// against their median, no correction; accept (stationary) when |kappa| ≤ z_{1−α/2}.

#include <span>
#include <string>
#include <vector>

#include "core/common/status.h"

namespace accelpos::noise {

enum class RunsCutoff { kMedian, kMean, kValue };

struct RunsTestOptions {
  RunsCutoff cutoff = RunsCutoff::kMedian;
  double cutoff_value = 0.0;   // kValue only
  bool correction = false;     // statsmodels' default is true; §8 uses false
  double significance = 0.05;  // two-sided
  Status Validate() const;
};

struct RunsTestResult {
  int64_t n = 0;
  int64_t n_plus = 0;  // at or above the cutoff
  int64_t n_minus = 0;
  int64_t runs = 0;
  double cutoff = 0.0;
  double mu_r = 0.0;
  double sigma_r = 0.0;
  double kappa = 0.0;        // the z statistic (with correction if requested)
  double p_value = 1.0;      // two-sided
  double lower_bound = 0.0;  // mu_r ∓ z_{1−α/2} sigma_r: accepted run counts
  double upper_bound = 0.0;
  bool accepted = false;  // H0 (randomness / stationarity) not rejected
  std::string message;
};

// Needs both signs present (else sigma_r = 0: returned as FailedPrecondition).
Result<RunsTestResult> RunsTest(std::span<const double> x, const RunsTestOptions& options);

struct StationarityOptions {
  int group_size = 100;
  double significance = 0.05;
  Status Validate() const;
};
struct StationarityResult {
  RunsTestResult runs;  // on the group RMS values against their median
  std::vector<double> group_rms;
};
Result<StationarityResult> StationarityRunsTest(std::span<const double> x,
                                                const StationarityOptions& options);

}  // namespace accelpos::noise
