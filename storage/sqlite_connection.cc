#include "storage/sqlite_connection.h"

#include <sqlite3.h>

#include <utility>

namespace accelpos::storage::sqlite {

Status ErrorStatus(int rc, sqlite3* db, std::string_view context) {
  std::string detail = db != nullptr ? sqlite3_errmsg(db) : sqlite3_errstr(rc);
  std::string message = std::string(context) + ": " + detail;
  switch (rc & 0xff) {
    case SQLITE_FULL:
      return ResourceExhausted(message + " (database or disk full; nothing was written)");
    case SQLITE_READONLY:
      return FailedPrecondition(message + " (the database is read-only)");
    case SQLITE_CORRUPT:
    case SQLITE_NOTADB:
      return DataLoss(message);
    case SQLITE_CONSTRAINT:
      if (rc == SQLITE_CONSTRAINT_UNIQUE || rc == SQLITE_CONSTRAINT_PRIMARYKEY) {
        return AlreadyExists(message);
      }
      return InvalidArgument(message);
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
      return Unavailable(message + " (database busy)");
    case SQLITE_CANTOPEN:
      return Unavailable(message + " (cannot open the database file)");
    case SQLITE_PERM:
    case SQLITE_AUTH:
      return {StatusCode::kPermissionDenied, message};
    default:
      return Internal(message);
  }
}

Statement::~Statement() {
  if (stmt_ != nullptr) {
    sqlite3_reset(stmt_);
    sqlite3_clear_bindings(stmt_);
  }
}

Statement& Statement::Bind(int index, std::int64_t value) {
  sqlite3_bind_int64(stmt_, index, value);
  return *this;
}
Statement& Statement::Bind(int index, double value) {
  sqlite3_bind_double(stmt_, index, value);
  return *this;
}
Statement& Statement::Bind(int index, std::string_view text) {
  sqlite3_bind_text(stmt_, index, text.data(), static_cast<int>(text.size()), SQLITE_TRANSIENT);
  return *this;
}
Statement& Statement::Bind(int index, std::optional<double> value) {
  return value ? Bind(index, *value) : BindNull(index);
}
Statement& Statement::Bind(int index, std::optional<std::int64_t> value) {
  return value ? Bind(index, *value) : BindNull(index);
}
Statement& Statement::BindBlob(int index, std::string_view bytes) {
  // SQLITE_STATIC: the caller keeps the bytes alive until the statement is stepped, which
  // saves a copy of each 16 KB checkpoint.
  sqlite3_bind_blob64(stmt_, index, bytes.data(), bytes.size(), SQLITE_STATIC);
  return *this;
}
Statement& Statement::BindNull(int index) {
  sqlite3_bind_null(stmt_, index);
  return *this;
}

Result<bool> Statement::Step() {
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  return ErrorStatus(sqlite3_extended_errcode(db_), db_, "executing a statement");
}

Status Statement::Run() {
  for (;;) {
    ACCELPOS_ASSIGN_OR_RETURN(const bool row, Step());
    if (!row) return Status::Ok();
  }
}

std::int64_t Statement::Int(int col) const { return sqlite3_column_int64(stmt_, col); }
double Statement::Double(int col) const { return sqlite3_column_double(stmt_, col); }
std::string Statement::Text(int col) const {
  const auto* p = sqlite3_column_text(stmt_, col);
  if (p == nullptr) return {};
  return std::string(reinterpret_cast<const char*>(p),
                     static_cast<std::size_t>(sqlite3_column_bytes(stmt_, col)));
}
std::string Statement::Blob(int col) const {
  const void* p = sqlite3_column_blob(stmt_, col);
  if (p == nullptr) return {};
  return std::string(static_cast<const char*>(p),
                     static_cast<std::size_t>(sqlite3_column_bytes(stmt_, col)));
}
bool Statement::IsNull(int col) const { return sqlite3_column_type(stmt_, col) == SQLITE_NULL; }
std::optional<double> Statement::OptionalDouble(int col) const {
  if (IsNull(col)) return std::nullopt;
  return Double(col);
}
std::optional<std::int64_t> Statement::OptionalInt(int col) const {
  if (IsNull(col)) return std::nullopt;
  return Int(col);
}

Result<std::unique_ptr<Connection>> Connection::Open(const std::string& uri, bool read_only,
                                                     int busy_timeout_ms) {
  sqlite3* db = nullptr;
  // NOMUTEX: each connection is used by one thread at a time (the writer thread, or a reader
  // holding it from the pool), so SQLite's per-connection mutex is not needed.
  const int flags = SQLITE_OPEN_URI | SQLITE_OPEN_NOMUTEX |
                    (read_only ? SQLITE_OPEN_READONLY : SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE);
  const int rc = sqlite3_open_v2(uri.c_str(), &db, flags, nullptr);
  if (rc != SQLITE_OK) {
    Status status = ErrorStatus(rc, db, "opening database '" + uri + "'");
    sqlite3_close_v2(db);
    return status;
  }
  sqlite3_extended_result_codes(db, 1);
  sqlite3_busy_timeout(db, busy_timeout_ms);
  return std::unique_ptr<Connection>(new Connection(db, uri));
}

Connection::~Connection() {
  for (auto& [sql, stmt] : cache_) sqlite3_finalize(stmt);
  sqlite3_close_v2(db_);
}

bool Connection::IsReadOnly() const { return sqlite3_db_readonly(db_, "main") == 1; }

Result<Statement> Connection::Prepare(const char* sql) {
  auto it = cache_.find(sql);
  if (it == cache_.end()) {
    sqlite3_stmt* stmt = nullptr;
    const int rc = sqlite3_prepare_v3(db_, sql, -1, SQLITE_PREPARE_PERSISTENT, &stmt, nullptr);
    if (rc != SQLITE_OK) {
      return ErrorStatus(sqlite3_extended_errcode(db_), db_, "preparing a statement");
    }
    it = cache_.emplace(sql, stmt).first;
  }
  return Statement(db_, it->second);
}

Status Connection::Execute(const char* sql) {
  ACCELPOS_ASSIGN_OR_RETURN(Statement stmt, Prepare(sql));
  return stmt.Run();
}

Status Connection::ExecScript(const char* sql) {
  const char* tail = sql;
  while (tail != nullptr && *tail != '\0') {
    sqlite3_stmt* stmt = nullptr;
    const int rc = sqlite3_prepare_v2(db_, tail, -1, &stmt, &tail);
    if (rc != SQLITE_OK) {
      return ErrorStatus(sqlite3_extended_errcode(db_), db_, "preparing a script statement");
    }
    if (stmt == nullptr) continue;  // whitespace or comment
    int step_rc;
    while ((step_rc = sqlite3_step(stmt)) == SQLITE_ROW) {
    }
    sqlite3_finalize(stmt);
    if (step_rc != SQLITE_DONE) {
      return ErrorStatus(sqlite3_extended_errcode(db_), db_, "executing a script statement");
    }
  }
  return Status::Ok();
}

Result<std::string> Connection::QueryText(const char* sql) {
  ACCELPOS_ASSIGN_OR_RETURN(Statement stmt, Prepare(sql));
  ACCELPOS_ASSIGN_OR_RETURN(const bool row, stmt.Step());
  if (!row) return std::string();
  return stmt.Text(0);
}

Result<std::int64_t> Connection::QueryInt(const char* sql) {
  ACCELPOS_ASSIGN_OR_RETURN(Statement stmt, Prepare(sql));
  ACCELPOS_ASSIGN_OR_RETURN(const bool row, stmt.Step());
  if (!row) return std::int64_t{0};
  return stmt.Int(0);
}

Status Connection::BeginImmediate() {
  ACCELPOS_ASSIGN_OR_RETURN(Statement stmt, Prepare("BEGIN IMMEDIATE"));
  return stmt.Run();
}
Status Connection::BeginRead() {
  ACCELPOS_ASSIGN_OR_RETURN(Statement stmt, Prepare("BEGIN DEFERRED"));
  return stmt.Run();
}
Status Connection::Commit() {
  ACCELPOS_ASSIGN_OR_RETURN(Statement stmt, Prepare("COMMIT"));
  return stmt.Run();
}
void Connection::Rollback() {
  if (!InTransaction()) return;
  auto stmt = Prepare("ROLLBACK");
  if (stmt.ok()) (void)stmt->Run();
}
bool Connection::InTransaction() const { return sqlite3_get_autocommit(db_) == 0; }

}  // namespace accelpos::storage::sqlite
