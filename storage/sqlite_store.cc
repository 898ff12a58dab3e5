// SqliteStore: opening, start-up checks, the reader pool, backup and sensor sets.
// Calibrations are in sqlite_calibrations.cc, sessions and results in sqlite_sessions.cc.
#include "storage/sqlite_store.h"

#include <sqlite3.h>

#include <chrono>
#include <filesystem>
#include <set>
#include <utility>

#include <fmt/core.h>

#include "storage/schema.h"
#include "storage/sqlite_connection.h"
#include "storage/sqlite_writer.h"

namespace accelpos::storage {

using sqlite::Connection;
using sqlite::Statement;

Status StoreOptions::Validate() const {
  if (busy_timeout_ms < 0) return InvalidArgument("StoreOptions.busy_timeout_ms must be >= 0");
  if (max_group_jobs == 0) return InvalidArgument("StoreOptions.max_group_jobs must be >= 1");
  if (max_page_count < 0) return InvalidArgument("StoreOptions.max_page_count must be >= 0");
  return Status::Ok();
}

namespace {

// What a refusal at start-up says, so that an operator knows nothing was touched.
Status Refuse(const std::string& uri, const Status& why) {
  return Status(why.code(),
                "refusing to open '" + uri + "': " + why.message() + "; the file was not modified");
}

// PRAGMA quick_check / integrity_check: "ok" or a list of problems (first few kept).
Status CheckIntegrity(Connection& c, bool full) {
  ACCELPOS_ASSIGN_OR_RETURN(
      Statement stmt, c.Prepare(full ? "PRAGMA integrity_check(10)" : "PRAGMA quick_check(10)"));
  std::string problems;
  for (;;) {
    ACCELPOS_ASSIGN_OR_RETURN(const bool row, stmt.Step());
    if (!row) break;
    const std::string line = stmt.Text(0);
    if (line == "ok") return Status::Ok();
    problems += (problems.empty() ? "" : "; ") + line;
  }
  return DataLoss(std::string(full ? "integrity_check" : "quick_check") +
                  " found the database corrupt (" + problems + "); restore it from a backup");
}

Status ReadSensors(Connection& c, SensorSet& set) {
  ACCELPOS_ASSIGN_OR_RETURN(
      Statement stmt,
      c.Prepare("SELECT role, model, serial FROM sensors WHERE sensor_set = ?1 ORDER BY role"));
  stmt.Bind(1, set.id);
  for (;;) {
    ACCELPOS_ASSIGN_OR_RETURN(const bool row, stmt.Step());
    if (!row) return Status::Ok();
    set.sensors.push_back({stmt.Text(0), stmt.Text(1), stmt.Text(2)});
  }
}

Result<SensorSet> SensorSetFromRow(const Statement& stmt) {
  SensorSet set;
  set.id = stmt.Text(0);
  set.description = stmt.Text(1);
  ACCELPOS_ASSIGN_OR_RETURN(set.raw_units, ParseRawUnits(stmt.Text(2)));
  set.gravity_mps2 = stmt.Double(3);
  set.created_at_us = stmt.Int(4);
  set.updated_at_us = stmt.Int(5);
  return set;
}

Status ValidateSensorSet(const SensorSet& set) {
  if (set.id.empty()) return InvalidArgument("sensor set: field 'id' must not be empty");
  if (!(set.gravity_mps2 > 0.0)) {
    return InvalidArgument("sensor set '" + set.id + "': field 'gravity_mps2' must be > 0");
  }
  std::set<std::string> roles;
  for (const SensorInfo& s : set.sensors) {
    bool known = s.role == "gyro";
    for (int k = 0; k < kMaxAccelerometers; ++k) known = known || s.role == AccelName(k);
    if (!known) {
      return InvalidArgument("sensor set '" + set.id + "': sensor role '" + s.role +
                             "' is not one of a1..a8, gyro");
    }
    if (!roles.insert(s.role).second) {
      return InvalidArgument("sensor set '" + set.id + "': sensor role '" + s.role +
                             "' appears twice");
    }
  }
  return Status::Ok();
}

Status InsertSensors(Connection& c, const SensorSet& set) {
  for (const SensorInfo& s : set.sensors) {
    ACCELPOS_ASSIGN_OR_RETURN(
        Statement stmt,
        c.Prepare("INSERT INTO sensors (sensor_set, role, model, serial) VALUES (?1, ?2, ?3, ?4)"));
    stmt.Bind(1, set.id).Bind(2, s.role).Bind(3, s.model).Bind(4, s.serial);
    ACCELPOS_RETURN_IF_ERROR(stmt.Run());
  }
  return Status::Ok();
}

}  // namespace

SqliteStore::ReaderLease::ReaderLease(SqliteStore* store, std::unique_ptr<Connection> connection)
    : store_(store), connection_(std::move(connection)) {}

SqliteStore::ReaderLease::~ReaderLease() {
  if (connection_ == nullptr) return;
  connection_->Rollback();  // a read transaction left open by an error path
  std::lock_guard<std::mutex> lock(store_->readers_mutex_);
  if (store_->idle_readers_.size() < store_->options_.max_idle_readers) {
    store_->idle_readers_.push_back(std::move(connection_));
  }
}

SqliteStore::SqliteStore(std::string uri, StoreOptions options, bool read_only)
    : uri_(std::move(uri)), options_(std::move(options)), read_only_(read_only) {}

SqliteStore::~SqliteStore() {
  {
    // Readers first, so that the write connection is the last one: its close folds the WAL
    // back into the database file (a read-only connection cannot).
    std::lock_guard<std::mutex> lock(readers_mutex_);
    idle_readers_.clear();
  }
  writer_.reset();  // drains the queue: every accepted write is committed or failed
}

Result<std::unique_ptr<SqliteStore>> SqliteStore::Open(const std::string& path_or_uri,
                                                       const StoreOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (path_or_uri.empty() || path_or_uri == ":memory:" ||
      path_or_uri.find("mode=memory") != std::string::npos) {
    return InvalidArgument("storage needs a database file, not '" + path_or_uri + "'");
  }
  ACCELPOS_ASSIGN_OR_RETURN(std::unique_ptr<Connection> conn,
                            Connection::Open(path_or_uri, false, options.busy_timeout_ms));
  const bool read_only = conn->IsReadOnly();

  // Checks first, before anything could write to the file: the header (not a database?),
  // the pages (corrupt, truncated?) and the schema version (from a newer accelpos?).
  Result<std::int64_t> user_version = conn->QueryInt("PRAGMA user_version");
  if (!user_version.ok()) {
    if (user_version.status().code() == StatusCode::kDataLoss) {
      return Refuse(path_or_uri, DataLoss("it is not an SQLite database, or its header is "
                                          "damaged (" +
                                          user_version.status().message() + ")"));
    }
    return Refuse(path_or_uri, user_version.status());
  }
  if (const Status s = CheckIntegrity(*conn, options.full_integrity_check); !s.ok()) {
    return Refuse(path_or_uri, s);
  }
  if (*user_version > sqlite::kSchemaVersion) {
    return Refuse(path_or_uri,
                  FailedPrecondition(fmt::format(
                      "its schema version {} is newer than this accelpos supports ({}); "
                      "upgrade accelpos",
                      *user_version, sqlite::kSchemaVersion)));
  }

  if (read_only) {
    if (*user_version < sqlite::kSchemaVersion) {
      return Refuse(path_or_uri,
                    FailedPrecondition(fmt::format(
                        "it is opened read-only but its schema version {} needs migrating to "
                        "{}; open it writable once",
                        *user_version, sqlite::kSchemaVersion)));
    }
  } else {
    ACCELPOS_ASSIGN_OR_RETURN(const std::string journal,
                              conn->QueryText("PRAGMA journal_mode = WAL"));
    if (journal != "wal") {
      return FailedPrecondition("cannot switch '" + path_or_uri + "' to WAL (journal_mode is '" +
                                journal + "')");
    }
    ACCELPOS_RETURN_IF_ERROR(
        conn->ExecScript("PRAGMA synchronous = FULL; "
                         "PRAGMA foreign_keys = ON;"));
    if (options.max_page_count > 0) {
      // The one PRAGMA with a variable argument: SQLite cannot bind PRAGMA values, so the
      // validated integer is formatted in (never text from outside).
      const std::string pragma = fmt::format("PRAGMA max_page_count = {}", options.max_page_count);
      ACCELPOS_RETURN_IF_ERROR(conn->ExecScript(pragma.c_str()));
    }
    ACCELPOS_RETURN_IF_ERROR(sqlite::Migrate(*conn));
  }

  std::unique_ptr<SqliteStore> store(new SqliteStore(path_or_uri, options, read_only));
  if (!read_only) {
    store->writer_ = std::make_unique<sqlite::Writer>(std::move(conn), options.max_group_jobs);
  }
  return store;
}

TimeUs SqliteStore::Now() const {
  if (options_.clock) return options_.clock();
  return std::chrono::duration_cast<std::chrono::microseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

Result<SqliteStore::ReaderLease> SqliteStore::Reader() {
  {
    std::lock_guard<std::mutex> lock(readers_mutex_);
    if (!idle_readers_.empty()) {
      std::unique_ptr<Connection> c = std::move(idle_readers_.back());
      idle_readers_.pop_back();
      return ReaderLease(this, std::move(c));
    }
  }
  ACCELPOS_ASSIGN_OR_RETURN(std::unique_ptr<Connection> c,
                            Connection::Open(uri_, true, options_.busy_timeout_ms));
  return ReaderLease(this, std::move(c));
}

Status SqliteStore::CheckWritable(const char* operation) const {
  if (!read_only_) return Status::Ok();
  return FailedPrecondition(std::string("cannot ") + operation + ": database '" + uri_ +
                            "' is open read-only");
}

Status SqliteStore::CreateSensorSet(const SensorSet& set) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("create a sensor set"));
  ACCELPOS_RETURN_IF_ERROR(ValidateSensorSet(set));
  const TimeUs now = Now();
  return writer_->Run([&](Connection& c) -> Status {
    ACCELPOS_ASSIGN_OR_RETURN(Statement stmt,
                              c.Prepare("INSERT INTO sensor_sets (id, description, raw_units, "
                                        "gravity_mps2, created_us, updated_us) "
                                        "VALUES (?1, ?2, ?3, ?4, ?5, ?5)"));
    stmt.Bind(1, set.id).Bind(2, set.description).Bind(3, RawUnitsName(set.raw_units));
    stmt.Bind(4, set.gravity_mps2).Bind(5, now);
    if (Status s = stmt.Run(); !s.ok()) {
      if (s.code() == StatusCode::kAlreadyExists) {
        return AlreadyExists("sensor set '" + set.id + "' already exists");
      }
      return s;
    }
    return InsertSensors(c, set);
  });
}

