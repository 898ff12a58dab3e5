// SqliteStore: sessions, checkpoints (coalesced, group-committed) and results.
#include <memory>
#include <utility>

#include <fmt/format.h>

#include "core/io/result_json.h"
#include "storage/sqlite_connection.h"
#include "storage/sqlite_store.h"
#include "storage/sqlite_writer.h"

namespace accelpos::storage {

using sqlite::Connection;
using sqlite::Statement;

namespace {

Result<SessionState> ParseSessionState(const std::string& text) {
  if (text == "open") return SessionState::kOpen;
  if (text == "closed") return SessionState::kClosed;
  if (text == "expired") return SessionState::kExpired;
  return DataLoss("stored session state '" + text + "' is unknown");
}

#define ACCELPOS_SESSION_COLUMNS \
  "id, sensor_set, config_json, state, applied_seq, durable_seq, created_us, updated_us "

Result<SessionRecord> SessionFromRow(Connection& c, const Statement& s) {
  SessionRecord r;
  r.id = s.Text(0);
  r.sensor_set = s.Text(1);
  r.config = nlohmann::json::parse(s.Text(2), nullptr, /*allow_exceptions=*/false);
  if (r.config.is_discarded()) return DataLoss("session '" + r.id + "': stored config is not JSON");
  ACCELPOS_ASSIGN_OR_RETURN(r.state, ParseSessionState(s.Text(3)));
  r.applied_seq = s.Int(4);
  r.durable_seq = s.Int(5);
  r.created_at_us = s.Int(6);
  r.updated_at_us = s.Int(7);
  ACCELPOS_ASSIGN_OR_RETURN(Statement cal,
                            c.Prepare("SELECT component, version FROM session_calibrations "
                                      "WHERE session_id = ?1 ORDER BY component"));
  cal.Bind(1, r.id);
  for (;;) {
    ACCELPOS_ASSIGN_OR_RETURN(const bool row, cal.Step());
    if (!row) return r;
    r.calibration_versions.push_back({cal.Text(0), static_cast<int>(cal.Int(1))});
  }
}

Result<StoredResult> ResultFromRow(const Statement& s) {
  StoredResult r;
  r.id = s.Int(0);
  r.session_id = s.Text(1);
  r.sensor_set = s.Text(2);
  r.t_us = s.Int(3);
  r.data_t_s = s.OptionalDouble(4);
  r.kind = s.Text(5) == "final" ? ResultKind::kFinal : ResultKind::kPeriodic;
  const std::string convergence = s.Text(6);
  r.convergence = convergence == "converged"       ? ConvergenceState::kConverged
                  : convergence == "not-converged" ? ConvergenceState::kNotConverged
                                                   : ConvergenceState::kConverging;
  const nlohmann::json j = nlohmann::json::parse(s.Text(8), nullptr, false);
  if (j.is_discarded()) return DataLoss("result " + std::to_string(r.id) + " is not JSON");
  try {
    ACCELPOS_ASSIGN_OR_RETURN(r.result, PositioningResultFromJson(j));
  } catch (const nlohmann::json::exception& e) {
    return DataLoss("result " + std::to_string(r.id) + ": " + e.what());
  }
  return r;
}

Result<std::vector<StoredResult>> CollectResults(Statement& stmt) {
  std::vector<StoredResult> out;
  for (;;) {
    ACCELPOS_ASSIGN_OR_RETURN(const bool row, stmt.Step());
    if (!row) return out;
    ACCELPOS_ASSIGN_OR_RETURN(StoredResult r, ResultFromRow(stmt));
    out.push_back(std::move(r));
  }
}

}  // namespace

namespace {

// A new session's row (state open) and its calibration links, inside the writer's transaction.
Status InsertSession(Connection& c, const SessionRecord& session, const std::string& config_text,
                     TimeUs now) {
  {
    ACCELPOS_ASSIGN_OR_RETURN(Statement exists,
                              c.Prepare("SELECT 1 FROM sensor_sets WHERE id = ?1"));
    exists.Bind(1, session.sensor_set);
    ACCELPOS_ASSIGN_OR_RETURN(const bool found, exists.Step());
    if (!found) return NotFound("sensor set '" + session.sensor_set + "' does not exist");
  }
  ACCELPOS_ASSIGN_OR_RETURN(
      Statement ins,
      c.Prepare("INSERT INTO sessions (id, sensor_set, config_json, state, applied_seq, "
                "durable_seq, created_us, updated_us) VALUES (?1, ?2, ?3, 'open', 0, 0, ?4, ?4)"));
  ins.Bind(1, session.id).Bind(2, session.sensor_set).Bind(3, config_text).Bind(4, now);
  if (Status s = ins.Run(); !s.ok()) {
    if (s.code() == StatusCode::kAlreadyExists) {
      return AlreadyExists("session '" + session.id + "' already exists");
    }
    return s;
  }
  for (const ComponentVersion& cv : session.calibration_versions) {
    ACCELPOS_ASSIGN_OR_RETURN(Statement known,
                              c.Prepare("SELECT 1 FROM calibrations WHERE sensor_set = ?1 AND "
                                        "component = ?2 AND version = ?3"));
    known.Bind(1, session.sensor_set).Bind(2, cv.component).Bind(3, cv.version);
    ACCELPOS_ASSIGN_OR_RETURN(const bool found, known.Step());
    if (!found) {
      return InvalidArgument("session '" + session.id + "': calibration '" + cv.component +
                             "' version " + std::to_string(cv.version) +
                             " does not exist for sensor set '" + session.sensor_set + "'");
    }
    ACCELPOS_ASSIGN_OR_RETURN(Statement link,
                              c.Prepare("INSERT INTO session_calibrations (session_id, "
                                        "component, version) VALUES (?1, ?2, ?3)"));
    link.Bind(1, session.id).Bind(2, cv.component).Bind(3, cv.version);
    if (Status s = link.Run(); !s.ok()) {
      if (s.code() == StatusCode::kAlreadyExists) {
        return InvalidArgument("session '" + session.id + "': calibration '" + cv.component +
                               "' is listed twice");
      }
      return s;
    }
  }
  return Status::Ok();
}

}  // namespace

Status SqliteStore::CreateSession(const SessionRecord& session) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("create a session"));
  if (session.id.empty()) return InvalidArgument("session: field 'id' must not be empty");
  if (session.state != SessionState::kOpen) {
    return InvalidArgument("session '" + session.id + "': a new session must be open");
  }
  const TimeUs now = Now();
  const std::string config_text = session.config.dump();
  return writer_->Run(
      [&](Connection& c) -> Status { return InsertSession(c, session, config_text, now); });
}

