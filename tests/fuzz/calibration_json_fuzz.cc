// ParseCalibrationJson on arbitrary bytes; whatever parses must survive CalibrationToJson and
// parse back equal (unknown fields included).
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <string_view>

#include "core/io/calibration_json.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  accelpos::Result<accelpos::Calibration> first = accelpos::ParseCalibrationJson(text);
  if (!first.ok()) {
    if (first.status().message().empty()) std::abort();
    return 0;
  }
  const std::string written = accelpos::CalibrationToJson(*first);
  accelpos::Result<accelpos::Calibration> second = accelpos::ParseCalibrationJson(written);
  if (!second.ok()) {
    std::fprintf(stderr, "re-parse failed: %s\n%s\n", second.status().ToString().c_str(),
                 written.c_str());
    std::abort();
  }
  if (!(*first == *second)) {
    std::fprintf(stderr, "round trip differs:\n%s\n", written.c_str());
    std::abort();
  }
  return 0;
}
