#pragma once
// The HF branch of the complementary filter (positioning-math.md §8, choice): a Kalman filter
// on y_n = s_n + v_n + w_n with s_n the HF motion content (a random walk, variance q_s per
// sample), v_n the gyro's HF noise as the ARMA process identified on static data (its
// Harvey state space, core/noise/arma_model.h) and w_n a small white measurement noise R
// (the ADC step²/12). State x = [s, ARMA state of v], F = blkdiag(1, F_arma),
// Q = blkdiag(q_s, σ² G Gᵀ), H = [1, H_arma]. Output ŝ_n (the filtered estimate).
//
// The model is time-invariant, so the filter runs on its steady-state gain (the discrete
// Riccati recursion iterated to convergence at Create(), started from the scalar random-walk
// solution so that tiny q_s converges quickly): per sample one F·x, one innovation and one
// gain update, O(dim²) with dim ≤ 6, no allocation. Limits: q_s → ∞ passes y (ŝ ≈ y) and
// q_s → 0 keeps ŝ at its initial 0.
//
// HfWiener: the non-causal (batch) Wiener filter for the same signal model,
// H(f) = S_s(f) / (S_s(f) + S_v(f) + R) with S_s = q_s / |1 − e^{−i2πf}|² and S_v the ARMA
// spectrum, applied by FFT with zero padding to ≥ 2N (no circular wrap-around).

#include <array>
#include <string>

#include <Eigen/Core>

#include "core/common/calibration.h"
#include "core/common/status.h"

namespace accelpos::filter {

inline constexpr int kMaxHfStateDim = 6;  // 1 + max ARMA state dimension (5)

struct HfModelOptions {
  ArmaModel arma;                     // v_n, (rad/s)², stationary
  double q_s = 0.0;                   // (rad/s)² per sample, >= 0
  double measurement_variance = 0.0;  // R, (rad/s)², >= 0
  int max_riccati_iterations = 100000;
  double riccati_tolerance = 1e-13;  // on the gain, relative
  Status Validate() const;
};

struct HfKalmanSummary {
  int state_dim = 0;
  int riccati_iterations = 0;
  bool converged = false;
  double gain_s = 0.0;  // steady-state gain of s
  std::string message;
};

class HfKalmanFilter {
 public:
  static Result<HfKalmanFilter> Create(const HfModelOptions& options);

  double Process(double y) {
    // Predict: s stays, the ARMA state moves by F_arma.
    std::array<double, kMaxHfStateDim> xp{};
    xp[0] = x_[0];
    for (int i = 1; i < dim_; ++i) {
      double acc = 0.0;
      for (int j = 1; j < dim_; ++j) acc += f_[i][j] * x_[j];
      xp[i] = acc;
    }
    const double innovation = y - xp[0] - xp[1];
    for (int i = 0; i < dim_; ++i) x_[i] = xp[i] + k_[i] * innovation;
    return x_[0];
  }
  void Reset() { x_.fill(0.0); }
  const HfKalmanSummary& summary() const { return summary_; }
  const std::array<double, kMaxHfStateDim>& gain() const { return k_; }

 private:
  HfKalmanFilter() = default;
  int dim_ = 0;
  std::array<std::array<double, kMaxHfStateDim>, kMaxHfStateDim> f_{};
  std::array<double, kMaxHfStateDim> k_{};
  std::array<double, kMaxHfStateDim> x_{};
  HfKalmanSummary summary_;
};

// Batch non-causal Wiener filter of y (see the header comment).
Result<Eigen::VectorXd> HfWiener(const Eigen::Ref<const Eigen::VectorXd>& y,
                                 const HfModelOptions& options);

}  // namespace accelpos::filter
