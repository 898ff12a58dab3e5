#pragma once
// Savitzky–Golay smoothing and differentiation (positioning-math.md §8: the gyro low-pass is
// order 4, window 301 at 1 kHz; §3: a streaming SG delays by half a window, so the other
// channels must be delayed by the same m samples).
//
// Coefficients are computed, never tabled: least squares on a Vandermonde matrix with the
// abscissa scaled to [-1, 1] (HouseholderQR), giving the minimum-norm solution that SciPy's
// `savgol_coeffs(window, order, deriv, delta, pos, use='dot')` returns. `use='dot'` order:
// coefficient k multiplies sample k of the window (oldest first).

#include <memory>
#include <string>
#include <vector>

#include "core/common/archive.h"
#include "core/common/simd.h"

#include <Eigen/Core>

#include "core/common/status.h"

namespace accelpos::signal {

struct SavitzkyGolayOptions {
  int window_length = 301;   // samples, odd, > polynomial_order
  int polynomial_order = 4;  // N
  double delta_s = 1.0;      // sample step; derivative k is scaled by 1/delta_s^k

  int half_width() const { return window_length / 2; }  // m, also the streaming latency
  Status Validate() const;
};

// Numerical outcome of a design or a filter run.
struct SavitzkyGolaySummary {
  int window_length = 0;
  int polynomial_order = 0;
  int deriv = 0;
  int edge_samples = 0;  // per side, filled by the interp edge fit (batch only)
  // |R|max/|R|min of the scaled Vandermonde QR: a cheap conditioning indicator.
  double vandermonde_condition = 0.0;
  std::string message;
  std::string BriefReport() const;
};

// SciPy `savgol_coeffs(window_length, polynomial_order, deriv, delta_s, pos, use='dot')`.
// pos in [0, window_length); deriv > polynomial_order gives zeros (as SciPy).
Result<Eigen::VectorXd> SavitzkyGolayCoefficients(const SavitzkyGolayOptions& options, int deriv,
                                                  int pos);
// Same, centred (pos = m).
Result<Eigen::VectorXd> SavitzkyGolayCoefficients(const SavitzkyGolayOptions& options, int deriv);

struct SavitzkyGolayBatchResult {
  Eigen::VectorXd output;  // same length as the input; units of x / s^deriv
  SavitzkyGolaySummary summary;
};

// SciPy `savgol_filter(x, window, order, deriv, delta, mode='interp')`: centred filter in the
// interior; the first/last m outputs evaluate (the deriv-th derivative of) the polynomial
// fitted to the first/last window. Needs x.size() >= window_length.
Result<SavitzkyGolayBatchResult> SavitzkyGolayFilter(const Eigen::Ref<const Eigen::VectorXd>& x,
                                                     const SavitzkyGolayOptions& options,
                                                     int deriv = 0);

// Schafer's −3 dB estimate fc ≈ (N+1)/(3.2·m − 4.6) in units of the Nyquist frequency
// (positioning-math.md §8; R. W. Schafer, "What is a Savitzky-Golay filter?", IEEE SPM 2011;
// meant for m >= 25 and N < m).
double SchaferCutoffNyquist(int polynomial_order, int half_width);
Result<double> SchaferCutoffHz(const SavitzkyGolayOptions& options, double sample_rate_hz);

// |H(f)| of a 'dot' coefficient vector (any pos) at frequency f_hz.
double CoefficientGain(const Eigen::Ref<const Eigen::VectorXd>& coeffs, double f_hz,
                       double sample_rate_hz);

// −3 dB point of the centred smoother from its computed frequency response: the first
// frequency where |H(f)| = 1/sqrt(2), bracketed by a scan and refined by bisection.
struct CutoffResult {
  double cutoff_hz = 0.0;
  int bisection_iterations = 0;
  bool converged = false;
  std::string message;
};
Result<CutoffResult> SavitzkyGolayCutoffHz(const SavitzkyGolayOptions& options,
                                           double sample_rate_hz);

// Centred estimate of one sample: the smoothed value and the first derivative (per
// delta_s unit, i.e. per second when delta_s is the sample period).
struct SavitzkyGolayEstimate {
  double value = 0.0;
  double first_derivative = 0.0;
};

// Causal streaming SG. Each Push() returns, once the window is full, the centred estimate of
// the sample pushed latency_samples() = m pushes earlier (window_length − 1 samples after
// the start). O(window) per sample, no allocation per sample: doubled ring buffers (each
// sample is written at i and i + W, so the window is always contiguous), one oldest-first
// and one newest-first, and one fused loop over the m pairs folded about the centre (the
// centred smoother is symmetric, the derivative antisymmetric): half the multiplications
// of two 301-tap dot products. Produces the interior of SavitzkyGolayFilter up to rounding
// (a different summation order).
class StreamingSavitzkyGolay {
 public:
  static Result<StreamingSavitzkyGolay> Create(const SavitzkyGolayOptions& options);

