// `accelpos health`: the grpc.health.v1 check (used by container health checks and scripts).
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>

#include <grpcpp/grpcpp.h>
#include <nlohmann/json.hpp>

#include "client/command_registry.h"
#include "client/net_common.h"
#include "grpc/health/v1/health.grpc.pb.h"

namespace accelpos::cli {
namespace {

struct HealthOptions {
  ServerFlags server;  // timeout_s defaults to 3 s here (a container health check)
  std::string service;
  bool json = false;
};

int RunHealth(const HealthOptions& options) {
  // Health is open (no token needed), but over TLS the channel must speak TLS.
  auto stub = grpc::health::v1::Health::NewStub(MakeChannel(options.server));
  grpc::ClientContext context;
  PrepareContext(options.server, &context);
  grpc::health::v1::HealthCheckRequest request;
  request.set_service(options.service);
  grpc::health::v1::HealthCheckResponse response;
  const grpc::Status status = stub->Check(&context, request, &response);
  if (!status.ok()) {
    std::fprintf(stderr, "accelpos health: %s: %s\n", options.server.server.c_str(),
                 status.error_message().c_str());
    return status.error_code() == grpc::StatusCode::UNAVAILABLE ||
                   status.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED
               ? kExitUnreachable
               : kExitRefused;
  }
  const bool serving = response.status() == grpc::health::v1::HealthCheckResponse::SERVING;
  if (options.json) {
    std::printf("%s\n", nlohmann::ordered_json{{"server", options.server.server},
                                               {"service", options.service},
                                               {"status", serving ? "SERVING" : "NOT_SERVING"}}
                            .dump()
                            .c_str());
  } else {
    std::printf("%s\n", serving ? "SERVING" : "NOT_SERVING");
  }
  return serving ? kExitOk : kExitFailed;
}

ACCELPOS_REGISTER_COMMAND(health, [](CLI::App& app) -> std::function<int()> {
  auto options = std::make_shared<HealthOptions>();
  options->server.timeout_s = 3.0;
  auto* cmd = app.add_subcommand("health", "Ask a server whether it is serving (grpc.health.v1)");
  cmd->footer(
      "Example: accelpos health --server 127.0.0.1:50061\n"
      "         accelpos health --server host:50061 --ca ca.pem   (a TLS server)");
  AddServerFlags(cmd, &options->server);
  cmd->add_option("--service", options->service, "service name to check (empty: the server)");
  cmd->add_flag("--json", options->json, "one JSON object: server, service, status");
  return [options] { return RunHealth(*options); };
});

}  // namespace
}  // namespace accelpos::cli
