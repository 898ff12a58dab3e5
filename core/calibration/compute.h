#pragma once
// The calibration procedures by KIND (formats.md "Calibration procedures"): one entry point
// for the CLI (`accelpos calib compute`) and later the service. Each kind reads a recording,
// runs its procedure in the recording's raw units and merges its components, each with its
// provenance (method, recording_sha256, samples, spread, created_at, by, details) and sigma,
// into the existing calibration (or a new one), so a calibration is built step by step.
//
// The starting calibration: the existing one; for an SI recording without one the SI
// identity; for a volts recording without one the datasheet nominal values (gyro offset from
// the first hold, 1.4324 V/(rad/s), bias 1.355 V, S = −0.145 V/g I), flagged in the report.

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/calibration.h"
#include "core/common/recording.h"
#include "core/common/status.h"

namespace accelpos::calibration {

enum class CalibrationKind {
  kGyroOffset,
  kIntegralCorrection,
  kGyroSensitivity,
  kAccelBias,
  kDualPosition,
  kAlignment,
  kNoiseModel
};
const std::vector<std::string>& CalibrationKindNames();  // formats.md order
Result<CalibrationKind> ParseCalibrationKind(const std::string& name);

struct ComputeOptions {
  std::string recording_sha256;
  std::string by = "accelpos calib compute";
  std::string created_at;  // empty: now (UTC)
  // ADC step in raw units; < 0: the seed's DAQ for volts (20 V / 2^14), 0 for SI.
  double adc_step = -1.0;
  // Gyro |V − O| at which it saturates (raw); < 0: 75 °/s through the starting sensitivity.
  double gyro_saturation_raw = -1.0;
  double sweep_window_s = 0.5;
  Status Validate() const;
};

struct ComputeOutcome {
  Calibration calibration;  // existing + the new components
  nlohmann::json report;    // what was found (the provenance details and more)
};

Result<ComputeOutcome> ComputeCalibrationComponent(CalibrationKind kind, const Recording& recording,
                                                   const std::optional<Calibration>& existing,
                                                   const ComputeOptions& options);

std::string NowIso8601Utc();

}  // namespace accelpos::calibration
