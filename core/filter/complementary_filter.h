#pragma once
// The gyro complementary filter of the seed's Figure 5-3 (positioning-math.md §8):
//
//   omega ─┬─ Savitzky–Golay low-pass ── LF ── band-stop (periodic error) ── − fresh offset ─┐
//          └─ (delay m) ─ − LF ── HF ── zero mean ── Kalman (ARMA noise) or Wiener ─────────┴─ +
//
// HF = original − LF, with the original delayed by the SG latency m = window/2 in streaming
// (the streaming SG returns the centred estimate of the sample pushed m pushes earlier).
// The angular acceleration is the SG first derivative of the (offset-free) rate.
// Streaming: the band-stop is the causal Butterworth cascade and the HF filter the
// steady-state Kalman filter; batch: the same stages with the zero-phase sosfiltfilt, the
// SG 'interp' edges, and optionally the non-causal Wiener filter for HF. Every stage is
// switchable. Fresh offsets (static detector, integral correction) are subtracted from LF
// (the SG and the band-stop pass DC, the HF branch blocks it, so the result is the same as
// correcting the input, without a start-up transient in the band-stop).
// Units: the input is omega in rad/s (a calibrated gyro); the output too.

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "core/common/calibration.h"
#include "core/common/status.h"
#include "core/filter/hf_kalman.h"
#include "core/signal/butterworth.h"
#include "core/signal/savitzky_golay.h"

namespace accelpos::filter {

enum class HfMethod {
  kPass,    // HF unchanged (output = LF + HF)
  kDrop,    // HF removed (output = LF)
  kKalman,  // §8 Kalman filter (streaming and batch)
  kWiener,  // non-causal Wiener filter (batch only)
};
const char* HfMethodName(HfMethod method);

// ADC step of the seed's DAQ for the gyro: 20 V / 2^14 through 25 mV/(°/s), in rad/s.
inline constexpr double kSeedGyroAdcStepRadS = 20.0 / 16384.0 / 1.4324;

struct ComplementaryFilterOptions {
  double sample_rate_hz = 1000.0;
  int sg_order = 4;
  int sg_window = 301;
  bool notch = true;  // band-stop in LF
  double notch_hz = 2.5;
  double notch_bandwidth_hz = 0.5;  // stop band [notch − bw/2, notch + bw/2]
  int notch_order = 2;              // Butterworth prototype order (2·order poles)
  bool offset_correction = true;    // subtract the fresh offset from LF
  double initial_offset_rad_s = 0.0;
  HfMethod hf_method = HfMethod::kKalman;
  bool hf_remove_mean = true;     // batch: subtract the HF mean (streaming HF is zero mean by
                                  // construction: the SG passes constants exactly)
  std::optional<ArmaModel> arma;  // HF noise, needed by kKalman / kWiener
  // q_s, (rad/s)² per sample; <= 0: 1e-3 × the ARMA innovation variance (a steady-state
  // random-walk gain of ~sqrt(1e-3) ≈ 0.03, i.e. a ~5 Hz corner at 1 kHz, near the SG's).
  double hf_q = 0.0;
  double measurement_variance = kSeedGyroAdcStepRadS * kSeedGyroAdcStepRadS / 12.0;  // R

  Status Validate() const;
  double EffectiveHfQ() const;
  int latency_samples() const { return sg_window / 2; }

  // From a sensor's calibration record (gyro.filter: sg_order, sg_window, notch_hz,
  // notch_bandwidth_hz, hf_q; gyro.noise_model: arma, notch_hz). Missing notch frequency:
  // notch off; missing ARMA: HF passes (kPass) unless a model is set afterwards.
  static ComplementaryFilterOptions FromCalibration(const GyroCalibration& gyro,
                                                    double sample_rate_hz);
};

struct ComplementaryFilterSummary {
  int latency_samples = 0;
  double sg_cutoff_hz = 0.0;  // Schafer's estimate
  int notch_sections = 0;
  HfMethod hf_method = HfMethod::kPass;
  double hf_q = 0.0;
  HfKalmanSummary kalman;  // kKalman only
  std::string message;
};

struct ComplementaryFilterSample {
  double omega_rad_s = 0.0;   // LF + filtered HF
  double alpha_rad_s2 = 0.0;  // SG first derivative
  double lf_rad_s = 0.0;      // after band-stop and offset
  double hf_rad_s = 0.0;      // before the HF filter
  double hf_filtered_rad_s = 0.0;
};

class StreamingComplementaryFilter {
 public:
  static Result<StreamingComplementaryFilter> Create(const ComplementaryFilterOptions& options);

  // Returns true (and *out) once latency_samples() samples have been pushed beyond the
  // first: the output belongs to the sample pushed latency_samples() pushes earlier.
  bool Push(double omega_rad_s, ComplementaryFilterSample* out);
  // A fresh offset estimate (rad/s): subtracted from LF from the next output on.
  void SetOffset(double offset_rad_s) { offset_rad_s_ = offset_rad_s; }
  double offset() const { return offset_rad_s_; }
  int latency_samples() const { return latency_; }
  void Reset();
  const ComplementaryFilterSummary& summary() const { return summary_; }

 private:
  StreamingComplementaryFilter() = default;
  ComplementaryFilterOptions options_;
  std::optional<signal::StreamingSavitzkyGolay> sg_;
  std::optional<signal::SosFilter> notch_;
  std::optional<HfKalmanFilter> kalman_;
  std::vector<double> delay_;  // latency_ + 1 input samples
  int delay_write_ = 0;
  int latency_ = 0;
  bool notch_primed_ = false;
  double offset_rad_s_ = 0.0;
  ComplementaryFilterSummary summary_;
};

struct ComplementaryFilterBatchResult {
  Eigen::VectorXd omega_rad_s;
  Eigen::VectorXd alpha_rad_s2;
  Eigen::VectorXd lf_rad_s;
  Eigen::VectorXd hf_rad_s;
  Eigen::VectorXd hf_filtered_rad_s;
  ComplementaryFilterSummary summary;
};

// Fresh offsets for the batch filter: (first sample index it applies to, offset rad/s),
// in increasing index order; before the first, options.initial_offset_rad_s.
using OffsetSchedule = std::vector<std::pair<std::int64_t, double>>;

// Needs at least sg_window samples (and more than the band-stop's padding).
Result<ComplementaryFilterBatchResult> ComplementaryFilterBatch(
    const Eigen::Ref<const Eigen::VectorXd>& omega_rad_s, const ComplementaryFilterOptions& options,
    const OffsetSchedule& offsets = {});

}  // namespace accelpos::filter
