#pragma once
// Sample autocorrelation and partial autocorrelation (positioning-math.md §8, ARMA
// identification).
//
// Acf matches statsmodels 0.13 `acf(x, nlags, fft=False)` (adjusted=False, demeaned):
// ρ_k = γ_k/γ_0 with γ_k = (1/n) Σ (x_t − x̄)(x_{t+k} − x̄).
// Pacf by the Durbin–Levinson recursion on the autocovariances: with the biased γ_k this is
// statsmodels' `pacf(method='ywm')` (= 'ldb'); with the adjusted γ_k = Σ/(n − k) it is
// `pacf(method='yw')` (statsmodels' default 'ywadjusted'): both are selectable.

#include <span>
#include <vector>

#include "core/common/status.h"

namespace accelpos::noise {

// γ_0..γ_nlags of the demeaned series; adjusted divides lag k by n − k instead of n.
Result<std::vector<double>> Autocovariance(std::span<const double> x, int nlags,
                                           bool adjusted = false);
Result<std::vector<double>> Acf(std::span<const double> x, int nlags);

enum class PacfMethod { kYuleWalkerMle /* 'ywm' */, kYuleWalkerAdjusted /* 'yw' */ };
// Values for lags 0..nlags (lag 0 = 1). nlags < n/2 as statsmodels requires.
Result<std::vector<double>> Pacf(std::span<const double> x, int nlags,
                                 PacfMethod method = PacfMethod::kYuleWalkerMle);

// Durbin–Levinson on autocovariances gamma[0..p]: the AR(p) Yule–Walker coefficients
// (x_t = Σ φ_i x_{t−i} + e_t), the innovation variance, and the PACF φ_kk for k = 1..p.
struct DurbinLevinsonResult {
  std::vector<double> phi;   // φ_1..φ_p of order p
  std::vector<double> pacf;  // φ_11..φ_pp
  double sigma2 = 0.0;
  bool ok = true;  // false if the recursion hit |φ_kk| ≥ 1 (not positive definite)
};
DurbinLevinsonResult DurbinLevinson(std::span<const double> gamma, int p);

}  // namespace accelpos::noise
