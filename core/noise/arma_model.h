#pragma once
// ARMA(p, q) model utilities (positioning-math.md §8):
//   x_n = Σ_{i=1..p} a_i x_{n−i} + e_n + Σ_{j=1..q} b_j e_{n−j},  e ~ N(0, σ²),
// with the sign convention of statsmodels' arparams / maparams (accelpos::ArmaModel in
// core/common/calibration.h holds a = ar, b = ma, σ² = sigma2).
//
// State-space form (Harvey 1989, as statsmodels' SARIMAX), r = max(p, q + 1) ≤ 5:
//   α_{n+1} = F α_n + G e_{n+1},  x_n = H α_n,
//   F = [a | I_{r−1}; 0] (first column a_1..a_r, ones on the superdiagonal),
//   G = [1, b_1, …, b_{r−1}]ᵀ, H = [1, 0, …, 0], Q = σ² G Gᵀ,
// started from the stationary covariance P0 = F P0 Fᵀ + Q.

#include <complex>
#include <span>
#include <vector>

#include <Eigen/Core>

#include "core/common/calibration.h"
#include "core/common/status.h"

namespace accelpos::noise {

inline constexpr int kMaxArmaOrder = 4;     // the seed's candidates go up to ARMA(4,4)
inline constexpr int kMaxArmaStateDim = 5;  // max(p, q + 1)

using ArmaMatrix =
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxArmaStateDim, kMaxArmaStateDim>;
using ArmaVector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxArmaStateDim, 1>;
using ArmaRowVector =
    Eigen::Matrix<double, 1, Eigen::Dynamic, Eigen::RowMajor, 1, kMaxArmaStateDim>;

// p, q within [0, 4], sizes consistent, coefficients finite, sigma2 > 0 (names the field).
Status ValidateArmaModel(const ArmaModel& model);

struct ArmaStateSpace {
  int dim = 0;
  ArmaMatrix f;         // transition F
  ArmaVector g;         // noise gain G
  ArmaRowVector h;      // observation H
  ArmaMatrix q;         // process noise σ² G Gᵀ
  double sigma2 = 0.0;  // innovation variance σ²
  ArmaMatrix p0;        // stationary state covariance (needs a stationary model)
};
// FailedPrecondition when the AR part is not stationary (no stationary P0).
Result<ArmaStateSpace> ToStateSpace(const ArmaModel& model);

// Solves P = F P Fᵀ + Q (dim ≤ 5) by the Kronecker-product linear system.
ArmaMatrix SolveDiscreteLyapunov(const ArmaMatrix& f, const ArmaMatrix& q);

// Inverse roots (companion-matrix eigenvalues) of 1 − Σ a_i z^i and 1 + Σ b_j z^j; the
// model is stationary / invertible when every inverse root lies inside the unit circle
// (every root outside).
struct ArmaRootsCheck {
  std::vector<std::complex<double>> ar_inverse_roots;
  std::vector<std::complex<double>> ma_inverse_roots;
  double max_ar_modulus = 0.0;
  double max_ma_modulus = 0.0;
  bool stationary = true;
  bool invertible = true;
};
ArmaRootsCheck CheckArmaRoots(const ArmaModel& model);
// Eigenvalues of the companion matrix with first row c (the inverse roots of 1 − Σ c_i z^i).
std::vector<std::complex<double>> CompanionEigenvalues(std::span<const double> c);

// Two-sided spectral density in (unit)² per (cycle/sample), f ∈ [−1/2, 1/2]:
//   S(f) = σ² |1 + Σ b_j e^{−i2πfj}|² / |1 − Σ a_i e^{−i2πfi}|², so ∫ S df = γ_0.
// Multiply by tau0 for (unit)²/Hz at f_Hz = f/tau0.
double ArmaSpectralDensity(const ArmaModel& model, double f_cycles_per_sample);

// γ_0..γ_nlags from the state-space form: γ_k = H F^k P0 Hᵀ.
Result<std::vector<double>> ArmaAutocovariance(const ArmaModel& model, int nlags);

// Monahan (1984) / Jones (1980) map between R^n and the coefficients of a stationary
// polynomial 1 − Σ c_i z^i (statsmodels' constrain_stationary_univariate): u → PACF
// r = u/sqrt(1+u²) → Durbin–Levinson. MA coefficients use b = −ConstrainStationary(u).
std::vector<double> ConstrainStationary(std::span<const double> unconstrained);
// Inverse; needs a strictly stationary input (else the PACF hits ±1 and the result is inf).
std::vector<double> UnconstrainStationary(std::span<const double> constrained);

}  // namespace accelpos::noise
