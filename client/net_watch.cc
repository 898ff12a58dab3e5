// `accelpos watch SESSION|--sensor-set ID`: follows a live session over PositioningService.Watch
// with the same one-line-per-update view as `accelpos stream` (client/net_print.h), then the
// final results when the session closes (exit 0). 4 when the server knows no such live session,
// 3 when it cannot be reached.
#include <cstdio>
#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "client/command_registry.h"
#include "client/net_common.h"
#include "client/net_print.h"

namespace accelpos::cli {
namespace {

namespace v1 = accelpos::v1;

struct WatchOptions {
  ServerFlags server;
  std::string session_id;
  std::string sensor_set;
  bool json = false;
};

int RunWatch(const WatchOptions& options) {
  if (options.session_id.empty() == options.sensor_set.empty()) {
    std::fprintf(stderr, "accelpos watch: give a SESSION or --sensor-set ID (one of them)\n");
    return kExitUsage;
  }
  auto channel = MakeChannel(options.server);
  // --timeout bounds the wait for the connection only: a watch lasts as long as the session.
  if (!channel->WaitForConnected(
          std::chrono::system_clock::now() +
          std::chrono::milliseconds(static_cast<long>(options.server.timeout_s * 1000.0)))) {
    return ExitForStatus("watch", options.server,
                         {grpc::StatusCode::UNAVAILABLE, "cannot connect to the server"});
  }
  auto stub = v1::PositioningService::NewStub(channel);
  grpc::ClientContext context;
  AddToken(options.server, &context);
  v1::WatchRequest request;
  if (!options.session_id.empty()) {
    request.set_session_id(options.session_id);
  } else {
    request.set_sensor_set(options.sensor_set);
    context.AddMetadata("x-accelpos-sensor-set", options.sensor_set);
  }
  auto reader = stub->Watch(&context, request);
  StreamState state;
  v1::ServerMessage m;
  while (reader->Read(&m)) PrintMessage(m, options.json, &state, "watch");
  const grpc::Status st = reader->Finish();
  if (!st.ok()) return ExitForStatus("watch", options.server, st);
  if (!state.have_closed) {
    std::fprintf(stderr, "accelpos watch: the server ended the watch before the session closed\n");
    return kExitFailed;
  }
  const bool have_result = PrintFinalResults(state.closed, "watch");
  if (!options.json) {
    std::printf("session %s closed after %llu batches\n", state.closed.session_id().c_str(),
                static_cast<unsigned long long>(state.closed.applied_seq()));
  }
  return have_result ? kExitOk : kExitFailed;
}

ACCELPOS_REGISTER_COMMAND(watch, [](CLI::App& app) -> std::function<int()> {
  auto options = std::make_shared<WatchOptions>();
  auto* cmd = app.add_subcommand("watch", "Follow a live session: its estimates and its result");
  cmd->footer(
      "Example: accelpos watch --sensor-set demo   (or: accelpos watch s-0123456789abcdef "
      "--json)");
  cmd->add_option("session", options->session_id, "session id (as `accelpos sessions list`)");
  cmd->add_option("--sensor-set", options->sensor_set, "watch the live session of this set");
  cmd->add_flag("--json", options->json,
                "one JSON object per line; the last line the final result");
  AddServerFlags(cmd, &options->server);
  return [options] { return RunWatch(*options); };
});

}  // namespace
}  // namespace accelpos::cli
