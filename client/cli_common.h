#pragma once
// Helpers shared by the offline subcommands.
#include <optional>
#include <string>
#include <string_view>

#include "core/common/calibration.h"
#include "core/common/recording.h"

namespace accelpos::cli {

// The calibration that converts `recording`: the file at `path` when given; the SI identity
// for an SI recording without one. On failure prints one line naming `command` and the
// reason, and returns the exit code (1 unreadable/invalid file, 2 volts/counts without
// --calibration); nullopt on success.
std::optional<int> LoadCalibrationFor(std::string_view command, const std::string& path,
                                      const Recording& recording, Calibration* out);

}  // namespace accelpos::cli