  // Returns false while the window is filling (estimate untouched).
  bool Push(double x, SavitzkyGolayEstimate* estimate);
  // The same without the derivative (half the arithmetic): *value is bit-identical to Push()'s
  // estimate.value.
  bool PushValue(double x, double* value);
  void Reset();
  // Checkpoint (session pipeline): the window's samples and positions; Load() needs a filter
  // created with the same options.
  void Save(ArchiveWriter* w) const;
  Status Load(ArchiveReader* r);

  int latency_samples() const { return half_width_; }
  int window_length() const { return window_; }
  const Eigen::VectorXd& smoothing_coefficients() const { return coefficients_->c0; }
  const Eigen::VectorXd& derivative_coefficients() const { return coefficients_->c1; }

 private:
  StreamingSavitzkyGolay() = default;
  // Stores x in the window; once it is full, points old (oldest first) and young (newest first)
  // at it and returns true.
  bool Advance(double x, const double** old, const double** young);

  int window_ = 0;
  int half_width_ = 0;
  int write_ = 0;           // next slot in [0, window_)
  long long count_ = 0;     // samples pushed since Reset()
  int write_reversed_ = 0;  // slot of the next sample in reversed_, counts down
  // Immutable, so copies of a filter share them (a session's runners smooth six channels with
  // one window: 7 kB of coefficients each at 301 taps).
  struct Coefficients {
    Eigen::VectorXd c0, c1;
    // Folded coefficients k < m: (c0[k] + c0[W−1−k])/2 and (c1[k] − c1[W−1−k])/2.
    Eigen::VectorXd c0_folded, c1_folded;
  };
  std::shared_ptr<const Coefficients> coefficients_;
  std::vector<double> ring_;      // 2 * window_, oldest first from write_
  std::vector<double> reversed_;  // 2 * window_, newest first from write_reversed_ + 1
};

namespace internal {
// Dot-product kernels (SSE2 when available; exposed for the benchmarks).
// out0 = Σ c0[k]·x[k], out1 = Σ c1[k]·x[k] in one pass (the unfolded alternative to
// FoldedDualDot). The lane structure of the c0 sum does not depend on c1, so SingleDot()
// (the batch interior) gives bit-identical sums.
void DualDot(const double* x, const double* c0, const double* c1, int n, double* out0,
             double* out1);
double SingleDot(const double* x, const double* c, int n);
// value = c0_mid·x_mid + Σ_{k<m} c0f[k]·(old[k] + young[k]),
// deriv = Σ_{k<m} c1f[k]·(old[k] − young[k]); old oldest-first, young newest-first.
void FoldedDualDot(const double* old, const double* young, const double* c0f, const double* c1f,
                   int m, double c0_mid, double x_mid, double* value, double* deriv);
// FoldedDualDot's value alone, with the same lanes: bit-identical to its `value`.
double FoldedDot(const double* old, const double* young, const double* c0f, int m, double c0_mid,
                 double x_mid);
// FoldedDualDot (FoldedDot with deriv null) with the given clone (core/common/simd.h), which
// the CPU must support; those two take SelectedSimdLevel()'s. Both clones give the same bits.
void FoldedDualDotWith(SimdLevel level, const double* old, const double* young, const double* c0f,
                       const double* c1f, int m, double c0_mid, double x_mid, double* value,
                       double* deriv);
}  // namespace internal

}  // namespace accelpos::signal
