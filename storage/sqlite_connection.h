#pragma once
// Thin RAII over the SQLite C API, private to the SQLite store (no other code includes
// sqlite3.h). Every statement is a constant SQL literal prepared once per connection and
// bound with parameters: no SQL is ever built from strings.

#include <any>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "core/common/status.h"

struct sqlite3;
struct sqlite3_stmt;

namespace accelpos::storage::sqlite {

// Maps an SQLite result code to a Status: FULL -> kResourceExhausted, READONLY ->
// kFailedPrecondition, CORRUPT/NOTADB -> kDataLoss, UNIQUE/PRIMARYKEY -> kAlreadyExists,
// other constraints -> kInvalidArgument, BUSY/LOCKED -> kUnavailable. `db` may be null.
Status ErrorStatus(int rc, sqlite3* db, std::string_view context);

// A prepared statement borrowed from a Connection's cache; reset and unbound on destruction.
class Statement {
 public:
  Statement(sqlite3* db, sqlite3_stmt* stmt) : db_(db), stmt_(stmt) {}
  Statement(Statement&& other) noexcept : db_(other.db_), stmt_(other.stmt_) {
    other.stmt_ = nullptr;
  }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
  Statement& operator=(Statement&&) = delete;
  ~Statement();

  // Parameters are 1-based as in SQLite.
  Statement& Bind(int index, std::int64_t value);
  Statement& Bind(int index, int value) { return Bind(index, static_cast<std::int64_t>(value)); }
  Statement& Bind(int index, double value);
  Statement& Bind(int index, std::string_view text);
  Statement& Bind(int index, const char* text) { return Bind(index, std::string_view(text)); }
  Statement& Bind(int index, const std::string& text) {
    return Bind(index, std::string_view(text));
  }
  Statement& Bind(int index, std::optional<double> value);
  Statement& Bind(int index, std::optional<std::int64_t> value);
  Statement& BindBlob(int index, std::string_view bytes);
  Statement& BindNull(int index);

  // true: a row is available; false: done.
  Result<bool> Step();
  // Steps to completion (for statements without result rows).
  Status Run();

  // Columns are 0-based as in SQLite.
  std::int64_t Int(int col) const;
  double Double(int col) const;
  std::string Text(int col) const;  // NULL -> ""
  std::string Blob(int col) const;
  bool IsNull(int col) const;
  std::optional<double> OptionalDouble(int col) const;
  std::optional<std::int64_t> OptionalInt(int col) const;

 private:
  sqlite3* db_;
  sqlite3_stmt* stmt_;
};

class Connection {
 public:
  // `uri` is a path or a file: URI (mode=ro works). read_only opens with
  // SQLITE_OPEN_READONLY. The connection is used by one thread at a time.
  static Result<std::unique_ptr<Connection>> Open(const std::string& uri, bool read_only,
                                                  int busy_timeout_ms);
  ~Connection();
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  sqlite3* db() const { return db_; }
  const std::string& uri() const { return uri_; }
  bool IsReadOnly() const;

  // `sql` must be a string literal: the cache is keyed by its address.
  Result<Statement> Prepare(const char* sql);
  // Runs one constant statement through the cache (BEGIN, SAVEPOINT, ...).
  Status Execute(const char* sql);
  // Runs a constant script of ';'-separated statements (migrations, PRAGMAs).
  Status ExecScript(const char* sql);
  // Runs a constant statement that returns a single text/int value (PRAGMAs).
  Result<std::string> QueryText(const char* sql);
  Result<std::int64_t> QueryInt(const char* sql);

  // Per-connection memo for the store's hot lookups; the store keeps it valid by comparing
  // PRAGMA data_version (which changes when any other connection commits).
  std::any& memo() { return memo_; }

  Status BeginImmediate();
  Status BeginRead();  // BEGIN DEFERRED: a consistent snapshot over several reads
  Status Commit();
  void Rollback();  // best effort; harmless if no transaction is open
  bool InTransaction() const;

 private:
  Connection(sqlite3* db, std::string uri) : db_(db), uri_(std::move(uri)) {}
  sqlite3* db_;
  std::string uri_;
  std::map<const char*, sqlite3_stmt*> cache_;
  std::any memo_;
};

}  // namespace accelpos::storage::sqlite
