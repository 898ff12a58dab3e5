#pragma once
// Positioning result JSON (formats.md, "Positioning result (JSON)"): the last line printed by
// `accelpos solve --json`, `upload --json` and `stream --json`.
//
// Keys in the formats.md order: method, converged, converged_after_s, l, r, joint_in_a1,
// distance_a1_a2_m, distance_joint_a1_m, distance_joint_a2_m, sigma, delta_rad,
// accelerometers, then the members of `extra`. With only a1 (has_a2 == false): method,
// converged, converged_after_s, joint_in_a1, distance_joint_a1_m, sigma (its
// distance_joint_a1_m alone), extra. Optional values that are not set are left out. An extra
// member with the name of a documented key is not written (the documented value wins).

#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "core/common/positioning_result.h"
#include "core/common/status.h"

namespace accelpos {

nlohmann::ordered_json PositioningResultToJson(const PositioningResult& result);
// One line, as the CLI prints it.
std::string PositioningResultToJsonLine(const PositioningResult& result);

// The inverse: unknown members go to `extra`; a result without "l" is the a1-only form.
Result<PositioningResult> PositioningResultFromJson(const nlohmann::json& json);
Result<PositioningResult> ParsePositioningResultJson(std::string_view text);

}  // namespace accelpos
