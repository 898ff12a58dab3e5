#include "storage/types.h"

#include <cstdio>
#include <ctime>

#include <fmt/core.h>

namespace accelpos::storage {

std::string FormatTimeUtc(TimeUs t_us) {
  // Floor division so that times before 1970 still print a valid date.
  std::int64_t seconds = t_us / 1000000;
  std::int64_t micros = t_us % 1000000;
  if (micros < 0) {
    micros += 1000000;
    seconds -= 1;
  }
  const std::time_t tt = static_cast<std::time_t>(seconds);
  std::tm tm{};
  gmtime_r(&tt, &tm);
  return fmt::format("{:04d}-{:02d}-{:02d}T{:02d}:{:02d}:{:02d}.{:06d}Z", tm.tm_year + 1900,
                     tm.tm_mon + 1, tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, micros);
}

Result<TimeUs> ParseTimeUtc(const std::string& text) {
  int year = 0, month = 0, day = 0, hour = 0, minute = 0, second = 0, consumed = 0;
  if (std::sscanf(text.c_str(), "%4d-%2d-%2dT%2d:%2d:%2d%n", &year, &month, &day, &hour, &minute,
                  &second, &consumed) != 6) {
    return InvalidArgument("time '" + text + "' is not YYYY-MM-DDTHH:MM:SS[.ffffff]Z");
  }
  std::int64_t micros = 0;
  std::size_t pos = static_cast<std::size_t>(consumed);
  if (pos < text.size() && text[pos] == '.') {
    int digits = 0;
    for (++pos; pos < text.size() && text[pos] >= '0' && text[pos] <= '9'; ++pos, ++digits) {
      if (digits < 6) micros = micros * 10 + (text[pos] - '0');
    }
    if (digits == 0) return InvalidArgument("time '" + text + "': no digits after '.'");
    for (; digits < 6; ++digits) micros *= 10;
  }
  if (pos + 1 != text.size() || text[pos] != 'Z') {
    return InvalidArgument("time '" + text + "' must end in 'Z' (UTC)");
  }
  std::tm tm{};
  tm.tm_year = year - 1900;
  tm.tm_mon = month - 1;
  tm.tm_mday = day;
  tm.tm_hour = hour;
  tm.tm_min = minute;
  tm.tm_sec = second;
  const std::time_t seconds = timegm(&tm);
  return static_cast<TimeUs>(seconds) * 1000000 + micros;
}

const char* CalibrationStatusName(CalibrationStatus status) {
  return status == CalibrationStatus::kAccepted ? "accepted" : "proposed";
}

const char* SessionStateName(SessionState state) {
  switch (state) {
    case SessionState::kOpen:
      return "open";
    case SessionState::kClosed:
      return "closed";
    case SessionState::kExpired:
      return "expired";
  }
  return "open";
}

const char* ResultKindName(ResultKind kind) {
  return kind == ResultKind::kFinal ? "final" : "periodic";
}

const char* ConvergenceStateName(ConvergenceState state) {
  switch (state) {
    case ConvergenceState::kConverging:
      return "converging";
    case ConvergenceState::kConverged:
      return "converged";
    case ConvergenceState::kNotConverged:
      return "not-converged";
  }
  return "converging";
}

}  // namespace accelpos::storage
