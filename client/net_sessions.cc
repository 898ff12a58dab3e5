// `accelpos sessions list|show|close` and `accelpos results SENSOR_SET`: the stored sessions and
// results of a server (PositioningService's unary calls). --json: one JSON object per line.
#include <cstdio>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "client/command_registry.h"
#include "client/net_common.h"

namespace accelpos::cli {
namespace {

namespace v1 = accelpos::v1;

struct SessionsOptions {
  ServerFlags server;
  std::string sensor_set;
  std::string state;
  std::string session_id;
  std::string since, until;
  bool final_only = false;
  bool json = false;
};

nlohmann::ordered_json InfoJson(const v1::SessionInfo& s) {
  return {{"session_id", s.session_id()},
          {"sensor_set", s.sensor_set()},
          {"state", s.state()},
          {"applied_seq", s.applied_seq()},
          {"durable_seq", s.durable_seq()},
          {"attached", s.attached()},
          {"created_at", s.created_at()},
          {"updated_at", s.updated_at()}};
}

void PrintInfo(const v1::SessionInfo& s, bool json) {
  if (json) {
    std::printf("%s\n", InfoJson(s).dump().c_str());
  } else {
    std::printf("%s  %-8s %-7s applied %llu durable %llu  created %s%s\n", s.session_id().c_str(),
                s.sensor_set().c_str(), s.state().c_str(),
                static_cast<unsigned long long>(s.applied_seq()),
                static_cast<unsigned long long>(s.durable_seq()), s.created_at().c_str(),
                s.attached() ? "  (gateway attached)" : "");
  }
}

int RunList(const SessionsOptions& o) {
  auto stub = v1::PositioningService::NewStub(MakeChannel(o.server));
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  v1::ListSessionsRequest req;
  req.set_sensor_set(o.sensor_set);
  req.set_state(o.state);
  v1::ListSessionsResponse resp;
  const grpc::Status st = stub->ListSessions(&context, req, &resp);
  if (!st.ok()) return ExitForStatus("sessions list", o.server, st);
  for (const auto& s : resp.sessions()) PrintInfo(s, o.json);
  return kExitOk;
}

int RunShow(const SessionsOptions& o) {
  auto stub = v1::PositioningService::NewStub(MakeChannel(o.server));
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  v1::GetSessionRequest req;
  req.set_session_id(o.session_id);
  v1::SessionInfo info;
  const grpc::Status st = stub->GetSession(&context, req, &info);
  if (!st.ok()) return ExitForStatus("sessions show", o.server, st);
  PrintInfo(info, o.json);
  if (!o.json) std::printf("config: %s\n", info.config_json().c_str());
  return kExitOk;
}

int RunClose(const SessionsOptions& o) {
  auto stub = v1::PositioningService::NewStub(MakeChannel(o.server));
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  v1::CloseSessionRequest req;
  req.set_session_id(o.session_id);
  v1::SessionClosed closed;
  const grpc::Status st = stub->CloseSession(&context, req, &closed);
  if (!st.ok()) return ExitForStatus("sessions close", o.server, st);
  if (!o.json) {
    std::printf("session %s closed after batch %llu\n", closed.session_id().c_str(),
                static_cast<unsigned long long>(closed.applied_seq()));
  }
  for (const auto& r : closed.results()) {
    if (!r.error().empty()) {
      std::fprintf(stderr, "accelpos sessions close: %s: %s\n", r.engine().c_str(),
                   r.error().c_str());
    } else {
      std::printf("%s\n", r.result_json().c_str());
    }
  }
  return kExitOk;
}

int RunResults(const SessionsOptions& o) {
  auto stub = v1::PositioningService::NewStub(MakeChannel(o.server));
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  v1::GetResultsRequest req;
  req.set_sensor_set(o.sensor_set);
  req.set_since(o.since);
  req.set_until(o.until);
  req.set_final_only(o.final_only);
  req.set_session_id(o.session_id);
  v1::GetResultsResponse resp;
  const grpc::Status st = stub->GetResults(&context, req, &resp);
  if (!st.ok()) return ExitForStatus("results", o.server, st);
  for (const auto& r : resp.results()) {
    if (o.json) {
      nlohmann::ordered_json j = {{"session_id", r.session_id()},
                                  {"time", r.time()},
                                  {"data_t_s", r.data_t_s()},
                                  {"kind", r.kind()},
                                  {"result", nlohmann::json::parse(r.result_json(), nullptr,
                                                                   /*allow_exceptions=*/false)}};
      std::printf("%s\n", j.dump().c_str());
    } else {
      const auto res = nlohmann::json::parse(r.result_json(), nullptr, false);
      const auto num = [&](const char* k) {
        return res.is_object() && res.contains(k) && res.at(k).is_number() ? res.at(k).get<double>()
                                                                           : 0.0;
      };
      std::printf("%s  %s  %-8s %-8s |A1A2| %.4f  |OA1| %.4f  |OA2| %.4f m\n", r.time().c_str(),
                  r.session_id().c_str(), r.kind().c_str(),
                  res.is_object() && res.contains("method")
                      ? res.at("method").get<std::string>().c_str()
                      : "?",
                  num("distance_a1_a2_m"), num("distance_joint_a1_m"), num("distance_joint_a2_m"));
    }
  }
  return kExitOk;
}

ACCELPOS_REGISTER_COMMAND(sessions, [](CLI::App& app) -> std::function<int()> {
  auto o = std::make_shared<SessionsOptions>();
  auto action = std::make_shared<std::function<int()>>();
  auto* cmd = app.add_subcommand("sessions", "A server's positioning sessions");
  cmd->require_subcommand(1);
  auto* list = cmd->add_subcommand("list", "Sessions of a sensor set, oldest first");
  list->footer("Example: accelpos sessions list --sensor-set crane-7 --state open");
  list->add_option("--sensor-set", o->sensor_set, "sensor set id")->required();
  list->add_option("--state", o->state, "open, closed or expired (default: all)")
      ->check(CLI::IsMember({"open", "closed", "expired"}));
  list->add_flag("--json", o->json, "one JSON object per line");
  AddServerFlags(list, &o->server);
  list->callback([o, action] { *action = [o] { return RunList(*o); }; });
  auto* show = cmd->add_subcommand("show", "One session: state, sequence numbers, configuration");
  show->footer("Example: accelpos sessions show s-0123456789abcdef");
  show->add_option("session", o->session_id, "session id")->required();
  show->add_flag("--json", o->json, "one JSON object");
  AddServerFlags(show, &o->server);
  show->callback([o, action] { *action = [o] { return RunShow(*o); }; });
  auto* close = cmd->add_subcommand(
      "close", "Close a session whose gateway is gone: compute, store and print its results");
  close->footer("Example: accelpos sessions close s-0123456789abcdef");
  close->add_option("session", o->session_id, "session id")->required();
  close->add_flag("--json", o->json, "only the results, one JSON object per engine");
  AddServerFlags(close, &o->server);
  close->callback([o, action] { *action = [o] { return RunClose(*o); }; });
  return [action] { return *action ? (*action)() : kExitUsage; };
});

ACCELPOS_REGISTER_COMMAND(results, [](CLI::App& app) -> std::function<int()> {
  auto o = std::make_shared<SessionsOptions>();
  auto* cmd = app.add_subcommand("results", "Stored position results of a sensor set over time");
  cmd->footer("Example: accelpos results crane-7 --since 2026-12-01T00:00:00Z --final-only");
  cmd->add_option("sensor_set", o->sensor_set, "sensor set id")->required();
  cmd->add_option("--since", o->since, "RFC 3339 UTC lower bound, e.g. 2026-12-01T00:00:00Z");
  cmd->add_option("--until", o->until, "RFC 3339 UTC upper bound");
  cmd->add_flag("--final-only", o->final_only,
                "only each session's final result (not the uploads' convergence history)");
  cmd->add_option("--session", o->session_id, "only this session's results");
  cmd->add_flag("--json", o->json, "one JSON object per line");
  AddServerFlags(cmd, &o->server);
  return [o] { return RunResults(*o); };
});

}  // namespace
}  // namespace accelpos::cli
