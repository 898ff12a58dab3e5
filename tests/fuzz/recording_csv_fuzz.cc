// ParseRecordingCsv on arbitrary bytes; whatever parses must survive RecordingToCsv and parse
// back equivalent (formats.md round trip, bit-identical values).
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <string_view>

#include "core/io/recording_csv.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  accelpos::Result<accelpos::Recording> first = accelpos::ParseRecordingCsv(text);
  if (!first.ok()) {
    if (first.status().message().empty()) std::abort();  // every refusal must say why
    return 0;
  }
  const std::string written = accelpos::RecordingToCsv(*first);
  accelpos::Result<accelpos::Recording> second = accelpos::ParseRecordingCsv(written);
  if (!second.ok()) {
    std::fprintf(stderr, "re-parse failed: %s\n", second.status().ToString().c_str());
    std::abort();
  }
  std::string why;
  if (!accelpos::RecordingsEquivalent(*first, *second, &why)) {
    std::fprintf(stderr, "round trip differs: %s\n", why.c_str());
    std::abort();
  }
  if (accelpos::RecordingToCsv(*second) != written) std::abort();  // writing is a fixed point
  return 0;
}
