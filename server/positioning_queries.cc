// PositioningService's unary calls: GetSession, ListSessions, CloseSession, GetResults.
// Thin: validate, read the store (and the live registry for `attached`), map Status.
#include <fmt/format.h>

#include "core/io/result_json.h"
#include "server/auth.h"
#include "server/grpc_status.h"
#include "server/live_session.h"
#include "server/positioning_service.h"
#include "server/time_fields.h"

namespace accelpos::server {
namespace {

namespace v1 = accelpos::v1;

grpc::ServerUnaryReactor* Done(grpc::CallbackServerContext* context, const grpc::Status& st) {
  auto* reactor = context->DefaultReactor();
  reactor->Finish(st);
  return reactor;
}

void FillInfo(const storage::SessionRecord& r, v1::SessionInfo* out) {
  out->set_session_id(r.id);
  out->set_sensor_set(r.sensor_set);
  out->set_state(storage::SessionStateName(r.state));
  out->set_config_json(r.config.dump());
  for (const auto& v : r.calibration_versions) {
    v1::CalibrationVersionRef* ref = out->add_calibration_versions();
    ref->set_component(v.component);
    ref->set_version(v.version);
  }
  out->set_applied_seq(static_cast<std::uint64_t>(r.applied_seq));
  out->set_durable_seq(static_cast<std::uint64_t>(r.durable_seq));
  out->set_created_at(storage::FormatTimeUtc(r.created_at_us));
  out->set_updated_at(storage::FormatTimeUtc(r.updated_at_us));
}

}  // namespace

grpc::ServerUnaryReactor* PositioningServiceImpl::GetSession(grpc::CallbackServerContext* context,
                                                             const v1::GetSessionRequest* request,
                                                             v1::SessionInfo* response) {
  // The session's sensor set decides (a gateway reads its own): authenticate before the lookup.
  auto principal = Authenticate(store_, *context);
  if (!principal.ok()) return Done(context, ToGrpcStatus(principal.status()));
  if (request->session_id().empty()) {
    return Done(context, {grpc::StatusCode::INVALID_ARGUMENT, "session_id is required"});
  }
  auto record = store_->GetSession(request->session_id());
  if (!record.ok()) return Done(context, ToGrpcStatus(record.status()));
  if (Status st = Permit(*principal, Rpc::kGetSession, record->sensor_set); !st.ok()) {
    return Done(context, ToGrpcStatus(st));
  }
  FillInfo(*record, response);
  if (auto live = FindSession(request->session_id())) {
    response->set_attached(live->attached.load());
    response->set_durable_seq(live->durable_seq.load());
    std::lock_guard<std::mutex> lock(live->mu);
    response->set_applied_seq(live->applied_seq);
  }
  return Done(context, grpc::Status::OK);
}

grpc::ServerUnaryReactor* PositioningServiceImpl::ListSessions(
    grpc::CallbackServerContext* context, const v1::ListSessionsRequest* request,
    v1::ListSessionsResponse* response) {
  if (auto p = Authorize(store_, *context, Rpc::kListSessions, request->sensor_set()); !p.ok()) {
    return Done(context, ToGrpcStatus(p.status()));
  }
  if (request->sensor_set().empty()) {
    return Done(context, {grpc::StatusCode::INVALID_ARGUMENT, "sensor_set is required"});
  }
  std::optional<storage::SessionState> state;
  if (request->state() == "open") {
    state = storage::SessionState::kOpen;
  } else if (request->state() == "closed") {
    state = storage::SessionState::kClosed;
  } else if (request->state() == "expired") {
    state = storage::SessionState::kExpired;
  } else if (!request->state().empty()) {
    return Done(context, {grpc::StatusCode::INVALID_ARGUMENT,
                          "state: must be open, closed, expired or empty"});
  }
  auto sessions = store_->ListSessions(request->sensor_set(), state);
  if (!sessions.ok()) return Done(context, ToGrpcStatus(sessions.status()));
  for (const auto& r : *sessions) {
    v1::SessionInfo* info = response->add_sessions();
    FillInfo(r, info);
    if (auto live = FindSession(r.id)) info->set_attached(live->attached.load());
  }
  return Done(context, grpc::Status::OK);
}

grpc::ServerUnaryReactor* PositioningServiceImpl::CloseSession(
    grpc::CallbackServerContext* context, const v1::CloseSessionRequest* request,
    v1::SessionClosed* response) {
  auto principal = Authenticate(store_, *context);
  if (!principal.ok()) return Done(context, ToGrpcStatus(principal.status()));
  if (request->session_id().empty()) {
    return Done(context, {grpc::StatusCode::INVALID_ARGUMENT, "session_id is required"});
  }
  {
    // Closing is a write on the session's sensor set (gateway:<set> or admin).
    auto record = store_->GetSession(request->session_id());
    if (!record.ok()) return Done(context, ToGrpcStatus(record.status()));
    if (Status st = Permit(*principal, Rpc::kCloseSession, record->sensor_set); !st.ok()) {
      return Done(context, ToGrpcStatus(st));
    }
  }
  std::shared_ptr<LiveSession> s = FindSession(request->session_id());
  if (!s) {
    // Not live here: an open session left by an earlier server process is rebuilt from its
    // checkpoint first (RestoreSession registers it).
    auto restored = RestoreSession(request->session_id());
    if (!restored.ok()) return Done(context, ToGrpcStatus(restored.status()));
    s = std::move(restored).value();
  }
  bool expected = false;
  if (!s->attached.compare_exchange_strong(expected, true)) {
    return Done(context, {grpc::StatusCode::FAILED_PRECONDITION,
                          fmt::format("session '{}' has a gateway attached: it closes with "
                                      "`close` on its stream",
                                      s->id)});
  }
  // Answered once the results are stored (the storage writer thread finishes the call).
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  {
    std::lock_guard<std::mutex> lock(s->mu);
    FinalizeSessionLocked(store_, s,
                          [reactor, response](const Status&, const v1::ServerMessage& closed) {
                            *response = closed.closed();
                            reactor->Finish(grpc::Status::OK);
                          });
  }
  Forget(s->id);
  s->attached = false;
  return reactor;
}

grpc::ServerUnaryReactor* PositioningServiceImpl::GetResults(grpc::CallbackServerContext* context,
                                                             const v1::GetResultsRequest* request,
                                                             v1::GetResultsResponse* response) {
  if (auto p = Authorize(store_, *context, Rpc::kGetResults, request->sensor_set()); !p.ok()) {
    return Done(context, ToGrpcStatus(p.status()));
  }
  if (request->sensor_set().empty()) {
    return Done(context, {grpc::StatusCode::INVALID_ARGUMENT, "sensor_set is required"});
  }
  auto since = ParseTimeField(request->since(), "since", 0);
  if (!since.ok()) return Done(context, ToGrpcStatus(since.status()));
  auto until = ParseTimeField(request->until(), "until", storage::kEndOfTime);
  if (!until.ok()) return Done(context, ToGrpcStatus(until.status()));
  // One session: read by its index, then held to the sensor set the caller is authorised for
  // and to the bounds (a session id of another set yields nothing, not its rows).
  const std::string& session_id = request->session_id();
  auto results = session_id.empty() ? store_->ResultsForSensorSet(request->sensor_set(), *since,
                                                                  *until, request->final_only())
                                    : store_->ResultsForSession(session_id);
  if (!results.ok()) return Done(context, ToGrpcStatus(results.status()));
  for (const auto& r : *results) {
    if (!session_id.empty() &&
        (r.sensor_set != request->sensor_set() || r.t_us < *since || r.t_us > *until ||
         (request->final_only() && r.kind != storage::ResultKind::kFinal))) {
      continue;
    }
    v1::StoredResult* out = response->add_results();
    out->set_session_id(r.session_id);
    out->set_time(storage::FormatTimeUtc(r.t_us));
    out->set_data_t_s(r.data_t_s.value_or(0.0));
    out->set_kind(storage::ResultKindName(r.kind));
    out->set_result_json(PositioningResultToJsonLine(r.result));
  }
  return Done(context, grpc::Status::OK);
}

}  // namespace accelpos::server
