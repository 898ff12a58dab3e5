#pragma once
// The listener's credentials (service.md): plaintext, TLS with the server's certificate and
// key, or mutual TLS (client certificates required and verified against a CA bundle).
#include <memory>

#include <grpcpp/security/server_credentials.h>

#include "core/common/status.h"
#include "server/server_config.h"

namespace accelpos::server {

// Reads the PEM files named by config (a missing or unreadable file -> kFailedPrecondition
// naming the flag and the path). Without config.tls_cert_path: insecure credentials.
Result<std::shared_ptr<grpc::ServerCredentials>> MakeServerCredentials(const ServerConfig& config);

}  // namespace accelpos::server
