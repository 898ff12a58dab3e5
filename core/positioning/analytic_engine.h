#pragma once
// Streaming analytic positioning engine (positioning-math.md §4): pairs of moments drawn from
// a sliding window of dynamic samples, each solved by the two-moment null-vector solution
// (two_moment.h), and the geometry taken as the MODE of a kernel density of each of the four
// parameters lx, ly, rx, ry (Silverman bandwidth), as the seed's Figure 6-4 does.
//
// Density memory: a reservoir of the last `reservoir_size` accepted pair estimates (a ring,
// oldest overwritten). Chosen over a fixed-bin histogram because (a) the parameters' ranges
// are unknown in advance (0.1 m … 3 m arms, any sign), so a histogram would need an adaptive
// range and re-binning, while the reservoir gives the exact KDE; (b) a sliding reservoir
// forgets an old placement after `reservoir_size` pairs, which is what re-convergence after
// a slipped sensor needs. Cost: 4·reservoir_size floats (a float's 6e-8 relative step is
// 0.06 µm at 1 m, far below any pair's scatter) plus reservoir_size floats of scratch for the
// selections (the KDE reads the reservoir in place); the KDE is evaluated only in Estimate()
// (O(reservoir_size · grid)), never in Push().
//
// Pair rule: every `pair_stride`-th dynamic sample (|omega| ≥ min_omega_rad_s, not flagged
// static) is paired with `pairs_per_sample` older such samples at lags spread evenly over
// the window, which spans `window_samples` dynamic samples. Only the paired samples can be
// partners, so the window keeps only them: window_samples / pair_stride moments (410 of
// 40 bytes by default, 16 kB, as LinearMoments since 24 Dec 2026, 48 bytes before; it held all 4096
// dynamic samples, 196 kB, before 24 Dec 2026, with partners shifted by up to pair_stride − 1
// samples from today's). A pair is skipped (ill-conditioned) when
//   min(|w1|, |w2|) < min_omega_rad_s,
//   |w1² − w2²| < min_omega2_difference (rad/s)²,
//   |u| < min_u_sigmas · sigma_u, sigma_u = sigma_d · sqrt(w1⁴ + w2⁴) (the noise of
//     u = d1 w2² − d2 w1² per component when d carries white noise sigma_d per axis),
// or when SolveTwoMoment fails or flags the pair.
//
// Prefilter (positioning-math.md §4's relations are linear in the data): d = (−w² I + α J) l
// and v = s − g (sin ψ, cos ψ) = (−w² I + α J) r hold at every sample with constant l, r, so
// they hold exactly for the means of d, s − g (sin ψ, cos ψ), w² and α over any run of
// samples. Each moment is such a mean over the last `prefilter_samples` samples (none of them
// static), with w² the mean of the squared rate (not the square of the mean rate): the
// accelerometers' white noise, which dominates a pair's error at low rates (thesis, true
// calibration: the pairs' |A1A2| errors followed the last 15 s of motion, 5-10 % at worst,
// 0.00 % without noise), drops by √prefilter_samples and the model stays exact. The mean is
// kept as running sums over a ring of the last prefilter_samples samples (7 doubles each),
// summed afresh each time the ring wraps; the checkpoint holds both, so a restored engine
// computes the same bits. 1: off.
//
// Differenced moments (difference_moments, the default since 24 Dec 2026): the relations are
// linear, so a moment less another — or less the mean of several — is a moment of the same
// form (with w² and α the differences, w² of either sign; two_moment.h's LinearMoment), and a
// constant offset of d or of s − g (sin ψ, cos ψ) cancels in it. A pair of plain moments
// reads |l| through l·d = −w²|l|² alone, so an offset b along l errs it by b / (w² |l|): at
// the slow moments of a swing (w² ≈ 0.1 (rad/s)²) 1 mg is 2 % of the thesis' |l|. Such
// offsets are what a hold's correction leaves when the ADC step (8.4 mg) is not averaged by
// the noise (2.2 mg) within the hold (positioning-math.md §10): thesis, true calibration,
// seeds 17 and 23 erred by +3.6 and +5.3 % on plain moments, +0.6 and +1.5 % on the same
// recordings simulated without the ADC (`accelpos sim --without adc`). So each pair is the
// newest moment and its partner, each less a reference moment: the mean of the window's slow
// moments (w² below 2 min_omega_rad_s²; the window's entries all have |ω| ≥ min_omega_rad_s at
// their last sample), or of the whole window while it holds fewer than kMinDifferencedWindow
// slow ones. A slow reference keeps the pair's w² near the plain ones', so c's divisor (the
// larger |w²|, two_moment.h) and with it the noise stay as they were; the whole window's mean
// (tried first: its w² sits mid-swing) roughly doubled the reported sd and did worse on
// `noisy` and `random`, and triplets (m − p_j, m − p_{j+1}), whose differences carry two
// moments' noise each, gave no pair at all on `slow`. Running sums of the window's moments and
// of its slow ones as LinearMoments, with the slow count, are kept like the prefilter's (the
// leaving entry out, the new one in, summed afresh when the ring wraps; all in the checkpoint).
// The reference is a mean of many moments, so its noise is left out of the pair rule; the rules
// are the plain ones on the differenced moments: the larger |w²| at least min_omega_rad_s²,
// |w1² − w2²| at least min_omega2_difference, |u| ≥ min_u_sigmas · sigma_u. What it does by
// scenario: docs/accuracy.md. false: the plain pairs above.
//
// Push() never allocates (the window and reservoir are preallocated in Create()).

