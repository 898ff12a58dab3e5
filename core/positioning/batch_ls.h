#pragma once
// Batch linear least squares for a whole recording (positioning-math.md §3, §5 "batch"):
// with omega and alpha from the Savitzky–Golay smoother and its derivative, the difference
// equation d = (alpha J − omega² I) l and the mean equation s − g(psi) = (alpha J − omega² I) r
// are linear in l and r. Each is solved by Huber-weighted IRLS with the errors-in-variables
// correction of §10 (noise in the derived alpha shrinks the estimate; its variance is
// measured in the initial static period, or pooled over given holds, and removed from the
// normal matrix; samples are selected on a twice-smoothed alpha so the selection does not
// pick alpha noise).
//
// Memory: the converted channels of the whole recording, 8 doubles per sample (64 B/sample).

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "core/common/calibration.h"
#include "core/common/positioning_result.h"
#include "core/common/recording.h"
#include "core/common/status.h"

namespace accelpos::positioning {

struct BatchLsOptions {
  double sg_window_s = 0.301;            // smoother span (seed: 301 samples at 1 kHz)
  int sg_order = 4;                      // seed
  double min_excitation_rad2_s2 = 0.05;  // a sample is used when sqrt(omega⁴ + alpha²) ≥ this
  double initial_static_s = 1.0;         // span used for psi0 and the alpha-noise variance
  double huber_k = 1.345;                // Huber threshold in robust sigmas (95 % efficiency)
  int max_irls_iterations = 20;
  bool errors_in_variables_correction = true;
  // Static holds (inclusive sample index ranges, e.g. from calibration::FindHolds) over which
  // the alpha and omega noise variances of the errors-in-variables corrections are measured
  // (pooled, each hold's own mean removed, half a smoother window cut at both ends where the
  // smoother spreads the motion in). Empty: the initial static period alone. The initial
  // second holds only a few independent values of the smoothed alpha (its correlation time
  // is ≈ a tenth of the window), so its variance comes out low and noisy; the pooled holds
  // of a session give many more.
  std::vector<std::pair<std::int64_t, std::int64_t>> noise_ranges;
  Status Validate() const;
};

struct BatchLsSummary {
  int samples_used = 0;
  int irls_iterations_l = 0;
  int irls_iterations_r = 0;
  double excitation = 0.0;  // E = Σ (omega⁴ + alpha²) dt over used samples (§12)
  double psi0_rad = 0.0;
  double alpha_noise_variance = 0.0;  // (rad/s²)², from the initial static period
  double residual_rms_l_mps2 = 0.0;
  double residual_rms_r_mps2 = 0.0;
  std::string message;
};

struct BatchLsResult {
  PositioningResult result;  // method "batch-ls"
  BatchLsSummary summary;
};

// The recording must carry gyro, a1 and a2 (others are ignored); `calibration` converts raw
// values (Calibration::IdentitySi for an SI recording without one). a2's delta/mirrored come
// from the calibration.
Result<BatchLsResult> SolveBatchLs(const Recording& recording, const Calibration& calibration,
                                   const BatchLsOptions& options = {});

}  // namespace accelpos::positioning
