#include "core/common/recording.h"

#include <fmt/format.h>

namespace accelpos {

const char* RawUnitsName(RawUnits units) {
  switch (units) {
    case RawUnits::kVolts:
      return "volts";
    case RawUnits::kCounts:
      return "counts";
    case RawUnits::kSi:
      return "si";
  }
  return "volts";
}

Result<RawUnits> ParseRawUnits(const std::string& text) {
  if (text == "volts") return RawUnits::kVolts;
  if (text == "counts") return RawUnits::kCounts;
  if (text == "si") return RawUnits::kSi;
  return InvalidArgument("units must be one of volts, counts, si (got '" + text + "')");
}

// fmt rather than "a" + std::to_string(): GCC 12 emits a false -Wrestrict at -O3.
std::string AccelName(int index) { return fmt::format("a{}", index + 1); }

int ChannelSet::AccelCount() const {
  int n = 0;
  for (bool b : accel) n += b ? 1 : 0;
  return n;
}

int ChannelSet::AccelSpan() const {
  for (int i = kMaxAccelerometers - 1; i >= 0; --i) {
    if (accel[i]) return i + 1;
  }
  return 0;
}

}  // namespace accelpos