Status SqliteStore::UpdateSensorSet(const SensorSet& set) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("update a sensor set"));
  ACCELPOS_RETURN_IF_ERROR(ValidateSensorSet(set));
  const TimeUs now = Now();
  return writer_->Run([&](Connection& c) -> Status {
    ACCELPOS_ASSIGN_OR_RETURN(Statement stmt,
                              c.Prepare("UPDATE sensor_sets SET description = ?2, raw_units = ?3, "
                                        "gravity_mps2 = ?4, updated_us = ?5 WHERE id = ?1 "
                                        "RETURNING id"));
    stmt.Bind(1, set.id).Bind(2, set.description).Bind(3, RawUnitsName(set.raw_units));
    stmt.Bind(4, set.gravity_mps2).Bind(5, now);
    ACCELPOS_ASSIGN_OR_RETURN(const bool found, stmt.Step());
    if (!found) return NotFound("sensor set '" + set.id + "' does not exist");
    ACCELPOS_RETURN_IF_ERROR(stmt.Run());
    ACCELPOS_ASSIGN_OR_RETURN(Statement del,
                              c.Prepare("DELETE FROM sensors WHERE sensor_set = ?1"));
    del.Bind(1, set.id);
    ACCELPOS_RETURN_IF_ERROR(del.Run());
    return InsertSensors(c, set);
  });
}

