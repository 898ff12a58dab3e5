#pragma once
// Welch power spectral density and a finder for periodic components (positioning-math.md §8:
// the gyro carries a ~2.5 Hz sinusoidal error of ~0.05 °/s on top of white noise; scenarios.md
// gives 0.04 °/s/√Hz). Welch matches SciPy 1.10 `welch(x, fs, window, nperseg, noverlap,
// detrend, scaling='density'|'spectrum', return_onesided=True, average='mean')`; the FFT is
// our own (core/signal/fft.h), any nperseg.

#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/common/status.h"

namespace accelpos::signal {

enum class WelchWindow { kHann, kBoxcar };  // SciPy get_window(..., fftbins=True): periodic
enum class WelchDetrend { kNone, kConstant };
enum class PsdScaling { kDensity, kSpectrum };  // units²/Hz, or units² (power per bin)

struct WelchOptions {
  double sample_rate_hz = 1.0;
  int nperseg = 256;
  int noverlap = -1;  // samples; < 0 means nperseg / 2
  WelchWindow window = WelchWindow::kHann;
  WelchDetrend detrend = WelchDetrend::kConstant;
  PsdScaling scaling = PsdScaling::kDensity;

  int effective_noverlap() const { return noverlap < 0 ? nperseg / 2 : noverlap; }
  Status Validate() const;
};

struct WelchSummary {
  int num_segments = 0;
  double resolution_hz = 0.0;  // fs / nperseg
  // Window's equivalent noise bandwidth fs·Σw²/(Σw)² (1.5 bins for Hann).
  double enbw_hz = 0.0;
  bool bluestein = false;  // nperseg not a power of two
  std::string message;
};

struct WelchResult {
  Eigen::VectorXd freq_hz;  // nperseg/2 + 1 bins, k·fs/nperseg
  Eigen::VectorXd psd;      // one-sided; units of x² / Hz (density) or x² (spectrum)
  PsdScaling scaling = PsdScaling::kDensity;
  WelchSummary summary;
};

Result<WelchResult> Welch(const Eigen::Ref<const Eigen::VectorXd>& x, const WelchOptions& options);

struct PeakFinderOptions {
  double min_frequency_hz = 0.0;  // DC (bin 0) is never a candidate
  double max_frequency_hz = std::numeric_limits<double>::infinity();
  // Peak PSD over the local median floor. White-noise bins of a Welch average over K
  // segments scatter by ~1/sqrt(K); 4 is > 10 sigma for K >= 10, so noise does not trigger it.
  double min_prominence = 4.0;
  // Main-lobe half width in bins over which a sinusoid's power is summed (Hann: 2).
  int lobe_half_width_bins = 2;
  // Bins on each side used for the median noise floor (the lobe excluded).
  int floor_half_width_bins = 30;
  int max_components = 8;
  Status Validate() const;
};

struct PeriodicComponent {
  double frequency_hz = 0.0;  // parabolic interpolation of ln(PSD) over the peak bin ±1
  // Sinusoid amplitude (units of x): sqrt(2·power). power = Σ_lobe (PSD − floor)·Δf, i.e.
  // the PSD peak integrated over the main lobe, which holds the window's ENBW worth of the
  // tone's power whatever its offset from the bin centre (no scalloping loss).
  double amplitude = 0.0;
  double power = 0.0;       // units of x²
  double peak_psd = 0.0;    // density, x²/Hz
  double floor_psd = 0.0;   // local median density, x²/Hz
  double prominence = 0.0;  // peak_psd / floor_psd
  int bin = 0;
};

struct PeakFinderResult {
  std::vector<PeriodicComponent> components;  // by decreasing prominence
  int candidates = 0;                         // local maxima examined
  std::string message;
};

Result<PeakFinderResult> FindPeriodicComponents(const WelchResult& spectrum,
                                                const PeakFinderOptions& options);

}  // namespace accelpos::signal