#include <array>
#include <span>
#include <vector>

#include "core/common/archive.h"
#include "core/common/status.h"
#include "core/positioning/engine_sample.h"
#include "core/positioning/two_moment.h"

namespace accelpos::positioning {

struct AnalyticEngineOptions {
  int window_samples = 4096;     // dynamic samples held for pairing
  int pair_stride = 10;          // pair every n-th dynamic sample
  int pairs_per_sample = 4;      // partners per paired sample
  int reservoir_size = 4096;     // pair estimates kept for the density
  int kde_grid = 128;            // grid points of the mode search (then mean-shift refinement)
  int prefilter_samples = 101;   // samples averaged per moment (0.1 s at 1 kHz; header); >= 1
  double min_omega_rad_s = 0.2;  // ≈ 11 °/s: below, w² is small against the accel noise
  double min_omega2_difference = 0.05;  // (rad/s)²
  double min_u_sigmas = 10.0;
  double sigma_d_mps2 = 0.03;  // accel-difference noise per axis (datasheet: ≈ 2.2 mg·√2)
  double gravity_mps2 = 9.80665;
  bool difference_moments = true;  // pair moments less a reference moment (header)
  Status Validate() const;
};

struct AnalyticEngineSummary {
  long long pairs_tried = 0;
  long long pairs_accepted = 0;
  long long skipped_small_omega = 0;
  long long skipped_small_omega2_difference = 0;
  long long skipped_small_u = 0;
  long long skipped_solver = 0;
  double bandwidth[4] = {0, 0, 0,
                         0};  // Silverman bandwidths of rx, ry, lx, ly at the last estimate
};

class AnalyticEngine {
 public:
  // The prefilter's ring entry (header): per sample d, s, sin ψ, cos ψ and w².
  struct PrefilterEntry {
    Vec2 d_mps2 = Vec2::Zero();
    Vec2 s_mps2 = Vec2::Zero();
    double sin_psi = 0.0, cos_psi = 0.0;
    double omega2 = 0.0;  // (rad/s)²
  };

  static Result<AnalyticEngine> Create(const AnalyticEngineOptions& options = {});

  void Push(const EngineSample& sample);
  // The KDE mode of each parameter; sigma² per parameter = (robust spread)² / n_eff with
  // n_eff = accepted pairs / pairs_per_sample (pairs sharing a moment share its noise).
  // Off-diagonal covariance is left at zero. valid == false before 20 accepted pairs.
  // (n_eff also divides by prefilter_samples / pair_stride when above 1: moments closer than
  // the prefilter share samples.)
  EngineEstimate Estimate();
  void Reset();
  const AnalyticEngineSummary& summary() const { return summary_; }
  // Read-only view of the density's reservoir (for reports): the accepted pair estimates of
  // parameter p (0 rx, 1 ry, 2 lx, 3 ly), in m, in ring order (not time order).
  std::span<const float> DensitySamples(int p) const {
    return {reservoir_.data() + static_cast<std::size_t>(p) * options_.reservoir_size,
            static_cast<std::size_t>(reservoir_count_)};
  }

