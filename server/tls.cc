#include "server/tls.h"

#include <fstream>
#include <sstream>
#include <string>

namespace accelpos::server {
namespace {

Result<std::string> ReadPem(const std::string& path, const char* flag) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return FailedPrecondition(std::string(flag) + ": cannot read '" + path + "'");
  std::ostringstream ss;
  ss << in.rdbuf();
  std::string text = ss.str();
  if (text.find("-----BEGIN ") == std::string::npos) {
    return FailedPrecondition(std::string(flag) + ": '" + path + "' is not a PEM file");
  }
  return text;
}

}  // namespace

Result<std::shared_ptr<grpc::ServerCredentials>> MakeServerCredentials(const ServerConfig& config) {
  if (!config.tls_enabled()) return grpc::InsecureServerCredentials();
  grpc::SslServerCredentialsOptions::PemKeyCertPair pair;
  ACCELPOS_ASSIGN_OR_RETURN(pair.cert_chain, ReadPem(config.tls_cert_path, "--tls-cert"));
  ACCELPOS_ASSIGN_OR_RETURN(pair.private_key, ReadPem(config.tls_key_path, "--tls-key"));
  grpc::SslServerCredentialsOptions options;
  options.pem_key_cert_pairs.push_back(std::move(pair));
  if (!config.tls_client_ca_path.empty()) {
    ACCELPOS_ASSIGN_OR_RETURN(options.pem_root_certs,
                              ReadPem(config.tls_client_ca_path, "--tls-client-ca"));
    options.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
  } else {
    options.client_certificate_request = GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE;
  }
  return grpc::SslServerCredentials(options);
}

}  // namespace accelpos::server
