#pragma once
// RFC 3339 UTC time fields of requests (as_of, since, until, calibration_as_of): one parser
// so every one says the same thing about a bad value.
#include <string>
#include <string_view>

#include "core/common/status.h"
#include "storage/types.h"

namespace accelpos::server {

// `text` as a time; empty → `if_empty`. A bad value is InvalidArgument naming `field`.
inline Result<storage::TimeUs> ParseTimeField(const std::string& text, std::string_view field,
                                              storage::TimeUs if_empty) {
  if (text.empty()) return if_empty;
  auto t = storage::ParseTimeUtc(text);
  if (!t.ok()) return InvalidArgument(std::string(field) + ": " + t.status().message());
  return *t;
}

}  // namespace accelpos::server
