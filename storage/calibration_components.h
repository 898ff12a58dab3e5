#pragma once
// A Calibration split into the components that storage versions on its own (formats.md,
// "Optional fields, each one a component") and merged back. Each component's value is a JSON
// object with the formats.md field names, and its sigma (standard uncertainty) an object of
// the same shape holding the fields that have one, as the calibration file nests them under
// "sigma" (formats.md: "same shape as the value"):
//   gyro.offset            {"offset", "offset_drift_per_s"}        sigma {"offset"}
//   gyro.sensitivity       {"sensitivity_per_rad_s"}               sigma {"sensitivity_per_rad_s"}
//   gyro.noise_model       {"arma": {"p","q","ar","ma","sigma2"}, "notch_hz", "allan"}
//   gyro.filter            {"sg_order","sg_window","notch_hz","notch_bandwidth_hz","hf_q"}
//   accel.<k>.bias         {"bias": [x, y]}                        sigma {"bias": [x, y]}
//   accel.<k>.sensitivity  {"sensitivity_per_g": [[xx,xy],[yx,yy]]} sigma {"sensitivity_per_g"}
//   accel.<k>.alignment    {"delta_rad", "mirrored"}               sigma {"delta_rad"}
// Readers also accept the bare field (a number, [x, y], 2x2) that rows stored by earlier
// builds hold, so no migration rewrites stored rows.
// Provenance as formats.md "provenance" plus "details".

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/calibration.h"
#include "core/common/status.h"
#include "storage/types.h"

namespace accelpos::storage {

struct ComponentValue {
  std::string component;  // "gyro.offset", "accel.a2.bias", ...
  nlohmann::json value;   // object, shape above
  nlohmann::json sigma;   // null when the component has none
  std::optional<Provenance> provenance;
  bool operator==(const ComponentValue&) const = default;
};

// True for the names in the table above (k = a1..a8).
bool IsKnownComponent(const std::string& component);

// Every component present in `calibration`, in a fixed order (gyro first, then a1, a2, ...).
// a1's alignment is left out while it is the identity (0, not mirrored) with no sigma and no
// provenance: it is a1's frame by definition.
std::vector<ComponentValue> SplitIntoComponents(const Calibration& calibration);

// Fills `base` (sensor_set, raw_units, gravity_mps2 and any components already there) with
// `components`; a later entry for the same component wins. A gyro or accelerometer that gets
// only some of its components keeps the defaults of core's types for the others. Errors
// name the component and field.
Result<Calibration> MergeComponents(Calibration base,
                                    const std::vector<ComponentValue>& components);

// A proposed version of `component` for `sensor_set`, with its value, sigma and provenance (what
// CalibrationService.Compute and a session's in-session refinement store); the store sets the
// id, version and times, the caller any other field.
CalibrationVersion ProposedVersionOf(const std::string& sensor_set,
                                     const ComponentValue& component);

// Checks that one component's value and sigma parse (what MergeComponents would accept).
Status ValidateComponent(const ComponentValue& component);

// `sigma` in the unified shape above: a bare field of an earlier build (or of a caller that
// sent one) becomes {"<field>": sigma}; an object or null is returned as it is. Components
// without a sigma field (noise model, filter) are returned unchanged.
nlohmann::json CanonicalSigma(const std::string& component, const nlohmann::json& sigma);

nlohmann::json ProvenanceToJson(const Provenance& provenance);
Result<Provenance> ProvenanceFromJson(const nlohmann::json& json);

}  // namespace accelpos::storage
