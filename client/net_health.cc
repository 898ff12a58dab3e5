// `accelpos health`: the grpc.health.v1 check (used by container health checks and scripts).
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>

#include <grpcpp/grpcpp.h>

#include "client/command_registry.h"
#include "grpc/health/v1/health.grpc.pb.h"

namespace accelpos::cli {
namespace {

struct HealthOptions {
  std::string server = "127.0.0.1:50061";
  std::string service;
  double timeout_s = 3.0;
};

int RunHealth(const HealthOptions& options) {
  auto channel = grpc::CreateChannel(options.server, grpc::InsecureChannelCredentials());
  auto stub = grpc::health::v1::Health::NewStub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() +
                       std::chrono::milliseconds(static_cast<long>(options.timeout_s * 1000)));
  grpc::health::v1::HealthCheckRequest request;
  request.set_service(options.service);
  grpc::health::v1::HealthCheckResponse response;
  const grpc::Status status = stub->Check(&context, request, &response);
  if (!status.ok()) {
    std::fprintf(stderr, "accelpos health: %s: %s\n", options.server.c_str(),
                 status.error_message().c_str());
    return status.error_code() == grpc::StatusCode::UNAVAILABLE ||
                   status.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED
               ? kExitUnreachable
               : kExitRefused;
  }
  const bool serving = response.status() == grpc::health::v1::HealthCheckResponse::SERVING;
  std::printf("%s\n", serving ? "SERVING" : "NOT_SERVING");
  return serving ? kExitOk : kExitFailed;
}

ACCELPOS_REGISTER_COMMAND(health, [](CLI::App& app) -> std::function<int()> {
  auto options = std::make_shared<HealthOptions>();
  if (const char* env = std::getenv("ACCELPOS_SERVER"); env && *env) options->server = env;
  auto* cmd = app.add_subcommand("health", "Ask a server whether it is serving (grpc.health.v1)");
  cmd->footer("Example: accelpos health --server 127.0.0.1:50061");
  cmd->add_option("--server", options->server, "HOST:PORT of the server (env ACCELPOS_SERVER)")
      ->capture_default_str();
  cmd->add_option("--service", options->service, "service name to check (empty: the server)");
  cmd->add_option("--timeout", options->timeout_s, "seconds to wait")->capture_default_str();
  return [options] { return RunHealth(*options); };
});

}  // namespace
}  // namespace accelpos::cli
