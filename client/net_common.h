#pragma once
// Helpers shared by the networked subcommands (net_*.cc), the one place that knows how to reach
// a server: the --server/--token/--timeout and TLS (--ca/--cert/--key/--tls) flags with their
// ACCELPOS_* environment defaults, the channel and its credentials, the bearer token, and the
// exit code of a failed call (3 unreachable: UNAVAILABLE or DEADLINE_EXCEEDED; 4 refused by
// the server).
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "client/command_registry.h"
#include "client/server_flags.h"

namespace accelpos::cli {

// Retries "where safe": the read-only calls (and the health check) are retried on UNAVAILABLE
// (a server restarting, a connection reset) with exponential backoff, within the call's
// deadline; calls that change state (create, put, accept, close, upload, stream) are not, as
// a retried write whose first attempt did land would apply twice. gRPC draws each delay at
// random in [0, backoff] (gRFC A6), so 4 retries wait ~2.7 s on average, ≤ 5.5 s.
inline constexpr const char* kReadRetryServiceConfig = R"({"methodConfig": [{
  "name": [
    {"service": "accelpos.v1.PositioningService", "method": "GetSession"},
    {"service": "accelpos.v1.PositioningService", "method": "ListSessions"},
    {"service": "accelpos.v1.PositioningService", "method": "GetResults"},
    {"service": "accelpos.v1.CalibrationService", "method": "Get"},
    {"service": "accelpos.v1.CalibrationService", "method": "List"},
    {"service": "accelpos.v1.CalibrationService", "method": "History"},
    {"service": "accelpos.v1.SensorSetService", "method": "Get"},
    {"service": "accelpos.v1.SensorSetService", "method": "List"},
    {"service": "accelpos.v1.AdminService", "method": "GetServerStatus"},
    {"service": "accelpos.v1.AdminService", "method": "ListTokens"},
    {"service": "grpc.health.v1.Health", "method": "Check"}],
  "retryPolicy": {"maxAttempts": 5, "initialBackoff": "0.5s", "maxBackoff": "2s",
                  "backoffMultiplier": 2, "retryableStatusCodes": ["UNAVAILABLE"]}}]})";

inline grpc::ChannelArguments DefaultChannelArguments() {
  grpc::ChannelArguments args;
  args.SetServiceConfigJSON(kReadRetryServiceConfig);
  // A refused connection is retried soon (gRPC's default reconnect backoff starts at 1 s, so
  // every retry inside that second would fail at once).
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 1000);
  // Keepalive: a ping every 20 s while a call is open, data or not (a `watch` of an idle
  // session), answered within 10 s or the connection is dropped and the call fails
  // UNAVAILABLE (then retried or resumed). The server permits pings every 10 s
  // (ServerConfig::min_client_ping_interval_s).
  args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, 20000);
  args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, 10000);
  args.SetInt(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
  args.SetMaxSendMessageSize(8 * 1024 * 1024);
  args.SetMaxReceiveMessageSize(64 * 1024 * 1024);
  return args;
}

// A PEM file's text; "" when unreadable (the flags were checked to exist at parse time).
inline std::string ReadPemFile(const std::string& path) {
  if (path.empty()) return "";
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Insecure, or TLS (server verified against --ca or the system roots; --cert/--key presented
// for mutual TLS). The token is not part of the credentials: PrepareContext sends it as
// metadata on both kinds of channel (service.md "Auth": gRPC drops call credentials on an
// insecure channel, and the server checks the header in one place either way).
inline std::shared_ptr<grpc::ChannelCredentials> MakeCredentials(const ServerFlags& flags) {
  if (!flags.UseTls()) return grpc::InsecureChannelCredentials();
  grpc::SslCredentialsOptions options;
  options.pem_root_certs = ReadPemFile(flags.ca_path);
  options.pem_cert_chain = ReadPemFile(flags.cert_path);
  options.pem_private_key = ReadPemFile(flags.key_path);
  return grpc::SslCredentials(options);
}

inline std::shared_ptr<grpc::Channel> MakeChannel(
    const ServerFlags& flags, const grpc::ChannelArguments& args = DefaultChannelArguments()) {
  return grpc::CreateCustomChannel(flags.server, MakeCredentials(flags), args);
}

// The bearer token as `authorization` metadata (service.md "Auth").
inline void AddToken(const ServerFlags& flags, grpc::ClientContext* context) {
  if (!flags.token.empty()) context->AddMetadata("authorization", "Bearer " + flags.token);
}

// Deadline and token.
inline void PrepareContext(const ServerFlags& flags, grpc::ClientContext* context) {
  context->set_deadline(std::chrono::system_clock::now() +
                        std::chrono::milliseconds(static_cast<long>(flags.timeout_s * 1000.0)));
  AddToken(flags, context);
}

// The pause before a retry of a long-lived call (stream's resume, watch's re-watch). A channel
// that lost its server must be asked to connect: in gRPC 1.51 a call on a channel in
// TRANSIENT_FAILURE fails at once with the last connect error and does not itself start a new
// attempt, so plain sleeps between resumes kept failing for 5-9 s after the server was back
// (measured: a 0.3 s restart cost a gateway 9.2 s, 8 failed resumes). So: while not connected,
// wait for the connection for up to `backoff` and go on as soon as it is up; connected (the
// server itself ended the call), sleep `backoff`, so that a server that keeps refusing is not
// hammered.
inline void WaitToRetry(grpc::Channel* channel, std::chrono::milliseconds backoff) {
  if (channel->GetState(/*try_to_connect=*/false) == GRPC_CHANNEL_READY) {
    std::this_thread::sleep_for(backoff);
    return;
  }
  channel->WaitForConnected(std::chrono::system_clock::now() + backoff);
}

inline bool IsUnreachable(const grpc::Status& st) {
  return st.error_code() == grpc::StatusCode::UNAVAILABLE ||
         st.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED;
}

// Prints one line naming the command and the server, and returns 3 or 4.
inline int ExitForStatus(const std::string& command, const ServerFlags& flags,
                         const grpc::Status& st) {
  std::fprintf(stderr, "accelpos %s: %s: %s\n", command.c_str(), flags.server.c_str(),
               st.error_message().c_str());
  return IsUnreachable(st) ? kExitUnreachable : kExitRefused;
}

}  // namespace accelpos::cli