Result<SessionRecord> SqliteStore::GetSession(const std::string& id) {
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease c, Reader());
  ACCELPOS_RETURN_IF_ERROR(c->BeginRead());
  ACCELPOS_ASSIGN_OR_RETURN(
      Statement stmt, c->Prepare("SELECT " ACCELPOS_SESSION_COLUMNS "FROM sessions WHERE id = ?1"));
  stmt.Bind(1, id);
  ACCELPOS_ASSIGN_OR_RETURN(const bool found, stmt.Step());
  if (!found) return NotFound("session '" + id + "' does not exist");
  ACCELPOS_ASSIGN_OR_RETURN(SessionRecord r, SessionFromRow(*c, stmt));
  ACCELPOS_RETURN_IF_ERROR(c->Commit());
  return r;
}

Result<std::vector<SessionRecord>> SqliteStore::ListSessions(const std::string& sensor_set,
                                                             std::optional<SessionState> state) {
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease c, Reader());
  ACCELPOS_RETURN_IF_ERROR(c->BeginRead());
  ACCELPOS_ASSIGN_OR_RETURN(
      Statement stmt,
      c->Prepare("SELECT " ACCELPOS_SESSION_COLUMNS "FROM sessions WHERE sensor_set = ?1 AND "
                 "(?2 = '' OR state = ?2) ORDER BY created_us, id"));
  stmt.Bind(1, sensor_set).Bind(2, state ? SessionStateName(*state) : "");
  std::vector<SessionRecord> out;
  for (;;) {
    ACCELPOS_ASSIGN_OR_RETURN(const bool row, stmt.Step());
    if (!row) break;
    ACCELPOS_ASSIGN_OR_RETURN(SessionRecord r, SessionFromRow(*c, stmt));
    out.push_back(std::move(r));
  }
  ACCELPOS_RETURN_IF_ERROR(c->Commit());
  return out;
}

