#pragma once
// ARMA(p, q) estimation and order selection (positioning-math.md §8).
//
// Default estimator: exact Gaussian maximum likelihood (arma_likelihood.h), σ² profiled
// out, optimised by BFGS with central-difference gradients in the unconstrained Monahan
// parameters (arma_model.h), so every iterate is stationary and invertible (as statsmodels'
// enforce_stationarity / enforce_invertibility). Why the default: it is what statsmodels'
// ARIMA reports (llf, AIC comparable), it is exact for short series, and with the
// steady-state gain one evaluation over 360 000 samples costs ~1 ms, so exactness is cheap.
// Start: Hannan–Rissanen (long AR by Durbin–Levinson, then least squares of x_n on lagged x
// and lagged long-AR residuals), shrunk into the stationary/invertible region if needed.
// kCss minimises the conditional sum of squares instead (the classic fast alternative; here
// it is not faster, because the steady-state filter is O(r) per sample as well, and it is
// biased in short series: kept for comparison and as a fallback); kHannanRissanen returns
// the start itself (no iterations).
//
// Mean: the series is demeaned (sample mean, reported in `mean`) before fitting unless
// `demean` is false; the mean is not a free parameter, so k = p + q + 1 counts σ² only.
// Information criteria (statsmodels): AIC = −2 ln L + 2k, BIC = −2 ln L + k ln N,
// HQIC = −2 ln L + 2k ln ln N; the seed's AIC = N ln(σ̂²) + 2(p + q) for comparison.

#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "core/common/calibration.h"
#include "core/common/status.h"
#include "core/noise/arma_model.h"

namespace accelpos::noise {

enum class ArmaEstimator { kExactMle, kCss, kHannanRissanen };
enum class InformationCriterion { kAic, kBic, kHqic, kSeedAic };

struct ArmaFitOptions {
  ArmaEstimator estimator = ArmaEstimator::kExactMle;
  bool demean = true;
  int long_ar_order = 0;     // Hannan–Rissanen's long AR; 0: max(20, 2(p+q)) capped at N/10
  int max_iterations = 100;  // BFGS iterations
  double gradient_tolerance = 1e-8;  // on the per-sample objective −ln L / N
  double steady_state_tolerance = 1e-12;
  // Warm start (e.g. the previous calibration's model) instead of Hannan–Rissanen; must be
  // of the fitted order, stationary and invertible. Its sigma2 is ignored.
  std::optional<ArmaModel> start;
  Status Validate() const;
};

struct ArmaFitSummary {
  bool converged = false;
  int iterations = 0;
  int objective_evaluations = 0;
  double start_loglik = 0.0;  // at the Hannan–Rissanen start
  std::string message;
};

struct ArmaFit {
  ArmaModel model;    // ar, ma, sigma2 (MLE of σ² for kExactMle)
  double mean = 0.0;  // removed before fitting
  int64_t n = 0;
  double loglik = 0.0;  // exact ln L at the estimate (for every estimator)
  double aic = 0.0, bic = 0.0, hqic = 0.0;
  double seed_aic = 0.0;  // N ln(σ̂²) + 2(p + q)
  ArmaRootsCheck roots;
  ArmaFitSummary summary;
  double Criterion(InformationCriterion c) const;
};

Result<ArmaFit> FitArma(std::span<const double> x, int p, int q, const ArmaFitOptions& options);

// Hannan–Rissanen estimate on demeaned data (σ² = residual variance of the regression).
Result<ArmaModel> HannanRissanen(std::span<const double> x, int p, int q, int long_ar_order);

// The seed's candidate list: AR(1..4), ARMA(1,1), ARMA(2,1..2), ARMA(3,1..3), ARMA(4,1..4).
std::vector<std::pair<int, int>> SeedCandidateOrders();

struct ArmaSelection {
  std::vector<ArmaFit> fits;  // in candidate order (failed candidates are skipped)
  size_t best = 0;            // index into fits
  InformationCriterion criterion = InformationCriterion::kAic;
  std::vector<std::string> skipped;  // "ARMA(p,q): reason"
};
Result<ArmaSelection> SelectArmaOrder(std::span<const double> x,
                                      const std::vector<std::pair<int, int>>& candidates,
                                      InformationCriterion criterion,
                                      const ArmaFitOptions& options);

}  // namespace accelpos::noise
