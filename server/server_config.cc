#include "server/server_config.h"

#include <cstdlib>
#include <utility>

namespace accelpos::server {

void ServerConfig::ApplyEnvironment(bool listen_from_flag, bool db_from_flag,
                                    bool metrics_from_flag) {
  if (const char* v = std::getenv("ACCELPOS_LISTEN"); v && *v && !listen_from_flag) {
    listen_address = v;
  }
  if (const char* v = std::getenv("ACCELPOS_DB"); v && *v && !db_from_flag) database_path = v;
  if (const char* v = std::getenv("ACCELPOS_METRICS"); v && *v && !metrics_from_flag) {
    metrics_address = v;
  }
  // TLS paths default to empty, so an empty value means the flag was not given.
  for (auto [name, field] : {std::pair{"ACCELPOS_TLS_CERT", &tls_cert_path},
                             std::pair{"ACCELPOS_TLS_KEY", &tls_key_path},
                             std::pair{"ACCELPOS_TLS_CLIENT_CA", &tls_client_ca_path}}) {
    if (const char* v = std::getenv(name); v && *v && field->empty()) *field = v;
  }
}

Status CheckListenerExposure(const ServerConfig& config, bool tokens_exist) {
  if (config.insecure || IsLoopbackHost(config.listen_address)) return Status::Ok();
  if (!config.tls_enabled()) {
    return FailedPrecondition("refusing to listen on non-loopback address " +
                              config.listen_address +
                              " without TLS and tokens (--tls-cert/--tls-key, then a token from "
                              "`accelpos-server --create-token admin`); pass --insecure to do it "
                              "anyway");
  }
  if (!tokens_exist) {
    return FailedPrecondition("refusing to listen on non-loopback address " +
                              config.listen_address +
                              " with TLS but no tokens (every caller would be admin): create one "
                              "first with `accelpos-server --db FILE --create-token admin`, or "
                              "pass --insecure");
  }
  return Status::Ok();
}

bool IsLoopbackHost(const std::string& host_port) {
  std::string host = host_port;
  if (!host.empty() && host.front() == '[') {
    const auto close = host.find(']');
    host = host.substr(1, close == std::string::npos ? std::string::npos : close - 1);
    return host == "::1";
  }
  const auto colon = host.rfind(':');
  if (colon != std::string::npos) host = host.substr(0, colon);
  return host == "localhost" || host.rfind("127.", 0) == 0;
}

Status ServerConfig::Validate() const {
  const auto colon = listen_address.rfind(':');
  if (colon == std::string::npos || colon + 1 == listen_address.size()) {
    return InvalidArgument("--listen must be HOST:PORT (got '" + listen_address + "')");
  }
  if (tls_cert_path.empty() != tls_key_path.empty()) {
    return InvalidArgument("--tls-cert and --tls-key go together (got only one)");
  }
  if (!tls_client_ca_path.empty() && !tls_enabled()) {
    return InvalidArgument("--tls-client-ca needs --tls-cert and --tls-key");
  }
  // Tokens are checked once the database is open (AccelposServer::Start).
  ACCELPOS_RETURN_IF_ERROR(CheckListenerExposure(*this, /*tokens_exist=*/true));
  if (!(drain_deadline_s > 0.0)) return InvalidArgument("--drain-deadline must be positive");
  if (!(checkpoint_every_s > 0.0)) return InvalidArgument("--checkpoint-every must be positive");
  if (!(periodic_every_s >= 0.0)) {
    return InvalidArgument("--periodic-every must be >= 0 (0: final results only)");
  }
  if (max_sessions < 1) return InvalidArgument("--max-sessions must be >= 1");
  if (max_batch_samples < 1) return InvalidArgument("--max-batch-samples must be >= 1");
  if (workers < 0) return InvalidArgument("--workers must be >= 0 (0: one per core)");
  if (!(idle_timeout_s >= 0.0)) return InvalidArgument("--idle-timeout must be >= 0 (0: never)");
  // Whole milliseconds for gRPC, and a policy that can be met.
  if (!(keepalive_time_s >= 0.001 && keepalive_time_s <= 86400.0)) {
    return InvalidArgument("--keepalive-time must be in [0.001, 86400] s");
  }
  if (!(keepalive_timeout_s >= 0.001 && keepalive_timeout_s <= 3600.0)) {
    return InvalidArgument("--keepalive-timeout must be in [0.001, 3600] s");
  }
  if (!(min_client_ping_interval_s >= 0.0 && min_client_ping_interval_s <= 86400.0)) {
    return InvalidArgument("--min-client-ping-interval must be in [0, 86400] s");
  }
  if (max_upload_bytes < 1) return InvalidArgument("--max-upload-bytes must be >= 1");
  if (!metrics_address.empty()) {
    const auto c = metrics_address.rfind(':');
    if (c == std::string::npos || c == 0 || c + 1 == metrics_address.size()) {
      return InvalidArgument("--metrics must be HOST:PORT (got '" + metrics_address + "')");
    }
    if (!IsLoopbackHost(metrics_address) && !insecure) {
      return FailedPrecondition("refusing to serve metrics on non-loopback address " +
                                metrics_address + "; pass --insecure to do it anyway");
    }
  }
  return Status::Ok();
}

}  // namespace accelpos::server