namespace {
Status UpdateSessionState(Connection& c, const std::string& id, SessionState state, TimeUs now) {
  ACCELPOS_ASSIGN_OR_RETURN(
      Statement stmt,
      c.Prepare("UPDATE sessions SET state = ?2, updated_us = ?3 WHERE id = ?1 RETURNING id"));
  stmt.Bind(1, id).Bind(2, SessionStateName(state)).Bind(3, now);
  ACCELPOS_ASSIGN_OR_RETURN(const bool found, stmt.Step());
  if (!found) return NotFound("session '" + id + "' does not exist");
  return stmt.Run();
}
}  // namespace

Status SqliteStore::SetSessionState(const std::string& id, SessionState state) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("change a session's state"));
  const TimeUs now = Now();
  return writer_->Run(
      [&](Connection& c) -> Status { return UpdateSessionState(c, id, state, now); });
}

void SqliteStore::WriteCheckpointAsync(Checkpoint checkpoint,
                                       std::function<void(const Status&)> done) {
  if (Status s = CheckWritable("write a checkpoint"); !s.ok()) {
    done(s);
    return;
  }
  auto cp = std::make_shared<Checkpoint>(std::move(checkpoint));
  cp->written_at_us = Now();
  const std::string key = "checkpoint\n" + cp->session_id;
  writer_->SubmitCoalesced(
      key,
      [cp](Connection& c) -> Status {
        {
          ACCELPOS_ASSIGN_OR_RETURN(Statement cur,
                                    c.Prepare("SELECT durable_seq FROM sessions WHERE id = ?1"));
          cur.Bind(1, cp->session_id);
          ACCELPOS_ASSIGN_OR_RETURN(const bool found, cur.Step());
          if (!found) return NotFound("session '" + cp->session_id + "' does not exist");
          if (cp->seq < cur.Int(0)) {
            return FailedPrecondition("checkpoint of session '" + cp->session_id + "' at seq " +
                                      std::to_string(cp->seq) + " is older than its durable seq " +
                                      std::to_string(cur.Int(0)));
          }
        }
        ACCELPOS_ASSIGN_OR_RETURN(
            Statement put,
            c.Prepare("INSERT INTO checkpoints (session_id, seq, state, written_us) "
                      "VALUES (?1, ?2, ?3, ?4) ON CONFLICT (session_id) DO UPDATE SET "
                      "seq = excluded.seq, state = excluded.state, "
                      "written_us = excluded.written_us"));
        put.Bind(1, cp->session_id).Bind(2, cp->seq).BindBlob(3, cp->state);
        put.Bind(4, cp->written_at_us);
        ACCELPOS_RETURN_IF_ERROR(put.Run());
        ACCELPOS_ASSIGN_OR_RETURN(Statement seq,
                                  c.Prepare("UPDATE sessions SET durable_seq = ?2, applied_seq = "
                                            "max(applied_seq, ?2), updated_us = ?3 WHERE id = ?1"));
        seq.Bind(1, cp->session_id).Bind(2, cp->seq).Bind(3, cp->written_at_us);
        return seq.Run();
      },
      std::move(done));
}

