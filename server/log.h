#pragma once
// Structured logs (issue #7 "Operations"): every line the server writes is one event, a fixed
// phrase (searchable, never formatted into) plus named fields: `session`, `sensor_set`, `seq`,
// `principal`, ... Two formats:
//   text (default, for a terminal): spdlog's "[time] [logger] [level] phrase key=value ...";
//   json (for log collectors):      one object per line,
//     {"ts":"2026-12-14T04:36:51.123Z","level":"info","logger":"accelpos-server",
//      "msg":"session opened","session":"...","sensor_set":"..."}
//     ts is UTC with milliseconds (RFC 3339); the fields follow "msg" in the order given.
// gRPC's own log lines (gpr_log) go through the same logger, so a collector sees one format.
#include <chrono>
#include <string>
#include <string_view>

#include <spdlog/common.h>
#include <nlohmann/json.hpp>

#include "core/common/status.h"

namespace accelpos::server {

enum class LogFormat { kText, kJson };

// "text" or "json"; anything else is INVALID_ARGUMENT naming the value.
Result<LogFormat> ParseLogFormat(std::string_view name);
// spdlog's level names ("trace", "debug", "info", "warn", "error", "critical", "off").
Result<spdlog::level::level_enum> ParseLogLevel(std::string_view name);

// Makes the default logger write `format` at `level` and above to `sink` (stderr when null:
// stdout carries the server's `listening on` contract), and routes gRPC's logs to it.
void ConfigureLogging(LogFormat format, spdlog::level::level_enum level,
                      spdlog::sink_ptr sink = nullptr);

// One event on the default logger. `fields` must be a JSON object (null: none).
void LogEvent(spdlog::level::level_enum level, std::string_view msg,
              const nlohmann::ordered_json& fields = nullptr);
inline void LogInfo(std::string_view msg, const nlohmann::ordered_json& fields = nullptr) {
  LogEvent(spdlog::level::info, msg, fields);
}
inline void LogWarn(std::string_view msg, const nlohmann::ordered_json& fields = nullptr) {
  LogEvent(spdlog::level::warn, msg, fields);
}
inline void LogError(std::string_view msg, const nlohmann::ordered_json& fields = nullptr) {
  LogEvent(spdlog::level::err, msg, fields);
}

// The payload LogEvent hands spdlog: in text, "msg key=value ..." (a string value is quoted,
// JSON-escaped, when it is empty or holds a space, '=', '"' or a control character); in JSON,
// the whole object, `at` giving "ts".
std::string FormatLogEvent(LogFormat format, spdlog::level::level_enum level,
                           std::string_view logger, std::string_view msg,
                           const nlohmann::ordered_json& fields,
                           std::chrono::system_clock::time_point at);

}  // namespace accelpos::server
