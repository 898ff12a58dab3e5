#include "client/cli_common.h"

#include <algorithm>
#include <cstdio>

#include "client/command_registry.h"
#include "core/io/calibration_json.h"

namespace accelpos::cli {

std::optional<int> LoadCalibrationFor(std::string_view command, const std::string& path,
                                      const Recording& recording, Calibration* out) {
  if (!path.empty()) {
    auto c = ReadCalibrationFile(path);
    if (!c.ok()) {
      std::fprintf(stderr, "accelpos %.*s: %s: %s\n", static_cast<int>(command.size()),
                   command.data(), path.c_str(), c.status().message().c_str());
      return kExitFailed;
    }
    *out = std::move(c).value();
    return std::nullopt;
  }
  if (recording.header.units == RawUnits::kSi) {
    *out = Calibration::IdentitySi(std::max(1, recording.header.channels.AccelSpan()));
    return std::nullopt;
  }
  std::fprintf(stderr, "accelpos %.*s: the recording is in %s: --calibration is required\n",
               static_cast<int>(command.size()), command.data(),
               RawUnitsName(recording.header.units));
  return kExitUsage;
}

}  // namespace accelpos::cli
