#pragma once
// How a networked subcommand names its server: --server/--token/--timeout and the TLS flags
// (--ca/--cert/--key/--tls) with their ACCELPOS_* environment defaults. No gRPC here, so that
// commands built without the service (report's recording half) declare the same flags;
// net_common.h turns them into a channel.
#include <cstdlib>
#include <string>

#include <CLI/CLI.hpp>

namespace accelpos::cli {

struct ServerFlags {
  std::string server = "127.0.0.1:50061";
  std::string token;  // bearer secret ("apt_…"); empty: none sent
  double timeout_s = 30.0;
  // TLS: PEM root certificate(s) that verify the server (env ACCELPOS_CA); with a client
  // certificate and its key for mutual TLS. `tls`: TLS with the system's roots.
  std::string ca_path;
  std::string cert_path;
  std::string key_path;
  bool tls = false;
  bool UseTls() const { return tls || !ca_path.empty() || !cert_path.empty(); }
};

// --server, --token and the TLS flags, for commands without a call deadline (stream).
inline void AddConnectionFlags(CLI::App* cmd, ServerFlags* flags) {
  if (const char* env = std::getenv("ACCELPOS_SERVER"); env && *env) flags->server = env;
  if (const char* env = std::getenv("ACCELPOS_TOKEN"); env && *env) flags->token = env;
  if (const char* env = std::getenv("ACCELPOS_CA"); env && *env) flags->ca_path = env;
  cmd->add_option("--server", flags->server, "HOST:PORT of the server (env ACCELPOS_SERVER)")
      ->capture_default_str();
  cmd->add_option("--token", flags->token, "bearer token (env ACCELPOS_TOKEN)");
  cmd->add_option("--ca", flags->ca_path,
                  "PEM CA certificate(s) verifying the server: connect with TLS (env ACCELPOS_CA)")
      ->check(CLI::ExistingFile);
  auto* cert = cmd->add_option("--cert", flags->cert_path,
                               "PEM client certificate for mutual TLS (with --key)")
                   ->check(CLI::ExistingFile);
  auto* key = cmd->add_option("--key", flags->key_path, "PEM private key of --cert")
                  ->check(CLI::ExistingFile);
  cert->needs(key);
  key->needs(cert);
  cmd->add_flag("--tls", flags->tls, "connect with TLS, verifying the server with system roots");
}

inline void AddServerFlags(CLI::App* cmd, ServerFlags* flags) {
  AddConnectionFlags(cmd, flags);
  cmd->add_option("--timeout", flags->timeout_s, "seconds to wait for the server")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
}

}  // namespace accelpos::cli