  // Mode of a Gaussian KDE with Silverman's bandwidth (exposed for tests), of the reservoir's
  // float values (the arithmetic in double). `scratch` must hold n values; `bandwidth`
  // receives h.
  // `quartile_hint` (optional): quartiles of a similar set, to speed up the selection
  // (SelectQuartiles); `quartiles` (optional) receives this set's.
  static double KdeMode(const float* values, int n, int grid, float* scratch, double* bandwidth,
                        double* robust_sd, const float* quartile_hint = nullptr,
                        float* quartiles = nullptr);
  // The order statistics of ranks round(q (n − 1)), q = 1/4, 1/2, 3/4 (exactly what a sort
  // gives) into quartiles[0..2]; scratch holds n values. With `hint` (quartiles of a similar
  // set, e.g. the previous estimate's) each is selected within a band of ±5 % of the hinted
  // IQR around its hint after one bucketing pass, and from the whole set when its rank falls
  // outside the band: the hint changes the cost, never the result.
  static void SelectQuartiles(const float* values, int n, float* scratch, const float* hint,
                              float* quartiles);

 private:
  AnalyticEngine() = default;

 public:
  void Save(ArchiveWriter* w) const;
  Status Load(ArchiveReader* r);

 private:
  AnalyticEngineOptions options_;
  TwoMomentOptions two_moment_;
  std::vector<PrefilterEntry> prefilter_;
  PrefilterEntry prefilter_sum_;  // the ring's running sums
  double sigma_d_moment_ = 0.0;   // a moment's d noise per axis: sigma_d / √prefilter_samples
  int prefilter_write_ = 0;
  int prefilter_count_ = 0;
  long long since_static_ = 0;  // samples since the last static one (the ring holds none when
                                // >= prefilter_samples)
  // The mean over the ring as a moment: v the mean of s − g (sin ψ, cos ψ).
  LinearMoment PrefilteredMoment() const;
  void PushDifferencedPairs(const LinearMoment& newest_moment, int newest);
  // The rules every pair passes (close rates, small u, the solver's), then the reservoir.
  void TryPair(const LinearMoment& m1, const LinearMoment& m2);
  void AddToReservoir(const TwoMomentResult& solved);
  // window_sum_ and, for a slow moment, slow_sum_ and slow_count_ with `m` added or taken out.
  void AccumulateWindow(const LinearMoment& m, bool add);
  // The newest moment's j-th partner (1..pairs_per_sample) in the window.
  const LinearMoment& Partner(int newest, int j) const;
  // Moments in the window before differenced pairs start, and slow moments before their mean is
  // the reference: a mean of few moments is noisy, and of two it is collinear with them.
  static constexpr int kMinDifferencedWindow = 8;
  LinearMoment window_sum_;  // Σ window_[i] over the filled entries
  LinearMoment slow_sum_;  // the same over the window's slow moments (IsSlow), slow_count_ of them
  int slow_count_ = 0;
  bool IsSlow(const LinearMoment& m) const {
    return m.omega2_rad2_s2 < 2.0 * options_.min_omega_rad_s * options_.min_omega_rad_s;
  }
  std::vector<LinearMoment> window_;  // ring of the paired dynamic moments (header)
  int window_write_ = 0;
  int window_count_ = 0;
  long long dynamic_count_ = 0;
  std::vector<float> reservoir_;  // 4 × reservoir_size, parameter-major
  int reservoir_write_ = 0;
  int reservoir_count_ = 0;
  std::vector<float> scratch_;  // KdeMode's selections and gathered values
  std::array<std::array<float, 3>, 4> quartile_hints_{};  // the last Estimate()'s, per parameter
  bool have_quartile_hints_ = false;
  long long samples_ = 0;
  AnalyticEngineSummary summary_;
};

}  // namespace accelpos::positioning