Result<Checkpoint> SqliteStore::GetCheckpoint(const std::string& session_id) {
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease c, Reader());
  ACCELPOS_ASSIGN_OR_RETURN(
      Statement stmt,
      c->Prepare("SELECT seq, state, written_us FROM checkpoints WHERE session_id = ?1"));
  stmt.Bind(1, session_id);
  ACCELPOS_ASSIGN_OR_RETURN(const bool found, stmt.Step());
  if (!found) return NotFound("session '" + session_id + "' has no checkpoint");
  Checkpoint cp;
  cp.session_id = session_id;
  cp.seq = stmt.Int(0);
  cp.state = stmt.Blob(1);
  cp.written_at_us = stmt.Int(2);
  return cp;
}

Result<std::int64_t> SqliteStore::AddResult(const StoredResult& result) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("store a result"));
  const TimeUs t_us = result.t_us != 0 ? result.t_us : Now();
  const std::string json_text = PositioningResultToJson(result.result).dump();
  std::int64_t id = 0;
  ACCELPOS_RETURN_IF_ERROR(writer_->Run([&](Connection& c) -> Status {
    ACCELPOS_ASSIGN_OR_RETURN(
        Statement ins,
        c.Prepare("INSERT INTO results (session_id, sensor_set, t_us, data_t_s, kind, "
                  "convergence, method, result_json) SELECT id, sensor_set, ?2, ?3, ?4, ?5, ?6, "
                  "?7 FROM sessions WHERE id = ?1 RETURNING id"));
    ins.Bind(1, result.session_id).Bind(2, t_us).Bind(3, result.data_t_s);
    ins.Bind(4, ResultKindName(result.kind)).Bind(5, ConvergenceStateName(result.convergence));
    ins.Bind(6, result.result.method).Bind(7, json_text);
    ACCELPOS_ASSIGN_OR_RETURN(const bool row, ins.Step());
    if (!row) return NotFound("session '" + result.session_id + "' does not exist");
    id = ins.Int(0);
    return ins.Run();
  }));
  return id;
}

namespace {

// The rows of AddResults / AddResultsAsync, inside the writer's transaction: all or none.
Status InsertResults(Connection& c, const std::vector<StoredResult>& results,
                     const std::vector<std::string>& json_texts, TimeUs now_us) {
  for (std::size_t i = 0; i < results.size(); ++i) {
    const StoredResult& result = results[i];
    // The connection caches the prepared statement: this is a lookup, not a compile.
    ACCELPOS_ASSIGN_OR_RETURN(
        Statement ins,
        c.Prepare("INSERT INTO results (session_id, sensor_set, t_us, data_t_s, kind, "
                  "convergence, method, result_json) SELECT id, sensor_set, ?2, ?3, ?4, ?5, "
                  "?6, ?7 FROM sessions WHERE id = ?1 RETURNING id"));
    ins.Bind(1, result.session_id).Bind(2, result.t_us != 0 ? result.t_us : now_us);
    ins.Bind(3, result.data_t_s).Bind(4, ResultKindName(result.kind));
    ins.Bind(5, ConvergenceStateName(result.convergence)).Bind(6, result.result.method);
    ins.Bind(7, json_texts[i]);
    ACCELPOS_ASSIGN_OR_RETURN(const bool row, ins.Step());
    if (!row) {
      return NotFound(
          fmt::format("results[{}]: session '{}' does not exist", i, result.session_id));
    }
    ACCELPOS_RETURN_IF_ERROR(ins.Run());
  }
  return Status::Ok();
}

std::vector<std::string> ResultJsonTexts(const std::vector<StoredResult>& results) {
  std::vector<std::string> texts;
  texts.reserve(results.size());
  for (const auto& r : results) texts.push_back(PositioningResultToJson(r.result).dump());
  return texts;
}

}  // namespace

Status SqliteStore::AddResults(const std::vector<StoredResult>& results) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("store results"));
  if (results.empty()) return Status::Ok();
  const TimeUs now_us = Now();
  const std::vector<std::string> texts = ResultJsonTexts(results);
  return writer_->Run(
      [&](Connection& c) -> Status { return InsertResults(c, results, texts, now_us); });
}

