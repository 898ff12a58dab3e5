#pragma once
// Shared preparation for the batch positioning solvers (positioning-math.md §3, §5 "batch",
// §10): raw → SI with a SensorConverter, split into gap-free stretches (formats.md: no
// differentiation across a gap), every term smoothed by ONE zero-phase Savitzky–Golay filter,
// and the gyro-noise statistics of the initial static period used by the errors-in-variables
// corrections. Written for the norm-constraint solver; batch_ls.cc does the same steps inline
// (a1-frame forces, one stretch) and can move onto this.
//
// Per stretch, with SG the smoother (window `sg_window_s`, order `sg_order`):
//   omega_sq = SG(omega_raw² − var(omega_raw))   unbiased for omega²: E[(w + e)²] = w² + var(e)
//   alpha    = D5(SG(omega_raw))                 D5 the 5-point central difference
//   f_k      = SG(f_k_raw) (or f_k_raw)          specific force, sensor k's OWN axes
// SG is linear, so SG(alpha J p − omega² p + g_k) = SG(alpha) J p − SG(omega²) p + SG(g_k):
// smoothing every channel with the same filter keeps the dynamic terms matched (smoothing
// omega and squaring afterwards drooped omega² by 1.2e-3 at 2 Hz with 301 taps at 1 kHz).
// D5's gain error is (2π f dt)⁴/30 (5e-11 at 1 Hz, 1 kHz); a 3-point difference's
// (2π f dt)²/6 = 7e-6 would dominate a noise-free fit.
//
// Memory: 3 + 2·(accelerometers) doubles per sample.

#include <array>
#include <cstddef>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "core/common/recording.h"
#include "core/common/sensor_model.h"
#include "core/common/status.h"

namespace accelpos::positioning {

struct BatchChannelOptions {
  double sg_window_s = 0.301;     // smoother span (seed: 301 samples at 1 kHz)
  int sg_order = 4;               // seed
  double initial_static_s = 1.0;  // span of the first stretch used for the gyro noise
  bool smooth_accelerometers = true;
  Status Validate() const;
};

// One gap-free stretch of the recording, samples [begin, end).
struct BatchStretch {
  std::size_t begin = 0;
  std::size_t end = 0;
  Eigen::VectorXd t_s;
  Eigen::VectorXd omega_rad_s;   // SG(omega_raw)
  Eigen::VectorXd omega_sq;      // SG(omega_raw² − var), (rad/s)²
  Eigen::VectorXd alpha_rad_s2;  // D5(SG(omega_raw))
  std::array<Eigen::VectorXd, kMaxAccelerometers> fx_sensor, fy_sensor;  // m/s², own axes
};

struct BatchChannels {
  double dt_s = 0.0;       // median step
  int window_samples = 0;  // SG window actually used (odd)
  double gravity_mps2 = 0.0;
  bool noise_measured = false;        // false: the first stretch had no usable initial static span
  double omega_noise_variance = 0.0;  // (rad/s)², raw gyro, initial static span
  double alpha_noise_variance = 0.0;  // (rad/s²)², the derived alpha there
  std::vector<BatchStretch> stretches;  // only those of >= 3 windows
  int stretches_skipped = 0;            // shorter than 3 windows
  std::size_t samples_skipped = 0;
};

// `accels` selects the accelerometers to convert (each must be in the recording and the
// converter). Fails when no stretch is at least 3 smoother windows long; `job` prefixes the
// messages.
Result<BatchChannels> PrepareBatchChannels(const Recording& recording,
                                           const SensorConverter& converter,
                                           const ChannelSet& accels,
                                           const BatchChannelOptions& options,
                                           std::string_view job);

// tau_int = 1 + 2 Σ_k rho_k of a scalar residual series in time order, summed until rho first
// drops to 0 or below (a standard truncation) or max_lag. The variance of a mean of n
// correlated residuals is tau_int times the white-noise value, so a least-squares covariance
// is inflated by it.
double IntegratedAutocorrelationTime(const std::vector<double>& residuals, int max_lag);

}  // namespace accelpos::positioning
