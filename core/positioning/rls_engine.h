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
// smoother), so the LS covariance σ²/D is inflated by the residuals' long-run variance ratio
// (their integrated autocorrelation time), by batch means: the residuals against the estimate
// refreshed every 1000 used samples are summed over blocks of tau_block_samples, and the
// ratio is mean(|block sum|² / block length) / mean(|residual|²), at least 1, once
// kMinTauBlocks blocks are in (1 before). Both means are over the blocks, plain for the first
// kTauMemoryBlocks and then exponentially weighted with weight 1 / kTauMemoryBlocks: the first
// references are poor, and a residual against a reference off by δ carries −K δ, which
// follows the motion and would count as correlation for the rest of the session. The driver
// sets the blocks to two smoother windows, the span batch-ls and norm sum their residuals'
// autocorrelations over (batch_channels.h).
// Until 24 Dec 2026 the sum ran over the first 32 lags only, a tenth of the smoother's window:
// rls's errors were 1.5–6 times its reported sd on the accuracy bench (docs/accuracy.md).
//
// The streaming sibling of batch-ls: same equations, no Huber weights (they need the
// residuals of the final estimate).

#include "core/common/archive.h"
#include "core/common/eigen_types.h"
#include "core/common/status.h"
#include "core/positioning/engine_sample.h"

namespace accelpos::positioning {

struct RlsEngineOptions {
  double min_excitation_rad2_s2 = 0.05;  // a sample is used when sqrt(omega⁴ + alpha²) ≥ this
  double alpha_noise_variance = 0.0;     // (rad/s²)², from the static period (set by the driver)
  int min_samples = 200;                 // before the first estimate
  int tau_block_samples = 602;           // used samples per batch-means block (header)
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
  static constexpr int kMinTauBlocks = 4;
  static constexpr int kTauMemoryBlocks = 32;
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
    // Residuals against the estimate current when each sample arrived (batch means, header).
    Vec2 block_sum = Vec2::Zero();  // Σ e over the open block
    double block_e2 = 0.0;          // Σ |e|² over the open block
    long long block_n = 0;          // residuals in the open block
    double long_run = 0.0;          // mean over closed blocks of |block sum|² / block length
    double mean_square = 0.0;       // mean over closed blocks of Σ |e|² / block length
    long long blocks = 0;           // closed blocks
    Vec2 x = Vec2::Zero();          // estimate used for the residuals (refreshed by Refresh())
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
