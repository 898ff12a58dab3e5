#include "server/log.h"

#include <atomic>
#include <ctime>
#include <memory>

#include <grpc/support/log.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

namespace accelpos::server {
namespace {

constexpr std::string_view kLoggerName = "accelpos-server";

// Set once by ConfigureLogging before the server starts; read by every LogEvent.
std::atomic<LogFormat> g_format{LogFormat::kText};

bool NeedsQuotes(std::string_view s) {
  if (s.empty()) return true;
  for (const char c : s) {
    if (c == ' ' || c == '=' || c == '"' || static_cast<unsigned char>(c) < 0x20) return true;
  }
  return false;
}

std::string Rfc3339Utc(std::chrono::system_clock::time_point at) {
  const auto ms =
      std::chrono::duration_cast<std::chrono::milliseconds>(at.time_since_epoch()).count();
  const std::time_t seconds = static_cast<std::time_t>(ms / 1000);
  std::tm tm{};
  gmtime_r(&seconds, &tm);
  char buf[40];
  const size_t n = std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%S", &tm);
  std::snprintf(buf + n, sizeof buf - n, ".%03dZ", static_cast<int>(ms % 1000));
  return buf;
}

// gRPC's gpr_log lines, as events of the same logger (severity mapped one to one).
void GrpcLogToSpdlog(gpr_log_func_args* args) {
  const spdlog::level::level_enum level =
      args->severity == GPR_LOG_SEVERITY_ERROR  ? spdlog::level::err
      : args->severity == GPR_LOG_SEVERITY_INFO ? spdlog::level::info
                                                : spdlog::level::debug;
  LogEvent(level, args->message ? args->message : "",
           {{"source", "grpc"}, {"file", args->file ? args->file : ""}, {"line", args->line}});
}

}  // namespace

Result<LogFormat> ParseLogFormat(std::string_view name) {
  if (name == "text") return LogFormat::kText;
  if (name == "json") return LogFormat::kJson;
  return InvalidArgument("'" + std::string(name) + "' is not text or json");
}

Result<spdlog::level::level_enum> ParseLogLevel(std::string_view name) {
  const spdlog::level::level_enum level = spdlog::level::from_str(std::string(name));
  // from_str maps every unknown name to off: only "off" itself may mean off.
  if (level == spdlog::level::off && name != "off") {
    return InvalidArgument("'" + std::string(name) +
                           "' is not trace, debug, info, warn, error, critical or off");
  }
  return level;
}

std::string FormatLogEvent(LogFormat format, spdlog::level::level_enum level,
                           std::string_view logger, std::string_view msg,
                           const nlohmann::ordered_json& fields,
                           std::chrono::system_clock::time_point at) {
  if (format == LogFormat::kJson) {
    nlohmann::ordered_json line;
    line["ts"] = Rfc3339Utc(at);
    const auto level_name = spdlog::level::to_string_view(level);
    line["level"] = std::string(level_name.data(), level_name.size());
    line["logger"] = std::string(logger);
    line["msg"] = std::string(msg);
    if (fields.is_object()) {
      for (const auto& [key, value] : fields.items()) {
        if (!line.contains(key)) line[key] = value;  // ts/level/logger/msg cannot be replaced
      }
    }
    // Invalid UTF-8 (a peer's bytes in a message) is replaced, never thrown.
    return line.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  }
  std::string out(msg);
  if (fields.is_object()) {
    for (const auto& [key, value] : fields.items()) {
      out += ' ';
      out += key;
      out += '=';
      if (value.is_string() && !NeedsQuotes(value.get_ref<const std::string&>())) {
        out += value.get_ref<const std::string&>();
      } else {
        out += value.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
      }
    }
  }
  return out;
}

void ConfigureLogging(LogFormat format, spdlog::level::level_enum level, spdlog::sink_ptr sink) {
  std::shared_ptr<spdlog::logger> logger;
  if (sink) {
    logger = std::make_shared<spdlog::logger>(std::string(kLoggerName), std::move(sink));
  } else {
    logger = std::make_shared<spdlog::logger>(
        std::string(kLoggerName), std::make_shared<spdlog::sinks::stderr_color_sink_mt>());
  }
  // JSON lines carry their own time and level: the pattern is the payload alone.
  if (format == LogFormat::kJson) logger->set_pattern("%v");
  logger->set_level(level);
  logger->flush_on(spdlog::level::warn);
  g_format.store(format);
  spdlog::set_default_logger(std::move(logger));
  gpr_set_log_function(GrpcLogToSpdlog);
}

void LogEvent(spdlog::level::level_enum level, std::string_view msg,
              const nlohmann::ordered_json& fields) {
  auto* logger = spdlog::default_logger_raw();
  if (!logger->should_log(level)) return;
  logger->log(level, "{}",
              FormatLogEvent(g_format.load(std::memory_order_relaxed), level, kLoggerName, msg,
                             fields, std::chrono::system_clock::now()));
}

}  // namespace accelpos::server