void SqliteStore::AddResultsAsync(std::vector<StoredResult> results,
                                  std::function<void(const Status&)> done) {
  SubmitResults("store results", std::move(results), /*close_session_id=*/"", std::move(done));
}

void SqliteStore::CloseSessionAsync(const std::string& session_id, std::vector<StoredResult> finals,
                                    std::function<void(const Status&)> done) {
  SubmitResults("close a session", std::move(finals), session_id, std::move(done));
}

void SqliteStore::SubmitResults(const char* operation, std::vector<StoredResult> results,
                                const std::string& close_session_id,
                                std::function<void(const Status&)> done) {
  if (Status s = CheckWritable(operation); !s.ok()) {
    done(s);
    return;
  }
  auto rows = std::make_shared<std::vector<StoredResult>>(std::move(results));
  auto texts = std::make_shared<std::vector<std::string>>(ResultJsonTexts(*rows));
  const TimeUs now_us = Now();
  // The state first: an unknown session fails before any result is inserted (and the job's
  // savepoint undoes whatever it did on any error).
  writer_->Submit(
      [id = close_session_id, rows, texts, now_us](Connection& c) -> Status {
        if (!id.empty()) {
          ACCELPOS_RETURN_IF_ERROR(UpdateSessionState(c, id, SessionState::kClosed, now_us));
        }
        return rows->empty() ? Status::Ok() : InsertResults(c, *rows, *texts, now_us);
      },
      std::move(done));
}

Status SqliteStore::StoreClosedSession(const SessionRecord& session,
                                       const std::vector<StoredResult>& results) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("store a closed session"));
  if (session.id.empty()) return InvalidArgument("session: field 'id' must not be empty");
  for (std::size_t i = 0; i < results.size(); ++i) {
    if (results[i].session_id != session.id) {
      return InvalidArgument(fmt::format("results[{}]: session_id '{}' is not the session's '{}'",
                                         i, results[i].session_id, session.id));
    }
  }
  const TimeUs now_us = Now();
  const std::string config_text = session.config.dump();
  const std::vector<std::string> texts = ResultJsonTexts(results);
  return writer_->Run([&](Connection& c) -> Status {
    ACCELPOS_RETURN_IF_ERROR(InsertSession(c, session, config_text, now_us));
    ACCELPOS_RETURN_IF_ERROR(UpdateSessionState(c, session.id, SessionState::kClosed, now_us));
    return InsertResults(c, results, texts, now_us);
  });
}

Result<std::vector<StoredResult>> SqliteStore::ResultsForSensorSet(const std::string& sensor_set,
                                                                   TimeUs from_us, TimeUs to_us,
                                                                   bool final_only) {
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease c, Reader());
  ACCELPOS_ASSIGN_OR_RETURN(
      Statement stmt,
      c->Prepare("SELECT id, session_id, sensor_set, t_us, data_t_s, kind, convergence, method, "
                 "result_json FROM results WHERE sensor_set = ?1 AND t_us BETWEEN ?2 AND ?3 "
                 "AND (?4 = 0 OR kind = 'final') ORDER BY t_us, id"));
  stmt.Bind(1, sensor_set).Bind(2, from_us).Bind(3, to_us).Bind(4, final_only ? 1 : 0);
  return CollectResults(stmt);
}

Result<std::vector<StoredResult>> SqliteStore::ResultsForSession(const std::string& session_id) {
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease c, Reader());
  ACCELPOS_ASSIGN_OR_RETURN(
      Statement stmt,
      c->Prepare("SELECT id, session_id, sensor_set, t_us, data_t_s, kind, convergence, method, "
                 "result_json FROM results WHERE session_id = ?1 ORDER BY t_us, id"));
  stmt.Bind(1, session_id);
  return CollectResults(stmt);
}

}  // namespace accelpos::storage
