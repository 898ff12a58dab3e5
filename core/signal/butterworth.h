#pragma once
// Butterworth IIR filters as second-order sections (positioning-math.md §8: the LF branch of
// the complementary filter uses a band-stop at the ~2.5 Hz periodic gyro error).
//
// Design follows SciPy 1.10 `butter(n, Wn, btype, fs=fs, output='sos')` step by step: the
// analog prototype (buttap), prewarping, lp2lp/lp2hp/lp2bp/lp2bs_zpk, bilinear_zpk at fs = 2,
// and zpk2sos with pairing 'nearest' (same pole/zero pairing and section order as SciPy).
// Filtering: `sosfilt` (Direct-Form II transposed) streaming or batch, and the zero-phase
// `sosfiltfilt` with SciPy's default odd padding and `sosfilt_zi` initial conditions.

#include <array>
#include <complex>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/common/status.h"

namespace accelpos::signal {

enum class FilterBand { kLowPass, kHighPass, kBandPass, kBandStop };
const char* FilterBandName(FilterBand band);  // "lowpass", ... (SciPy's btype)

inline constexpr int kMaxButterworthOrder = 16;
// Band filters of order n have n sections; low/high-pass ceil(n/2).
inline constexpr int kMaxSosSections = kMaxButterworthOrder;

struct ButterworthOptions {
  FilterBand band = FilterBand::kLowPass;
  int order = 4;                // n, 1..kMaxButterworthOrder
  double cutoff_hz = 10.0;      // low/high-pass corner, or the lower band edge
  double cutoff_high_hz = 0.0;  // upper band edge (band-pass/-stop only)
  double sample_rate_hz = 1000.0;
  Status Validate() const;
};

// H(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2); SciPy's row [b0 b1 b2 1 a1 a2].
struct SecondOrderSection {
  double b0 = 1.0, b1 = 0.0, b2 = 0.0;
  double a1 = 0.0, a2 = 0.0;
};

struct ButterworthSummary {
  int num_sections = 0;
  double max_pole_radius = 0.0;  // < 1 for a stable design
  bool stable = false;
  std::string message;
};

struct ButterworthDesign {
  std::vector<SecondOrderSection> sections;
  // Digital zeros/poles/gain before pairing (for inspection and tests).
  std::vector<std::complex<double>> zeros, poles;
  double gain = 1.0;
  ButterworthSummary summary;
};

Result<ButterworthDesign> DesignButterworth(const ButterworthOptions& options);

// Frequency response of the cascade at f_hz.
std::complex<double> SosResponse(const std::vector<SecondOrderSection>& sections, double f_hz,
                                 double sample_rate_hz);

// SciPy `sosfilt_zi`: the per-section state of the step response's steady state (scale by
// the first sample to start without a transient). Row s is section s's [z0, z1].
std::vector<std::array<double, 2>> SosFiltZi(const std::vector<SecondOrderSection>& sections);

// Causal streaming cascade, Direct-Form II transposed as SciPy's sosfilt. Fixed-size arrays:
// no allocation at all after Create().
class SosFilter {
 public:
  static Result<SosFilter> Create(const std::vector<SecondOrderSection>& sections);

  double Process(double x) {
    for (int s = 0; s < num_sections_; ++s) {
      const SecondOrderSection& c = sections_[s];
      std::array<double, 2>& z = state_[s];
      const double y = c.b0 * x + z[0];
      z[0] = c.b1 * x - c.a1 * y + z[1];
      z[1] = c.b2 * x - c.a2 * y;
      x = y;
    }
    return x;
  }
  void Reset();  // zero state
  // Steady state for a constant input x0 (sosfilt_zi · x0): no start-up transient.
  void ResetToSteadyState(double x0);
  void SetState(const std::vector<std::array<double, 2>>& state);
  int num_sections() const { return num_sections_; }

 private:
  SosFilter() = default;
  int num_sections_ = 0;
  std::array<SecondOrderSection, kMaxSosSections> sections_{};
  std::array<std::array<double, 2>, kMaxSosSections> state_{};
  std::array<std::array<double, 2>, kMaxSosSections> zi_{};
};

// SciPy `sosfilt(sos, x)` from zero state.
Result<Eigen::VectorXd> SosFilt(const std::vector<SecondOrderSection>& sections,
                                const Eigen::Ref<const Eigen::VectorXd>& x);

// SciPy 1.10 `sosfiltfilt(sos, x, padtype='odd', padlen=None)`: odd extension by
// padlen = 3·(2·n_sections + 1 − min(#b2 == 0, #a2 == 0)) samples (padlen_samples < 0 means
// that default), forward pass from sosfilt_zi·ext[0], backward pass from sosfilt_zi·y[end].
// Needs x.size() > padlen.
Result<Eigen::VectorXd> SosFiltFilt(const std::vector<SecondOrderSection>& sections,
                                    const Eigen::Ref<const Eigen::VectorXd>& x,
                                    int padlen_samples = -1);
int DefaultSosFiltFiltPadlen(const std::vector<SecondOrderSection>& sections);

}  // namespace accelpos::signal