Result<SensorSet> SqliteStore::GetSensorSet(const std::string& id) {
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease c, Reader());
  ACCELPOS_RETURN_IF_ERROR(c->BeginRead());
  ACCELPOS_ASSIGN_OR_RETURN(Statement stmt,
                            c->Prepare("SELECT id, description, raw_units, gravity_mps2, "
                                       "created_us, updated_us FROM sensor_sets WHERE id = ?1"));
  stmt.Bind(1, id);
  ACCELPOS_ASSIGN_OR_RETURN(const bool found, stmt.Step());
  if (!found) return NotFound("sensor set '" + id + "' does not exist");
  ACCELPOS_ASSIGN_OR_RETURN(SensorSet set, SensorSetFromRow(stmt));
  ACCELPOS_RETURN_IF_ERROR(ReadSensors(*c, set));
  ACCELPOS_RETURN_IF_ERROR(c->Commit());
  return set;
}

Result<std::vector<SensorSet>> SqliteStore::ListSensorSets() {
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease c, Reader());
  ACCELPOS_RETURN_IF_ERROR(c->BeginRead());
  std::vector<SensorSet> sets;
  {
    ACCELPOS_ASSIGN_OR_RETURN(Statement stmt,
                              c->Prepare("SELECT id, description, raw_units, gravity_mps2, "
                                         "created_us, updated_us FROM sensor_sets ORDER BY id"));
    for (;;) {
      ACCELPOS_ASSIGN_OR_RETURN(const bool row, stmt.Step());
      if (!row) break;
      ACCELPOS_ASSIGN_OR_RETURN(SensorSet set, SensorSetFromRow(stmt));
      sets.push_back(std::move(set));
    }
  }
  for (SensorSet& set : sets) ACCELPOS_RETURN_IF_ERROR(ReadSensors(*c, set));
  ACCELPOS_RETURN_IF_ERROR(c->Commit());
  return sets;
}

