#pragma once
// Streaming least squares of positioning-math.md §3 ("rls"): the difference equation
// d = (alpha J − omega² I) l and the mean equation s − g(psi) = (alpha J − omega² I) r solved
// from running sums, in O(1) memory. K = alpha J − omega² I is a scaled rotation, so
// KᵀK = (omega⁴ + alpha²) I and each normal matrix is a scalar times I: the running state is
// Σ (omega⁴ + alpha²), Σ Kᵀ d, Σ Kᵀ (s − g) and the residual sums.
//
// As in batch-ls (batch_ls.h), every term of §3 goes through the same linear smoother before
// the products are matched: the driver feeds SG(d), SG(s − g), SG(omega² − var) and
// alpha = D(SG(omega)) (central difference). Smoothing only the kinematics and comparing them
// with raw forces biased the ideal thesis by +0.15 % (the smoother's droop on omega² and
// alpha, uncompensated in the forces).
//
// Errors in variables (§10): alpha carries noise of variance var_alpha (measured in the
// initial static period), which inflates Σ alpha² by n·var_alpha and would shrink l and r by
// that ratio; it is removed from the normal scalar.
//
// Uncertainty: neighbouring residuals are correlated (the accelerometers' low-pass, the
// smoother), so the LS covariance σ²/D is inflated by the residuals' integrated
// autocorrelation time, estimated online from a ring of the last kLags residuals against the
// estimate refreshed every 1000 used samples.
//
// The streaming sibling of batch-ls: same equations, no Huber weights (they need the
// residuals of the final estimate).

#include <array>

#include "core/common/archive.h"
#include "core/common/eigen_types.h"
#include "core/common/status.h"
#include "core/positioning/engine_sample.h"

namespace accelpos::positioning {

struct RlsEngineOptions {
  double min_excitation_rad2_s2 = 0.05;  // a sample is used when sqrt(omega⁴ + alpha²) ≥ this
  double alpha_noise_variance = 0.0;     // (rad/s²)², from the static period (set by the driver)
  int min_samples = 200;                 // before the first estimate
  Status Validate() const;
};

// One time-aligned, smoothed sample (all SI, a1 axes).
struct RlsSample {
  double omega_sq_rad2_s2 = 0.0;       // SG(omega² − var(omega noise))
  double alpha_rad_s2 = 0.0;           // D(SG(omega))
  Vec2 d_mps2 = Vec2::Zero();          // SG(f2 − f1)
  Vec2 s_minus_g_mps2 = Vec2::Zero();  // SG((f1 + f2)/2 − g(psi))
  bool is_static = false;
};

class RlsEngine {
 public:
  static constexpr int kLags = 32;
  static Result<RlsEngine> Create(const RlsEngineOptions& options);

  void Push(const RlsSample& s);
  // Keeps this fraction of the weight of the samples so far (a calibration change: their data
  // were converted with the old one). The estimate is unchanged until new samples arrive, which
  // then count 1/fraction times as much; its variance grows by 1/fraction. 0 forgets them.
  void Discount(double fraction);
  EngineEstimate Estimate() const;
  long long samples_used() const { return n_; }
  void Save(ArchiveWriter* w) const;
  Status Load(ArchiveReader* r);

 private:
  RlsEngine() = default;
  struct Equation {
    Vec2 ktb = Vec2::Zero();  // Σ Kᵀ b
    double btb = 0.0;         // Σ |b|²
    // Residual autocovariance against the estimate current when each sample arrived.
    std::array<double, 2 * kLags> ring{};  // x, y interleaved (plain doubles: no Eigen init)
    std::array<double, kLags + 1> acov{};
    Vec2 x = Vec2::Zero();  // estimate used for the residuals (refreshed by Refresh())
    double Tau() const;
  };
  void Accumulate(Equation* eq, const Mat2& k, const Vec2& b);
  void Refresh();

  RlsEngineOptions options_;
  double d_ = 0.0;  // Σ w (omega⁴ + alpha²) (the normal scalar before errors in variables)
  long long n_ = 0;
  double weight_ = 0.0;  // Σ w of the samples used (n_ until a Discount())
  long long pushed_ = 0;
  Equation l_eq_, r_eq_;
};

}  // namespace accelpos::positioning
