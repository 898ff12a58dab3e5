#pragma once
// The shape of every unary accelpos handler: authorise (server/auth.h) first, then run the
// body, then finish the call with the body's Status. No exception crosses the gRPC boundary.
#include <exception>
#include <string>
#include <string_view>
#include <type_traits>

#include <grpcpp/server_context.h>
#include <grpcpp/support/server_callback.h>
#include <spdlog/spdlog.h>

#include "server/auth.h"
#include "server/grpc_status.h"

namespace accelpos::server {

// `body` returns a Status and takes the authenticated Principal (or nothing). `sensor_set`:
// the set the call is about, empty when none (the rule of `rpc` decides what that allows).
template <typename Body>
grpc::ServerUnaryReactor* AuthorizedUnary(storage::Store* store,
                                          grpc::CallbackServerContext* context, Rpc rpc,
                                          std::string_view sensor_set, Body&& body) {
  Status status;
  try {
    auto principal = Authorize(store, *context, rpc, sensor_set);
    if (!principal.ok()) {
      status = principal.status();
    } else if constexpr (std::is_invocable_v<Body, const Principal&>) {
      status = body(*principal);
    } else {
      status = body();
    }
  } catch (const std::exception& e) {
    spdlog::error("{}: unexpected exception: {}", RuleOf(rpc).method, e.what());
    status = Internal(std::string(RuleOf(rpc).method + 1) + ": " + e.what());
  }
  auto* reactor = context->DefaultReactor();
  reactor->Finish(ToGrpcStatus(status));
  return reactor;
}

}  // namespace accelpos::server
