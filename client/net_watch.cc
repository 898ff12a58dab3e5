// `accelpos watch SESSION|--sensor-set ID`: follows a live session over PositioningService.Watch
// with the same one-line-per-update view as `accelpos stream` (client/net_print.h), then the
// final results when the session closes (exit 0). It follows the session through server
// restarts (re-watching it by id). 4 when the server knows no such live session, 3 when it
// cannot be reached.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <memory>
#include <string>
#include <thread>

#include <grpcpp/grpcpp.h>
#include <nlohmann/json.hpp>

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
  double reconnect_for_s = 60.0;
};

// The session's stored final results as a closed message (for a session that closed while
// the watch was reconnecting): false when none are stored.
bool StoredClose(v1::PositioningService::Stub* stub, const ServerFlags& flags,
                 const std::string& session_id, v1::SessionClosed* closed) {
  v1::SessionInfo info;
  {
    grpc::ClientContext context;
    PrepareContext(flags, &context);
    v1::GetSessionRequest req;
    req.set_session_id(session_id);
    if (!stub->GetSession(&context, req, &info).ok() || info.state() != "closed") return false;
  }
  grpc::ClientContext context;
  PrepareContext(flags, &context);
  v1::GetResultsRequest req;
  req.set_sensor_set(info.sensor_set());
  req.set_session_id(session_id);
  req.set_final_only(true);
  v1::GetResultsResponse results;
  if (!stub->GetResults(&context, req, &results).ok() || results.results_size() == 0) return false;
  closed->set_session_id(session_id);
  closed->set_applied_seq(info.applied_seq());
  for (const auto& r : results.results()) {
    v1::EngineResult* e = closed->add_results();
    e->set_result_json(r.result_json());
    const auto j = nlohmann::json::parse(r.result_json(), nullptr, /*allow_exceptions=*/false);
    if (j.is_object()) e->set_engine(j.value("method", ""));
  }
  return true;
}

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
  StreamState state;
  // After the first attach the watch follows that session by id, through server restarts and
  // the gateway's reconnects: UNAVAILABLE (or NOT_FOUND while the session waits for its
  // gateway to resume it) re-watches with backoff for up to --reconnect-for seconds; a
  // session that closed meanwhile ends the watch with its stored results.
  std::string session_id = options.session_id;
  bool attached_once = false;
  auto reconnect_until = std::chrono::steady_clock::time_point::max();
  double backoff_s = 0.2;
  constexpr double kMaxBackoffS = 2.0;
  for (;;) {
    grpc::ClientContext context;
    AddToken(options.server, &context);
    v1::WatchRequest request;
    if (!session_id.empty()) {
      request.set_session_id(session_id);
    } else {
      request.set_sensor_set(options.sensor_set);
      context.AddMetadata("x-accelpos-sensor-set", options.sensor_set);
    }
    auto reader = stub->Watch(&context, request);
    v1::ServerMessage m;
    while (reader->Read(&m)) {
      PrintMessage(m, options.json, &state, "watch");
      attached_once = true;
      reconnect_until = std::chrono::steady_clock::time_point::max();
      backoff_s = 0.2;
    }
    const grpc::Status st = reader->Finish();
    {
      std::lock_guard<std::mutex> lock(state.mu);
      if (session_id.empty()) session_id = state.session_id;
      if (state.have_closed) break;
    }
    // CANCELLED: a server that shuts down cancels the calls it still has (a re-watch that
    // reached the old server while it drained); this watch never cancels its own.
    const bool retryable = st.error_code() == grpc::StatusCode::UNAVAILABLE ||
                           st.error_code() == grpc::StatusCode::CANCELLED ||
                           (st.error_code() == grpc::StatusCode::NOT_FOUND && attached_once);
    if (!attached_once || !retryable || session_id.empty() || options.reconnect_for_s <= 0.0) {
      if (!st.ok()) return ExitForStatus("watch", options.server, st);
      std::fprintf(stderr,
                   "accelpos watch: the server ended the watch before the session closed\n");
      return kExitFailed;
    }
    if (StoredClose(stub.get(), options.server, session_id, &state.closed)) {
      state.have_closed = true;
      break;
    }
    const auto now = std::chrono::steady_clock::now();
    if (reconnect_until == std::chrono::steady_clock::time_point::max()) {
      reconnect_until =
          now + std::chrono::milliseconds(static_cast<long>(options.reconnect_for_s * 1000.0));
      std::fprintf(stderr, "accelpos watch: %s; watching %s again\n", st.error_message().c_str(),
                   session_id.c_str());
    } else if (now >= reconnect_until) {
      return ExitForStatus("watch", options.server, st);
    }
    WaitToRetry(channel.get(), std::chrono::milliseconds(static_cast<long>(backoff_s * 1000.0)));
    backoff_s = std::min(kMaxBackoffS, 2.0 * backoff_s);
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
  cmd->add_option("--reconnect-for", options->reconnect_for_s,
                  "after a lost connection, s to keep re-watching the session (0: give up)")
      ->capture_default_str();
  AddServerFlags(cmd, &options->server);
  return [options] { return RunWatch(*options); };
});

}  // namespace
}  // namespace accelpos::cli
