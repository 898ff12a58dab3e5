#pragma once
// In-memory form of an accelpos recording (formats.md, "Recording (CSV)"). Values stay in the
// recording's raw units (volts, counts or SI) until a SensorConverter turns them into
// physical units; nothing here knows about calibrations.

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/common/eigen_types.h"
#include "core/common/status.h"

namespace accelpos {

// Raw units of a recording or of a calibration's sensor models (formats.md `units`).
enum class RawUnits { kVolts, kCounts, kSi };
const char* RawUnitsName(RawUnits units);  // "volts", "counts", "si"
Result<RawUnits> ParseRawUnits(const std::string& text);

// a1 ... a8 (formats.md); index 0 is a1, the body frame.
inline constexpr int kMaxAccelerometers = 8;
std::string AccelName(int index);  // 0 -> "a1"

// Which columns a recording carries.
struct ChannelSet {
  bool gyro = false;
  bool encoder = false;
  bool temp_c = false;
  std::array<bool, kMaxAccelerometers> accel{};

  int AccelCount() const;
  // Highest present accelerometer index + 1 (a1..aK all present is the usual case).
  int AccelSpan() const;
  bool operator==(const ChannelSet&) const = default;
};

// One row. Fixed size (no allocation per sample). Channels absent from the recording hold
// NaN. Accelerometer readings are in each sensor's own axes, raw units.
struct Sample {
  static constexpr double kAbsent = std::numeric_limits<double>::quiet_NaN();
  double t_s = 0.0;
  double gyro = kAbsent;         // raw (volts/counts) or rad/s (si)
  double encoder_rad = kAbsent;  // reference link angle, rad
  double temp_c = kAbsent;
  std::array<Vec2, kMaxAccelerometers> accel = MakeAbsentAccel();

 private:
  static std::array<Vec2, kMaxAccelerometers> MakeAbsentAccel() {
    std::array<Vec2, kMaxAccelerometers> a;
    for (auto& v : a) v.setConstant(kAbsent);
    return a;
  }
};

struct RecordingHeader {
  RawUnits units = RawUnits::kVolts;
  std::string sensor_set;  // empty when the file does not say
  ChannelSet channels;
  // Every `# key: value` metadata comment in file order (units and sensor_set included).
  std::vector<std::pair<std::string, std::string>> metadata;
};

struct Recording {
  RecordingHeader header;
  std::vector<Sample> samples;
};

}  // namespace accelpos
