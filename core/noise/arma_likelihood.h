#pragma once
// Gaussian likelihood of an ARMA model (positioning-math.md §8).
//
// Exact likelihood: Kalman filter on the Harvey state-space form (arma_model.h) from the
// stationary initial covariance, prediction-error decomposition
//   ln L = −½ Σ_n [ln 2π + ln(σ² F_n) + v_n² / (σ² F_n)]
// (statsmodels' SARIMAX/ARIMA llf with trend='n'). The filter runs with σ² = 1; F_n and
// the gain do not depend on σ², so the concentrated (profiled) likelihood follows with
// σ̂² = (1/N) Σ v_n²/F_n.
//
// Steady state: for a stationary, invertible model the Riccati recursion converges
// geometrically to F = 1 and a fixed gain. Once the largest change of P in one step falls
// below `steady_state_tolerance` × max|P| the filter freezes F and the gain and runs the
// O(r) state recursion only; the neglected change is below that tolerance (relative), so
// the likelihood is exact to it. This makes one evaluation over 360 000 samples ~1 ms.
//
// Conditional sum of squares (CSS): e_n = x_n − Σ a_i x_{n−i} − Σ b_j e_{n−j} for n ≥ p
// with earlier e = 0; loss = Σ e²/(N − p); ln L_css = −(N−p)/2 (ln 2π σ̂² + 1).

#include <span>

#include "core/common/calibration.h"
#include "core/common/status.h"

namespace accelpos::noise {

struct ArmaLikelihoodOptions {
  double steady_state_tolerance = 1e-12;  // 0 disables the switch to the fixed gain
  Status Validate() const;
};

struct ArmaLikelihood {
  double loglik = 0.0;         // at the given σ² (Exact) or at σ̂² (Concentrated, CSS)
  double sigma2_hat = 0.0;     // (1/N) Σ v²/F (Exact/Concentrated), CSS loss
  double sum_log_f = 0.0;      // Σ ln F_n with σ² = 1
  double sum_v2_over_f = 0.0;  // Σ v_n²/F_n with σ² = 1
  int64_t n = 0;
  int64_t steady_state_from = -1;  // first sample with the fixed gain, −1 if never
};

// The data are used as given (no demeaning). The model must be stationary.
Result<ArmaLikelihood> ArmaExactLogLikelihood(std::span<const double> x, const ArmaModel& model,
                                              const ArmaLikelihoodOptions& options = {});
// σ² of `model` is ignored (profiled out).
Result<ArmaLikelihood> ArmaConcentratedLogLikelihood(std::span<const double> x,
                                                     const ArmaModel& model,
                                                     const ArmaLikelihoodOptions& options = {});
Result<ArmaLikelihood> ArmaCssLogLikelihood(std::span<const double> x, const ArmaModel& model);

}  // namespace accelpos::noise
