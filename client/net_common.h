#pragma once
// Helpers shared by the networked subcommands (net_*.cc): the --server/--token/--timeout
// flags with their ACCELPOS_* environment defaults, the channel, and the exit code of a
// failed call (3 unreachable: UNAVAILABLE or DEADLINE_EXCEEDED; 4 refused by the server).
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>

#include "client/command_registry.h"

namespace accelpos::cli {

struct ServerFlags {
  std::string server = "127.0.0.1:50061";
  std::string token;
  double timeout_s = 30.0;
};

inline void AddServerFlags(CLI::App* cmd, ServerFlags* flags) {
  if (const char* env = std::getenv("ACCELPOS_SERVER"); env && *env) flags->server = env;
  if (const char* env = std::getenv("ACCELPOS_TOKEN"); env && *env) flags->token = env;
  cmd->add_option("--server", flags->server, "HOST:PORT of the server (env ACCELPOS_SERVER)")
      ->capture_default_str();
  cmd->add_option("--token", flags->token, "bearer token (env ACCELPOS_TOKEN)");
  cmd->add_option("--timeout", flags->timeout_s, "seconds to wait for the server")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
}

inline std::shared_ptr<grpc::Channel> MakeChannel(const ServerFlags& flags) {
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, 20000);
  args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, 10000);
  args.SetMaxSendMessageSize(8 * 1024 * 1024);
  args.SetMaxReceiveMessageSize(64 * 1024 * 1024);
  return grpc::CreateCustomChannel(flags.server, grpc::InsecureChannelCredentials(), args);
}

// Deadline and, on an insecure loopback channel, the bearer token as plain metadata
// (service.md "Auth").
inline void PrepareContext(const ServerFlags& flags, grpc::ClientContext* context) {
  context->set_deadline(std::chrono::system_clock::now() +
                        std::chrono::milliseconds(static_cast<long>(flags.timeout_s * 1000.0)));
  if (!flags.token.empty()) context->AddMetadata("authorization", "Bearer " + flags.token);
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