Status SqliteStore::Backup(const std::string& dest_path) {
  std::error_code ec;
  if (std::filesystem::exists(dest_path, ec)) {
    return AlreadyExists("backup destination '" + dest_path + "' already exists");
  }
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease source, Reader());
  ACCELPOS_ASSIGN_OR_RETURN(std::unique_ptr<Connection> dest,
                            Connection::Open(dest_path, false, options_.busy_timeout_ms));
  sqlite3_backup* backup = sqlite3_backup_init(dest->db(), "main", source->db(), "main");
  if (backup == nullptr) {
    return sqlite::ErrorStatus(sqlite3_extended_errcode(dest->db()), dest->db(),
                               "starting the backup to '" + dest_path + "'");
  }
  // One step of all pages: the source's read transaction (WAL) gives a consistent snapshot
  // and does not block the writer.
  const int step_rc = sqlite3_backup_step(backup, -1);
  const int finish_rc = sqlite3_backup_finish(backup);
  if (step_rc != SQLITE_DONE || finish_rc != SQLITE_OK) {
    const Status s = sqlite::ErrorStatus(step_rc != SQLITE_DONE ? step_rc : finish_rc, dest->db(),
                                         "backing up to '" + dest_path + "'");
    dest.reset();
    std::filesystem::remove(dest_path, ec);
    return s;
  }
  return CheckIntegrity(*dest, /*full=*/false);
}

}  // namespace accelpos::storage
