#pragma once
// Calibration JSON, `accelpos-calibration-v1` (formats.md, "Calibration (JSON)").
//
// Layout beyond the example of formats.md (all optional). A component that shares its object
// with others keeps its sigma and provenance in that object's "sigma" / "provenance" members,
// keyed by field (sigma, same shape as the value) or by component (provenance):
//
//   "gyro": { "offset": 2.40733, "offset_drift_per_s": 0.0, "sensitivity_per_rad_s": 1.4324,
//             "sigma": { "offset": 1e-4, "sensitivity_per_rad_s": 2e-3 },
//             "provenance": { "offset": {...}, "sensitivity": {...} },
//             "noise_model": { "arma": {"p","q","ar","ma","sigma2"}, "notch_hz", "allan": {},
//                              "provenance": {...} },
//             "filter": { "sg_order", "sg_window", "notch_hz", "notch_bandwidth_hz", "hf_q",
//                         "provenance": {...} } },
//   "accelerometers": { "a2": { "bias": [..], "sensitivity_per_g": [[..],[..]],
//             "delta_rad": 0.0132, "mirrored": false,
//             "sigma": { "bias": [..], "sensitivity_per_g": [[..],[..]], "delta_rad": .. },
//             "provenance": { "bias": {...}, "sensitivity": {...}, "alignment": {...} } } }
//
// A provenance object: { "method", "recording_sha256", "samples", "spread", "created_at",
// "by", "details": {} }.
//
// Fields this version does not know are kept, at any depth, in Calibration::unknown_fields
// (a tree mirroring the file: {"gyro": {"vendor_id": 7}}) and written back. Accelerometer
// names a1..a8 are parsed; other names of the form a<digits> (a0, a9, a12) are an error; any
// other name is kept as an unknown field. A missing "format" means v1; another one is refused.
// Missing values take the struct defaults (si: sensitivity_per_g = g I).

#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "core/common/calibration.h"
#include "core/common/status.h"

namespace accelpos {

inline constexpr std::string_view kCalibrationFormat = "accelpos-calibration-v1";

// Parses and validates (ValidateCalibration). Messages name the JSON path.
Result<Calibration> ParseCalibrationJson(std::string_view text);
Result<Calibration> CalibrationFromJson(const nlohmann::json& json);
Result<Calibration> ReadCalibrationFile(const std::string& path);

// Writes every field of the struct (and the unknown fields) in the documented layout.
nlohmann::ordered_json CalibrationToJsonValue(const Calibration& calibration);
std::string CalibrationToJson(const Calibration& calibration, int indent = 2);
// Validates first, then writes a temporary file and renames it.
Status WriteCalibrationFile(const std::string& path, const Calibration& calibration);

// Plausibility rules (documented in calibration_validation.cc): finite values, symmetric
// non-singular sensitivity matrices, non-zero gyro sensitivity, ranges for the raw units.
Status ValidateCalibration(const Calibration& calibration);

// A provenance object on its own (storage versions components separately).
nlohmann::ordered_json ProvenanceToJson(const Provenance& provenance);
Result<Provenance> ProvenanceFromJson(const nlohmann::json& json, const std::string& path);

}  // namespace accelpos
