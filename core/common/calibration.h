#pragma once
// A sensor set's calibration (formats.md, "Calibration (JSON)", accelpos-calibration-v1).
// Each optional member is a *component* that storage versions on its own; its provenance
// and sigma travel with it. Sensor models (formats.md, the seed's Eq. 3-3 and 4-9):
//   gyro:          raw = offset + offset_drift_per_s * t + sensitivity_per_rad_s * omega
//   accelerometer: raw = bias + S * (f / g),  S symmetric 2x2, f specific force (sensor axes)

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/eigen_types.h"
#include "core/common/recording.h"

namespace accelpos {

inline constexpr double kStandardGravityMps2 = 9.80665;

// Where a calibration value came from (formats.md "provenance"). Its implicit constructors are
// noexcept by the members' declarations; clang-tidy follows nlohmann::json's null construction
// into code that can throw only for other value types (as for storage's CalibrationVersion).
// NOLINTNEXTLINE(bugprone-exception-escape)
struct Provenance {
  std::string method;            // e.g. "integral-correction", "dual-position/joint"
  std::string recording_sha256;  // hex digest of the source recording, empty if none
  std::int64_t samples = 0;      // samples used
  std::optional<double> spread;  // spread across repetitions (unit of the value, or % where
                                 // the method says so in `details`)
  std::string created_at;        // ISO 8601 UTC
  std::string by;                // command, session id or principal
  nlohmann::json details;        // method-specific: segments found, warnings, ... (object)
  bool operator==(const Provenance&) const = default;
};

struct ArmaModel {
  int p = 0;
  int q = 0;
  std::vector<double> ar;  // statsmodels' arparams sign convention (positioning-math.md §8)
  std::vector<double> ma;  // statsmodels' maparams sign convention
  double sigma2 = 0.0;     // innovation variance, (rad/s)^2
  bool operator==(const ArmaModel&) const = default;
};

// gyro.noise_model component. (The NOLINT: Provenance's json false positive, above.)
// NOLINTNEXTLINE(bugprone-exception-escape)
struct GyroNoiseModel {
  std::optional<ArmaModel> arma;
  std::optional<double> notch_hz;
  nlohmann::json allan;  // IEEE coefficients, units in their names (object)
  std::optional<Provenance> provenance;
  bool operator==(const GyroNoiseModel&) const = default;
};

// gyro.filter component: complementary filter settings (seed Figure 5-3).
struct GyroFilterSettings {
  int sg_order = 4;
  int sg_window = 301;
  std::optional<double> notch_hz;
  double notch_bandwidth_hz = 0.5;
  std::optional<double> hf_q;  // q_s of the HF Kalman filter, (rad/s)^2 per sample
  std::optional<Provenance> provenance;
  bool operator==(const GyroFilterSettings&) const = default;
};

struct GyroCalibration {
  // gyro.offset component
  double offset = 0.0;              // raw units
  double offset_drift_per_s = 0.0;  // raw units per second
  std::optional<double> offset_sigma;
  std::optional<Provenance> offset_provenance;
  // gyro.sensitivity component
  double sensitivity_per_rad_s = 1.0;  // raw units per rad/s; never 0
  std::optional<double> sensitivity_sigma;
  std::optional<Provenance> sensitivity_provenance;

  std::optional<GyroNoiseModel> noise_model;
  std::optional<GyroFilterSettings> filter;
  bool operator==(const GyroCalibration&) const = default;
};

struct AccelCalibration {
  // accel.<k>.bias
  Vec2 bias = Vec2::Zero();  // raw units
  std::optional<Vec2> bias_sigma;
  std::optional<Provenance> bias_provenance;
  // accel.<k>.sensitivity: raw units per g, symmetric, det != 0
  Mat2 sensitivity_per_g = Mat2::Identity();
  std::optional<Mat2> sensitivity_sigma;
  std::optional<Provenance> sensitivity_provenance;
  // accel.<k>.alignment, relative to a1 (a1 itself: 0, false)
  double delta_rad = 0.0;  // rotation from this sensor's axes to a1's axes
  bool mirrored = false;   // mounted face down relative to a1 (positioning-math.md §1)
  std::optional<double> delta_sigma_rad;
  std::optional<Provenance> alignment_provenance;
  bool operator==(const AccelCalibration&) const = default;
};

struct Calibration {
  std::string sensor_set;
  RawUnits raw_units = RawUnits::kVolts;
  double gravity_mps2 = kStandardGravityMps2;
  std::optional<GyroCalibration> gyro;
  std::array<std::optional<AccelCalibration>, kMaxAccelerometers> accelerometers;
  // Fields this version of accelpos does not know, kept verbatim for round trips.
  nlohmann::json unknown_fields = nlohmann::json::object();
  bool operator==(const Calibration&) const = default;

  // The identity calibration for an SI recording (formats.md: offset 0, sensitivity 1,
  // bias 0, S = g I) with accelerometers a1..a<accel_count>.
  static Calibration IdentitySi(int accel_count, double gravity_mps2 = kStandardGravityMps2);
};

}  // namespace accelpos
